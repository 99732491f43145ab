"""`automa viz FILE [B] [-o out.svg|png|dot]`: draw a hierarchy, a diff, or the attention masks."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from automa_dsl.cli import EXIT_OK, CommandError
from automa_dsl.commands.diff import SIDE_HELP, load_pair, load_side
from automa_dsl.files import atomic_write_bytes
from automa_dsl.semantic_diff import all_items

GRAPH_FORMATS = ("svg", "png", "dot")
MASK_FORMATS = ("png", "svg")
MASK_MODES = ("hard", "soft", "none")


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add `automa viz`."""
    parser = subparsers.add_parser(
        "viz",
        help="draw a hierarchy, the diff of two, or its attention masks",
        description="Draw FILE with graphviz: inputs, modules ranked by layer, an edge per "
        "source. With B: the diff from FILE to B (added red, removed grey dashed, changed "
        "orange). With --masks: each layer's attention mask as a grid. Without -o, print the "
        "DOT source.",
    )
    parser.add_argument("a", metavar="FILE", help=SIDE_HELP)
    parser.add_argument("b", metavar="B", nargs="?", help="draw the diff from FILE to B")
    parser.add_argument(
        "-o", "--output", metavar="OUT", help="write OUT; .svg, .png or .dot (masks: .png, .svg)"
    )
    parser.add_argument("--masks", action="store_true", help="draw the attention masks")
    parser.add_argument(
        "--mask-mode",
        choices=MASK_MODES,
        default="hard",
        help="the compile option whose masks --masks draws (default hard)",
    )
    parser.add_argument("--json", action="store_true", help="print what was drawn as JSON")
    parser.set_defaults(handler=run)


def _format(output: str | None, allowed: tuple[str, ...]) -> str:
    if output is None:
        return "dot"
    suffix = Path(output).suffix.lower().lstrip(".")
    if suffix == "gv":
        suffix = "dot"
    if suffix not in allowed:
        raise CommandError(
            f"cannot tell the format of `{output}`; name it with one of "
            + ", ".join(f".{f}" for f in allowed)
        )
    return suffix


def _masks(args: argparse.Namespace) -> tuple[bytes, str, dict[str, object]]:
    from automa_dsl import viz
    from compiler import LoweringError, lower

    if args.b is not None:
        raise CommandError("--masks draws one hierarchy; drop B, or drop --masks to draw a diff")
    if args.output is None:
        raise CommandError("--masks draws an image; name it with -o masks.png (or .svg)")
    fmt = _format(args.output, MASK_FORMATS)
    analysis = load_side(args.a, require_valid=True)
    assert analysis.hierarchy is not None
    try:
        plan = lower(analysis.hierarchy, args.mask_mode)
    except LoweringError as error:
        raise CommandError(str(error)) from None
    data = viz.mask_png(plan) if fmt == "png" else viz.mask_svg(plan)
    info: dict[str, object] = {
        "layers": [{"index": layer.index, "active": list(layer.active)} for layer in plan.layers],
        "rows": [module.name for module in plan.modules],
        "columns": plan.token_count,
        "mask_mode": plan.mask_mode,
    }
    return data, fmt, info


def _graph(args: argparse.Namespace) -> tuple[bytes, str, dict[str, object]]:
    from automa_dsl import viz

    fmt = _format(args.output, GRAPH_FORMATS)
    if args.b is None:
        analysis = load_side(args.a, require_valid=True)
        assert analysis.hierarchy is not None
        graph = viz.hierarchy_graph(analysis.hierarchy)
        names = [item.name for item in all_items(analysis.hierarchy)]
        info: dict[str, object] = {"nodes": names}
    else:
        a, b = load_pair(args.a, args.b, require_valid=True)
        assert a.hierarchy is not None and b.hierarchy is not None
        graph = viz.diff_graph(a.hierarchy, b.hierarchy)
        info = {"diff": [args.a, args.b]}
    try:
        return viz.render(graph, fmt), fmt, info
    except viz.DotMissing as error:
        raise CommandError(str(error)) from None
    except viz.RenderError as error:
        raise CommandError(f"dot failed: {error}") from None


def run(args: argparse.Namespace) -> int:
    """Draw and write the picture (or print DOT)."""
    data, fmt, info = _masks(args) if args.masks else _graph(args)
    if args.output is None:
        if args.json:
            print(json.dumps({**info, "format": fmt, "dot": data.decode("utf-8")}, indent=2))
        else:
            sys.stdout.write(data.decode("utf-8"))
        return EXIT_OK
    try:
        atomic_write_bytes(args.output, data)
    except OSError as error:
        raise CommandError(f"cannot write `{args.output}`: {error.strerror}") from None
    if args.json:
        print(json.dumps({**info, "format": fmt, "output": args.output, "bytes": len(data)}))
    else:
        print(f"wrote {args.output}", file=sys.stderr)
    return EXIT_OK
