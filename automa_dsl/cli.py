"""The ``automa`` command line: one sub-command per module in ``automa_dsl.commands``."""

from __future__ import annotations

import argparse
import faulthandler
import importlib
import os
import pkgutil
import sys
from collections.abc import Sequence

from automa_dsl import commands

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_TOOL_ERROR = 2
EXIT_INTERRUPTED = 130  # the shell's code for a command stopped by SIGINT


class CommandError(Exception):
    """A user-facing failure: printed as one line, exit status 2 unless given."""

    def __init__(self, message: str, exit_code: int = EXIT_TOOL_ERROR) -> None:
        super().__init__(message)
        self.exit_code = exit_code


def build_parser() -> argparse.ArgumentParser:
    """Build the argument parser with every registered sub-command."""
    parser = argparse.ArgumentParser(
        prog="automa",
        description="Modular-attention imitation learning: hierarchies, compiler, robot tasks.",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    # Each command module owns its flags; discovering them keeps this file free of
    # edits when a command is added, and lets heavy imports stay inside handlers.
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{commands.__name__}.{info.name}")
        module.register(subparsers)
    return parser


def report_native_crashes() -> None:
    """Print the Python stack to stderr if the process dies in native code (a segfault)."""
    # A crash inside MuJoCo, EGL or HDF5 otherwise ends the run with exit 139 and no word of
    # where it was. Spawned workers start a fresh interpreter; the variable enables it there.
    try:
        faulthandler.enable()
    except (OSError, ValueError, AttributeError):
        pass  # stderr is no file here (captured by a caller): there is nowhere to print to
    os.environ.setdefault("PYTHONFAULTHANDLER", "1")


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI and return its exit status."""
    report_native_crashes()
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "handler", None):
        parser.print_help()
        return EXIT_TOOL_ERROR
    try:
        return int(args.handler(args) or 0)
    except CommandError as error:
        print(f"automa {args.command}: error: {error}", file=sys.stderr)
        return error.exit_code
    except KeyboardInterrupt:
        print(f"automa {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
