"""`automa fmt FILE|DIR|-`: rewrite hierarchies in the canonical layout, keeping comments."""

from __future__ import annotations

import argparse
import difflib
import json
import sys

from automa_dsl.cli import EXIT_FAILED, EXIT_OK, EXIT_TOOL_ERROR
from automa_dsl.commands._common import hier_files, use_color
from automa_dsl.diagnostics import HierError, render_all
from automa_dsl.files import atomic_write_text
from automa_dsl.formatter import format_text
from automa_dsl.loader import UnreadableSource, decode_source, read_source


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add `automa fmt`."""
    parser = subparsers.add_parser(
        "fmt",
        help="format .hier files in the canonical layout",
        description="Format hierarchies in place (or stdin to stdout with `-`). "
        "With --check: exit 1 if a file would change.",
    )
    parser.add_argument("paths", nargs="+", metavar="FILE|DIR|-")
    parser.add_argument(
        "--check", action="store_true", help="change nothing; exit 1 if unformatted"
    )
    parser.add_argument(
        "--diff", action="store_true", help="print the change as a diff, write nothing"
    )
    parser.add_argument("--json", action="store_true", help="print a JSON report of each file")
    parser.set_defaults(handler=run)


def _diff(old: str, new: str, name: str, color: bool) -> str:
    lines = difflib.unified_diff(
        old.splitlines(keepends=True), new.splitlines(keepends=True), name, f"{name} (formatted)"
    )
    out = []
    for line in lines:
        if color and line.startswith("+") and not line.startswith("+++"):
            line = f"\x1b[32m{line.rstrip()}\x1b[0m\n"
        elif color and line.startswith("-") and not line.startswith("---"):
            line = f"\x1b[31m{line.rstrip()}\x1b[0m\n"
        out.append(line if line.endswith("\n") else line + "\n")
    return "".join(out)


def run(args: argparse.Namespace) -> int:
    """Format each file; report what changed or would change."""
    color = use_color()
    report: list[dict[str, object]] = []
    status = EXIT_OK
    if args.paths == ["-"]:
        text, problems = decode_source(sys.stdin.buffer.read(), "<stdin>")
        try:
            if text is None:
                raise HierError(problems)
            formatted = format_text(text, "<stdin>")
        except HierError as error:
            print(render_all(error.errors, text, use_color(sys.stderr)), file=sys.stderr)
            return EXIT_TOOL_ERROR
        if args.check or args.diff:
            if args.diff:
                sys.stdout.write(_diff(text, formatted, "<stdin>", color))
            return EXIT_FAILED if formatted != text else EXIT_OK
        sys.stdout.write(formatted)
        return EXIT_OK

    for path in hier_files(args.paths):
        entry: dict[str, object] = {"file": str(path), "changed": False, "error": None}
        report.append(entry)
        try:
            text, problems = decode_source(read_source(path), str(path))
            if text is None:
                raise HierError(problems)
            formatted = format_text(text, str(path))
        except (UnreadableSource, HierError) as error:
            entry["error"] = error.diagnostics[0].message if error.diagnostics else str(error)
            if not args.json:
                source = text if not isinstance(error, UnreadableSource) else None
                print(
                    render_all(error.errors or error.diagnostics, source, use_color(sys.stderr)),
                    file=sys.stderr,
                )
            status = EXIT_TOOL_ERROR
            continue
        if formatted == text:
            continue
        entry["changed"] = True
        if args.diff:
            sys.stdout.write(_diff(text, formatted, str(path), color))
        if args.check:
            if not args.json:
                print(f"would reformat {path}")
            status = max(status, EXIT_FAILED)
        elif not args.diff:
            atomic_write_text(path, formatted)
            if not args.json:
                print(f"formatted {path}", file=sys.stderr)
        else:
            status = max(status, EXIT_FAILED)
    if args.json:
        print(json.dumps(report, indent=2))
    return status
