"""`automa reuse CHILD.hier`: how a child hierarchy starts from its trained parent."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from automa_dsl.cli import EXIT_FAILED, EXIT_OK, CommandError
from automa_dsl.commands._common import use_color
from automa_dsl.diagnostics import render_all
from automa_dsl.loader import Analysis, UnreadableSource, analyse_path
from automa_dsl.model import Hierarchy

if TYPE_CHECKING:
    from compiler.checkpoint import Checkpoint
    from compiler.reuse import ReusePlan


class _Invalid(Exception):
    """A hierarchy file did not check; its diagnostics are printed already."""


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add `automa reuse`."""
    parser = subparsers.add_parser(
        "reuse",
        help="show how a child hierarchy starts from its parent: freeze, finetune, reinit, new",
        description="Print the reuse plan of CHILD from its parent: for every input encoder, "
        "module slot, head and layer, `freeze`, `finetune` or `reinit` (with the parent "
        "parameters it comes from) or `new`, and what of the parent is dropped. The file's "
        "reuse rules come first, then the language's defaults. Without --parent, the parent "
        "is the checkpoint's hierarchy (--from), or NAME.hier next to CHILD for `parent NAME`. "
        "Exit 0 planned, 1 an invalid hierarchy, 2 the plan cannot be made.",
    )
    parser.add_argument("path", metavar="CHILD.hier")
    parser.add_argument("--parent", metavar="PARENT.hier", help="the parent hierarchy")
    parser.add_argument(
        "--from",
        dest="checkpoint",
        metavar="CKPT",
        help="a checkpoint of the parent: the plan is checked against its real tensors",
    )
    parser.add_argument("--json", action="store_true", help="print the plan as JSON")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Resolve the parent, make the plan and print it."""
    from compiler.checkpoint import CheckpointError
    from compiler.reuse import ReuseError

    try:
        child_analysis = _analyse(args.path)
        child = _hierarchy(child_analysis)
        plan, checkpoint = _plan(args, child)
    except _Invalid:
        return EXIT_FAILED
    except CheckpointError as error:
        raise CommandError(str(error)) from None
    except ReuseError as error:
        raise CommandError(placed(error, child_analysis)) from None
    if args.json:
        payload: dict[str, Any] = plan.to_dict()
        payload["checkpoint"] = checkpoint.path if checkpoint is not None else None
        payload["summary"] = _totals(plan)
        print(json.dumps(payload, indent=2, ensure_ascii=False))
    else:
        sys.stdout.write(render(plan, checkpoint.path if checkpoint is not None else None))
    return EXIT_OK


def _plan(args: argparse.Namespace, child: Hierarchy) -> tuple[ReusePlan, Checkpoint | None]:
    from compiler.checkpoint import read_checkpoint
    from compiler.lower import lower
    from compiler.reuse import parameter_shapes, plan_reuse, verify_sources
    from compiler.run import resolve_model_config

    checkpoint = None
    if args.checkpoint is not None:
        checkpoint = read_checkpoint(args.checkpoint)
        parent = checkpoint.hierarchy
        if args.parent is not None:
            given = _hierarchy(_analyse(args.parent))
            if given.hash != parent.hash:
                raise CommandError(
                    f"`{args.checkpoint}` holds `{parent.name}` ({parent.hash[:12]}), not "
                    f"`{args.parent}` ({given.hash[:12]}); drop --parent or pass its own file"
                )
        config = checkpoint.model_config
        parent_shapes = checkpoint.shapes
    else:
        parent = _hierarchy(_analyse(_parent_path(args.path, child, args.parent)))
        from compiler.config import ModelConfig

        config = resolve_model_config(ModelConfig())
        parent_shapes = parameter_shapes(lower(parent), config)
    child_shapes = parameter_shapes(lower(child), config)
    plan = plan_reuse(child, parent, child_shapes, parent_shapes)
    verify_sources(plan, parent_shapes)
    return plan, checkpoint


def _parent_path(child_path: str, child: Hierarchy, given: str | None) -> str:
    if given is not None:
        return given
    if child.parent is None:
        raise CommandError(
            f"`{child_path}` names no parent; pass --parent PARENT.hier or --from PARENT.ckpt"
        )
    sibling = Path(child_path).parent / f"{child.parent}.hier"
    if not sibling.is_file():
        raise CommandError(
            f"`{child_path}` grows from `{child.parent}`, but `{sibling}` does not exist; "
            "pass --parent PARENT.hier or --from PARENT.ckpt"
        )
    return str(sibling)


def _analyse(path: str) -> Analysis:
    try:
        return analyse_path(path)
    except UnreadableSource as error:
        raise CommandError(error.diagnostics[0].message) from None


def _hierarchy(analysis: Analysis) -> Hierarchy:
    if not analysis.ok or analysis.hierarchy is None:
        print(render_all(analysis.errors, analysis.text, use_color(sys.stderr)), file=sys.stderr)
        print(
            f"automa reuse: `{analysis.file}` is not a valid hierarchy; "
            "fix the errors above (`automa check` lists them)",
            file=sys.stderr,
        )
        raise _Invalid
    return analysis.hierarchy


def placed(error: Exception, analysis: Analysis) -> str:
    """The message, prefixed with the file position of the rule at fault."""
    rule = getattr(error, "rule", None)
    span = analysis.source_map.get("rule", rule, "old") if rule is not None else None
    if span is None:
        return str(error)
    return f"{analysis.file}:{span.line}:{span.column}: {error}"


def _numel(shape: tuple[int, ...]) -> int:
    return math.prod(shape)


def _totals(plan: ReusePlan) -> dict[str, int]:
    total = sum(_numel(p.shape) for row in plan.rows for p in row.parameters)
    loaded = sum(_numel(p.shape) for row in plan.rows for p in row.loaded)
    frozen = sum(_numel(p.shape) for row in plan.rows if row.mode == "freeze" for p in row.loaded)
    return {**plan.counts(), "values": total, "values_loaded": loaded, "values_frozen": frozen}


def render(plan: ReusePlan, checkpoint: str | None) -> str:
    """The plan as a table: one row per unit, then what is dropped, then totals."""
    checked = f"; checked against the tensors of {checkpoint}" if checkpoint else ""
    lines = [
        f"{plan.child} ({plan.child_hash[:12]}) from {plan.parent} "
        f"({plan.parent_hash[:12]}){checked}",
        "",
    ]
    name_width = max([len(row.name) for row in plan.rows] + [4])
    source_width = max([len(row.source or "-") for row in plan.rows] + [4])
    for row in plan.rows:
        decided = f"rule `{row.rule}`: " if row.rule else ""
        lines.append(
            f"  {row.kind:<6}  {row.name:<{name_width}}  {row.mode:<8}  "
            f"{row.source or '-':<{source_width}}  {decided}{row.reason}"
        )
    lines.append("")
    if plan.dropped:
        lines.append(f"dropped from {plan.parent}:")
        for dropped in plan.dropped:
            lines.append(f"  {dropped.unit:<{source_width + 8}}  {dropped.reason}")
    else:
        lines.append(f"dropped from {plan.parent}: nothing")
    if plan.unused:
        units: dict[str, int] = {}
        for name in plan.unused:
            unit = ".".join(name.split(".")[:2])
            units[unit] = units.get(unit, 0) + 1
        listed = ", ".join(f"{unit} ({count})" for unit, count in units.items())
        lines.append(f"parent tensors not loaded: {listed}")
    totals = _totals(plan)
    lines.append(
        f"{totals['freeze']} freeze, {totals['finetune']} finetune, {totals['reinit']} reinit, "
        f"{totals['new']} new; {totals['values_loaded']:,} of {totals['values']:,} values from "
        f"the parent ({totals['values_frozen']:,} frozen)"
    )
    return "\n".join(lines) + "\n"
