"""`automa compile FILE`: lower a hierarchy into the plan that the generic model runs."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from automa_dsl.cli import EXIT_FAILED, EXIT_OK, CommandError
from automa_dsl.commands._common import use_color
from automa_dsl.diagnostics import render_all
from automa_dsl.files import atomic_write_text
from automa_dsl.loader import UnreadableSource, analyse_path


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add `automa compile`."""
    parser = subparsers.add_parser(
        "compile",
        help="compile a .hier file into a plan: tokens, layer masks, heads, attention targets",
        description="Compile a hierarchy into its plan (the language's section 5). "
        "Exit 0 compiled, 1 invalid hierarchy, 2 the tool could not run.",
    )
    parser.add_argument("path", metavar="FILE")
    parser.add_argument(
        "--mask",
        choices=("hard", "soft", "none"),
        default="hard",
        help="hard: forbidden keys get no attention; soft: no mask, L_h steers attention; "
        "none: no mask and no L_h (the ModAttn-style baseline). Default: hard",
    )
    parser.add_argument("--json", action="store_true", help="print the plan as JSON")
    parser.add_argument(
        "-o", "--output", metavar="PLAN.json", help="write the plan as JSON to this file"
    )
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Check, lower and print (or write) the plan."""
    from automa_dsl.checker import analyse
    from compiler.lower import LoweringError, lower

    if os.path.isdir(args.path):
        example = next(iter(sorted(Path(args.path).glob("*.hier"))), None)
        hint = f", e.g. `automa compile {example}`" if example else ""
        raise CommandError(f"`{args.path}` is a folder; compile one .hier file{hint}")
    try:
        analysis = analyse_path(args.path)
    except UnreadableSource as error:
        raise CommandError(error.diagnostics[0].message) from None
    if not analysis.ok or analysis.hierarchy is None:
        print(render_all(analysis.errors, analysis.text, use_color(sys.stderr)), file=sys.stderr)
        print(
            f"automa compile: `{args.path}` is not a valid hierarchy; "
            "fix the errors above (`automa check` lists them)",
            file=sys.stderr,
        )
        return EXIT_FAILED
    try:
        plan = lower(analyse(analysis.hierarchy, analysis.source_map), args.mask)
    except LoweringError as error:
        raise CommandError(f"{args.path}: {error}") from None
    text = plan.to_json(indent=2) + "\n"
    if args.output:
        try:
            atomic_write_text(args.output, text)
        except OSError as error:
            raise CommandError(
                f"cannot write `{args.output}`: {error.strerror or error}; choose another path"
            ) from None
    if args.json:
        sys.stdout.write(text)
    elif args.output:
        print(f"wrote {args.output}: {_headline(plan)}", file=sys.stderr)
    else:
        sys.stdout.write(summary(plan))
    return EXIT_OK


def _headline(plan) -> str:  # noqa: ANN001
    return (
        f"{plan.hierarchy} v{plan.version} ({plan.hash[:12]}), mask {plan.mask_mode}: "
        f"{plan.token_count} tokens, {plan.depth} layer{'s' * (plan.depth != 1)}, "
        f"{len(plan.heads)} head{'s' * (len(plan.heads) != 1)}"
    )


def summary(plan) -> str:  # noqa: ANN001
    """A plan as a short human-readable report."""
    lines = [_headline(plan), "", "tokens"]
    for block in plan.tokens:
        span = f"{block.start}" if block.count == 1 else f"{block.start}-{block.stop - 1}"
        lines.append(f"  {block.name:<12} {block.kind:<6} {span:>9}  ({block.count})")
    lines += ["", "layers"]
    for layer in plan.layers:
        lines.append(f"  {layer.index:<3} {', '.join(layer.active)}")
    lines += ["", "heads"]
    for head in plan.heads:
        label = head.label or "(unsupervised)"
        lines.append(
            f"  {head.module:<12} {head.type:<9} dim {head.dim:<4} {head.loss:<14} {label}"
        )
    lines += ["", "attention targets (Eq. 1)" + ("" if plan.losses.hierarchy else ", not trained")]
    for target in plan.targets:
        focus = ", ".join(f"{f.source}@{f.kind}" for f in target.focus)
        lines.append(
            f"  {target.module:<12} layer {target.layer:<3} {len(target.keys):>5} keys"
            + (f"  narrowed to the labelled {focus}" if focus else "")
        )
    return "\n".join(lines) + "\n"
