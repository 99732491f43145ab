"""`automa diff A B`: what changed in meaning between two hierarchies (GNU diff's exit codes)."""

from __future__ import annotations

import argparse
import json
import sys

from automa_dsl.cli import EXIT_FAILED, EXIT_OK, CommandError
from automa_dsl.commands._common import use_color
from automa_dsl.diagnostics import render_all
from automa_dsl.gitio import GitError, revision_spec, show
from automa_dsl.loader import Analysis, UnreadableSource, analyse_bytes, read_source
from automa_dsl.model import Hierarchy
from automa_dsl.semantic_diff import diff, render

SIDE_HELP = "a .hier file, `REV:path` (read with git show) or `-` (stdin)"


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add `automa diff`."""
    parser = subparsers.add_parser(
        "diff",
        help="compare two hierarchies by meaning",
        description="Compare two hierarchies by meaning: inputs, modules, types, sources, "
        "labels, output, parent, version, reuse. Order, comments and layout are no "
        "difference. Exit 0 same meaning, 1 different, 2 error.",
    )
    parser.add_argument("a", metavar="A", help=SIDE_HELP)
    parser.add_argument("b", metavar="B", help=SIDE_HELP)
    parser.add_argument("--json", action="store_true", help="print the changes as a JSON list")
    parser.set_defaults(handler=run)


def read_side(spec: str) -> tuple[bytes, str]:
    """The bytes named by a side (file, `REV:path` or `-`) and a label for messages."""
    if spec == "-":
        return sys.stdin.buffer.read(), "<stdin>"
    revision = revision_spec(spec)
    if revision is not None:
        try:
            return show(*revision), spec
        except GitError as error:
            raise CommandError(str(error)) from None
    try:
        return read_source(spec), spec
    except UnreadableSource as error:
        raise CommandError(
            f"{error.diagnostics[0].message}; give a .hier file, `REV:path` or `-`"
        ) from None


def load_side(spec: str, require_valid: bool = False) -> Analysis:
    """Read and analyse one side; print its diagnostics and fail if it cannot be used."""
    data, label = read_side(spec)
    analysis = analyse_bytes(data, label)
    if analysis.hierarchy is None or (require_valid and not analysis.ok):
        print(render_all(analysis.errors, analysis.text, use_color(sys.stderr)), file=sys.stderr)
        raise CommandError(
            f"`{label}` is not a valid hierarchy; `automa check` lists every problem"
        )
    return analysis


def load_pair(a: str, b: str, require_valid: bool = False) -> tuple[Analysis, Analysis]:
    """Both sides of a comparison; at most one may be stdin."""
    if a == "-" and b == "-":
        raise CommandError(
            "only one side can be `-` (stdin); give a file or `REV:path` for the other"
        )
    return load_side(a, require_valid), load_side(b, require_valid)


def _title(analysis: Analysis, hierarchy: Hierarchy) -> str:
    return f"{analysis.file}  ({hierarchy.name}, version {hierarchy.version})"


def run(args: argparse.Namespace) -> int:
    """Print the changes from A to B; exit 1 when there are any."""
    a, b = load_pair(args.a, args.b)
    assert a.hierarchy is not None and b.hierarchy is not None
    for side in (a, b):
        if side.errors:
            print(
                f"automa diff: note: `{side.file}` has {len(side.errors)} error(s); "
                "comparing what it says anyway",
                file=sys.stderr,
            )
    changes = diff(a.hierarchy, b.hierarchy)
    if args.json:
        print(json.dumps([change.to_json() for change in changes], indent=2))
    else:
        sys.stdout.write(
            render(changes, _title(a, a.hierarchy), _title(b, b.hierarchy), use_color())
        )
    return EXIT_FAILED if changes else EXIT_OK
