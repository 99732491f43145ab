"""`automa export`, `automa import` and `automa schema`: hierarchies as JSON."""

from __future__ import annotations

import argparse
import json
import sys

from automa_dsl.cli import EXIT_FAILED, EXIT_OK, CommandError
from automa_dsl.commands._common import use_color
from automa_dsl.diagnostics import HierError, render_all
from automa_dsl.files import atomic_write_text
from automa_dsl.jsonio import from_json, json_schema, to_json
from automa_dsl.loader import UnreadableSource, analyse_path, read_source


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add `automa export`, `automa import` and `automa schema`."""
    export = subparsers.add_parser("export", help="print a hierarchy as JSON")
    export.add_argument("path", metavar="FILE")
    export.add_argument("--json", action="store_true", help="JSON output (the only format)")
    export.add_argument("-o", "--output", metavar="FILE", help="write here instead of stdout")
    export.set_defaults(handler=run_export)

    importer = subparsers.add_parser("import", help="turn a JSON hierarchy into a .hier file")
    importer.add_argument("path", metavar="FILE.json|-")
    importer.add_argument("-o", "--output", metavar="FILE", help="write here instead of stdout")
    importer.add_argument("--json", action="store_true", help="print diagnostics as JSON")
    importer.set_defaults(handler=run_import)

    schema = subparsers.add_parser("schema", help="print the JSON Schema of a hierarchy")
    schema.add_argument("--json", action="store_true", help="JSON output (the only format)")
    schema.set_defaults(handler=run_schema)


def _emit(text: str, output: str | None) -> None:
    if output:
        atomic_write_text(output, text)
    else:
        sys.stdout.write(text)


def run_export(args: argparse.Namespace) -> int:
    """Print a checked hierarchy as JSON."""
    try:
        analysis = analyse_path(args.path)
    except UnreadableSource as error:
        raise CommandError(error.diagnostics[0].message) from None
    if not analysis.ok or analysis.hierarchy is None:
        print(render_all(analysis.errors, analysis.text, use_color(sys.stderr)), file=sys.stderr)
        return EXIT_FAILED
    _emit(to_json(analysis.hierarchy) + "\n", args.output)
    return EXIT_OK


def run_import(args: argparse.Namespace) -> int:
    """Read JSON, check it, and print the canonical `.hier` text."""
    try:
        data = sys.stdin.buffer.read() if args.path == "-" else read_source(args.path)
        hierarchy = from_json(data, args.path)
    except UnreadableSource as error:
        raise CommandError(error.diagnostics[0].message) from None
    except HierError as error:
        if args.json:
            print(json.dumps([d.to_json() for d in error.diagnostics], indent=2))
        else:
            print(render_all(error.errors, None, use_color(sys.stderr)), file=sys.stderr)
        return EXIT_FAILED
    _emit(hierarchy.canonical_text(), args.output)
    return EXIT_OK


def run_schema(args: argparse.Namespace) -> int:
    """Print the JSON Schema."""
    print(json.dumps(json_schema(), indent=2))
    return EXIT_OK
