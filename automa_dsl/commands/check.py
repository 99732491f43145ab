"""`automa check FILE|DIR...`: diagnostics for hierarchies, like a compiler's."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from automa_dsl.cli import EXIT_FAILED, EXIT_OK, EXIT_TOOL_ERROR, CommandError
from automa_dsl.commands._common import hier_files, use_color
from automa_dsl.diagnostics import Diagnostic, render_all
from automa_dsl.loader import Analysis, UnreadableSource, analyse_path


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add `automa check`."""
    parser = subparsers.add_parser(
        "check",
        help="check .hier files and print diagnostics",
        description="Check hierarchies. Exit 0 valid (warnings allowed), 1 invalid, 2 unreadable.",
    )
    parser.add_argument("paths", nargs="+", metavar="FILE|DIR")
    parser.add_argument("--json", action="store_true", help="print diagnostics as a JSON list")
    parser.add_argument("--hash", action="store_true", help="print each valid file's semantic hash")
    parser.add_argument(
        "--data",
        type=Path,
        metavar="DATASET",
        help="also check the label bindings against a recorded dataset (fields, classes, slots)",
    )
    parser.set_defaults(handler=run)


def _binding_diagnostics(analysis: Analysis, dataset: Path) -> list[Diagnostic]:
    """Diagnostics of a valid hierarchy's labels against a recorded dataset."""
    # The robot side is optional for the language; import it only when asked.
    from automa_robot.bindings import check_bindings
    from automa_robot.dataset import DatasetError

    assert analysis.hierarchy is not None
    try:
        found = check_bindings(analysis.hierarchy, dataset, analysis.source_map)
    except DatasetError as error:
        raise CommandError(str(error)) from None
    return [d.with_file(analysis.file) for d in found]


def run(args: argparse.Namespace) -> int:
    """Check every file and report all its diagnostics."""
    files = hier_files(args.paths)
    diagnostics: list[Diagnostic] = []
    hashes: dict[str, str] = {}
    unreadable = False
    color = use_color()
    for path in files:
        try:
            analysis: Analysis = analyse_path(path)
        except UnreadableSource as error:
            unreadable = True
            diagnostics.extend(error.diagnostics)
            if not args.json:
                print(render_all(error.diagnostics, None, use_color(sys.stderr)), file=sys.stderr)
            continue
        if analysis.ok and analysis.hierarchy is not None:
            if args.data is not None:
                analysis.diagnostics.extend(_binding_diagnostics(analysis, args.data))
            if analysis.ok:
                hashes[str(path)] = analysis.hierarchy.hash
        diagnostics.extend(analysis.diagnostics)
        if not args.json and analysis.diagnostics:
            print(render_all(analysis.diagnostics, analysis.text, color) + "\n")
    errors = sum(1 for d in diagnostics if d.severity == "error")
    warnings = len(diagnostics) - errors
    if args.json:
        payload: object = [d.to_json() for d in diagnostics]
        if args.hash:
            payload = {"diagnostics": payload, "hashes": hashes}
        print(json.dumps(payload, indent=2))
    else:
        if args.hash:
            for name, digest in hashes.items():
                print(f"{digest}  {name}")
        valid = len(hashes)
        print(
            f"checked {len(files)} file{'s' * (len(files) != 1)}: {valid} valid, "
            f"{errors} error{'s' * (errors != 1)}, {warnings} warning{'s' * (warnings != 1)}",
            file=sys.stderr,
        )
    if unreadable:
        return EXIT_TOOL_ERROR
    return EXIT_FAILED if errors else EXIT_OK
