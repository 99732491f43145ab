"""`automa merge BASE OURS THEIRS [PATH]`: three-way merge by meaning (git's merge driver).

Git runs it as `automa merge %O %A %B %P`; the result goes into OURS, and the
exit status is 0 for a clean merge and 1 when conflict markers were written.
"""

from __future__ import annotations

import argparse
import json
import sys

from automa_dsl.cli import EXIT_FAILED, EXIT_OK, CommandError
from automa_dsl.files import atomic_write_text
from automa_dsl.loader import UnreadableSource, decode_source, read_source
from automa_dsl.merge import MergeResult, Unmergeable, git_merge_file, merge_texts


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add `automa merge`."""
    parser = subparsers.add_parser(
        "merge",
        help="three-way merge of .hier files by meaning (git's merge driver)",
        description="Merge THEIRS into OURS relative to BASE, by meaning, and write the result "
        "into OURS. Exit 0 clean, 1 conflicts (marked in the canonical text), 2 error.",
    )
    parser.add_argument("base", metavar="BASE", help="the common ancestor (git's %%O)")
    parser.add_argument("ours", metavar="OURS", help="our version, overwritten (git's %%A)")
    parser.add_argument("theirs", metavar="THEIRS", help="their version (git's %%B)")
    parser.add_argument("path", metavar="PATH", nargs="?", help="the file's name, for messages")
    parser.add_argument("--stdout", action="store_true", help="print the result, leave OURS")
    parser.add_argument("--marker-size", type=int, default=7, metavar="N", help="git's %%L")
    parser.add_argument("--json", action="store_true", help="print a JSON report")
    parser.set_defaults(handler=run)


def _read(path: str, role: str) -> str:
    try:
        text, problems = decode_source(read_source(path), path)
    except UnreadableSource as error:
        raise CommandError(f"{role}: {error.diagnostics[0].message}") from None
    if text is None:
        raise CommandError(f"{role} `{path}`: {problems[0].message}; {problems[0].hint}")
    return text


def _merge(base: str, ours: str, theirs: str, marker_size: int) -> tuple[MergeResult, str | None]:
    try:
        return merge_texts(base, ours, theirs, marker_size), None
    except Exception as error:  # noqa: BLE001
        # No meaning to merge (or the merge by meaning failed): git's line merge
        # still keeps both sides' work, and git must never lose a merge to us.
        if not isinstance(error, Unmergeable):
            error = Unmergeable(f"the merge by meaning failed ({type(error).__name__}: {error})")
        textual = git_merge_file(base, ours, theirs, marker_size)
        if textual is None:
            raise CommandError(f"{error}; and git is missing for a line merge") from None
        text, clean = textual
        conflicts = [] if clean else [f"{error}; merged line by line"]
        return MergeResult(text, conflicts, "text"), str(error)


def run(args: argparse.Namespace) -> int:
    """Merge, write the result, report conflicts."""
    if args.marker_size < 1:
        raise CommandError("--marker-size must be at least 1")
    base = _read(args.base, "BASE")
    ours = _read(args.ours, "OURS")
    theirs = _read(args.theirs, "THEIRS")
    result, note = _merge(base, ours, theirs, args.marker_size)
    name = args.path or args.ours
    if args.stdout:
        sys.stdout.write(result.text)
    elif result.text != ours:
        atomic_write_text(args.ours, result.text)
    if args.json:
        print(
            json.dumps(
                {
                    "path": name,
                    "clean": result.clean,
                    "method": result.method,
                    "conflicts": result.conflicts,
                },
                indent=2,
            )
        )
    else:
        if note and result.clean:
            print(f"automa merge: {name}: {note}; merged line by line", file=sys.stderr)
        for conflict in result.conflicts:
            print(f"automa merge: conflict in {name}: {conflict}", file=sys.stderr)
    return EXIT_OK if result.clean else EXIT_FAILED
