"""`automa log FILE`: each commit that touched a hierarchy, its changes in meaning in one line."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from automa_dsl.cli import EXIT_OK, CommandError
from automa_dsl.commands._common import use_color
from automa_dsl.gitio import GitError, Revision, file_history, show
from automa_dsl.loader import analyse_bytes
from automa_dsl.model import Hierarchy
from automa_dsl.semantic_diff import Change, diff, one_line


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add `automa log`."""
    parser = subparsers.add_parser(
        "log",
        help="list each commit's changes in meaning to a .hier file",
        description="For each commit that touched FILE (newest first, following renames), "
        "its changes in meaning on one line.",
    )
    parser.add_argument("path", metavar="FILE")
    parser.add_argument("-n", "--max-count", type=int, metavar="N", help="only the newest N")
    parser.add_argument("--json", action="store_true", help="print the history as JSON")
    parser.set_defaults(handler=run)


def _hierarchy_at(
    top: Path, revision: str, path: str | None
) -> tuple[Hierarchy | None, str | None]:
    """The hierarchy at `revision:path` (None if absent) and why it could not be read."""
    if path is None:
        return None, None
    try:
        data = show(revision, path, cwd=top)
    except GitError:
        return None, None  # not there: a root commit, or the file is new
    analysis = analyse_bytes(data, f"{revision}:{path}")
    if analysis.hierarchy is None:
        first = analysis.diagnostics[0].message if analysis.diagnostics else "does not parse"
        return None, f"not a hierarchy at {revision[:12]}: {first}"
    return analysis.hierarchy, None


def _entry(top: Path, revision: Revision) -> tuple[str, list[Change] | None]:
    after, after_problem = _hierarchy_at(top, revision.commit, revision.path)
    before, before_problem = _hierarchy_at(top, f"{revision.commit}^", revision.old_path)
    problem = after_problem or before_problem
    if problem:
        return problem, None
    if after is None and before is None:
        return "not a hierarchy", None
    if after is None:
        assert before is not None
        return f"deleted hierarchy {before.name}", None
    if before is None:
        return (
            f"new hierarchy {after.name}: {len(after.inputs)} inputs, {len(after.modules)} modules",
            None,
        )
    changes = diff(before, after)
    return one_line(changes), changes


def run(args: argparse.Namespace) -> int:
    """Print one line per commit."""
    if args.max_count is not None and args.max_count < 1:
        raise CommandError("-n must be at least 1")
    try:
        top, history = file_history(args.path)
    except GitError as error:
        raise CommandError(str(error)) from None
    if not history:
        raise CommandError(f"no commit touched `{args.path}`; check the path (`git log -- FILE`)")
    if args.max_count is not None:
        history = history[: args.max_count]
    color = use_color()
    records = []
    for revision in history:
        summary, changes = _entry(top, revision)
        if args.json:
            records.append(
                {
                    "commit": revision.commit,
                    "date": revision.date,
                    "author": revision.author,
                    "subject": revision.subject,
                    "path": revision.path,
                    "summary": summary,
                    "changes": [c.to_json() for c in changes] if changes is not None else None,
                }
            )
            continue
        short = f"\x1b[33m{revision.short}\x1b[0m" if color else revision.short
        sys.stdout.write(f"{short} {revision.date} {revision.subject}: {summary}\n")
    if args.json:
        print(json.dumps(records, indent=2))
    return EXIT_OK
