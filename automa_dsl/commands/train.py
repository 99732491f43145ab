"""`automa train X.hier`: train a hierarchy's policy, optionally grown from a parent checkpoint."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from automa_dsl.cli import EXIT_FAILED, EXIT_OK, CommandError
from automa_dsl.commands._common import use_color
from automa_dsl.commands.reuse import placed
from automa_dsl.diagnostics import render_all
from automa_dsl.loader import Analysis, UnreadableSource, analyse_path

if TYPE_CHECKING:
    from compiler.sources import DataSource

SYNTHETIC_TASKS = ("pick", "lift", "stack", "stack_dist")


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add `automa train`."""
    parser = subparsers.add_parser(
        "train",
        help="train a hierarchy's policy (optionally starting from a parent checkpoint)",
        description="Train the policy of a hierarchy and write checkpoints (safetensors with "
        "JSON metadata) to --out. With --init-from, the model starts from a parent checkpoint "
        "through a reuse plan (`automa reuse` prints it): frozen parameters get no gradient, "
        "fine-tuned ones start from the parent's values, reinit and new ones start fresh. "
        "Exit 0 trained, 1 an invalid hierarchy, 2 the run could not start.",
    )
    parser.add_argument("path", metavar="X.hier")
    data = parser.add_argument_group("data (one source)")
    sources = data.add_mutually_exclusive_group(required=True)
    sources.add_argument(
        "--synthetic",
        choices=SYNTHETIC_TASKS,
        metavar="TASK",
        help="synthetic squares: pick (hierarchies/synthetic.hier) or a growth stage, "
        "lift, stack or stack_dist (hierarchies/synthetic_*.hier)",
    )
    sources.add_argument(
        "--data",
        metavar="DATASET",
        help="a robot dataset from `automa collect` (HDF5); validation demos are held out",
    )
    robot = parser.add_argument_group("robot datasets (--data)")
    robot.add_argument(
        "--config",
        metavar="FILE",
        help="run config (TOML or JSON: [model], [train], [train.loss], [data], [image_bc], "
        "mask, baseline, eval_every, save_every); flags override it; saved as config.json",
    )
    robot.add_argument(
        "--baseline",
        choices=("modattn", "image-bc"),
        help="modattn: the same model, mask none, action loss only; "
        "image-bc: ResNet-18 + FiLM on the instruction",
    )
    robot.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in --out exactly where latest.ckpt left it (same config)",
    )
    robot.add_argument("--labels", metavar="LABELS.h5", help="labels from `automa label`")
    robot.add_argument("--max-demos", type=int, help="train on the first N demos only")
    data.add_argument("--train-size", type=int, default=2000, help="training samples (2000)")
    data.add_argument("--held-out", type=int, default=256, help="held-out samples (256)")
    data.add_argument("--data-seed", type=int, default=0, help="seed of the samples (0)")
    data.add_argument("--squares", type=int, help="pick: squares per image, target included")

    init = parser.add_argument_group("initialisation")
    init.add_argument("--init-from", metavar="PARENT.ckpt", help="start from a parent checkpoint")
    init.add_argument(
        "--parent", metavar="PARENT.hier", help="check that the checkpoint holds this hierarchy"
    )

    model = parser.add_argument_group("model (default: the parent checkpoint's, else built-in)")
    model.add_argument("--width", type=int)
    model.add_argument("--heads", type=int)
    model.add_argument("--text-encoder", choices=("auto", "minilm", "learned"))
    model.add_argument("--init-seed", type=int, help="seed of the fresh initialisation (0)")
    model.add_argument("--mask", choices=("hard", "soft", "none"), help="mask mode (hard)")

    training = parser.add_argument_group("training")
    training.add_argument("--steps", type=int, help="optimiser steps (1000; --data: 3000)")
    training.add_argument("--batch-size", type=int, help="samples per step (32; --data: 64)")
    training.add_argument("--lr", type=float, help="peak learning rate (1e-3; --data: 3e-4)")
    training.add_argument("--seed", type=int, help="seed of the batch order (0)")
    training.add_argument("--threads", type=int, help="torch threads (default: torch's; --data: 2)")
    training.add_argument(
        "--eval-every",
        type=int,
        help="evaluate on held-out samples every N steps (0: at the end; --data: 250)",
    )
    training.add_argument(
        "--save-every", type=int, help="write latest.ckpt every N steps (200; --data: 250)"
    )

    parser.add_argument("--out", metavar="runs/NAME", help="run folder (default: runs/<name>)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--json", action="store_true", help="print a JSON summary of the run")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Check the hierarchy, pick the data source, train and report."""
    from compiler.batch import DataError
    from compiler.checkpoint import CheckpointError
    from compiler.config import ConfigError
    from compiler.lower import LoweringError
    from compiler.reuse import ReuseError
    from compiler.run import train_run

    analysis = _analyse(args.path)
    if not analysis.ok or analysis.hierarchy is None:
        print(render_all(analysis.errors, analysis.text, use_color(sys.stderr)), file=sys.stderr)
        print(
            f"automa train: `{args.path}` is not a valid hierarchy; "
            "fix the errors above (`automa check` lists them)",
            file=sys.stderr,
        )
        return EXIT_FAILED
    hierarchy = analysis.hierarchy
    if args.data is not None:
        from automa_dsl.commands._train_robot import run_robot

        return run_robot(args, hierarchy)
    _robot_flags_only_with_data(args)
    _synthetic_defaults(args)
    try:
        source = data_source(args)
        options = _options(args, hierarchy.name)
        result = train_run(hierarchy, source, options)
    except ReuseError as error:
        raise CommandError(placed(error, analysis)) from None
    except (CheckpointError, ConfigError, DataError, LoweringError) as error:
        raise CommandError(str(error)) from None
    except OSError as error:
        raise CommandError(
            f"cannot write the run: {error.strerror or error}; choose another --out"
        ) from None
    summary: dict[str, Any] = {
        "hierarchy": hierarchy.name,
        "hash": hierarchy.hash,
        "steps": result.steps,
        "seconds": round(result.seconds, 3),
        "checkpoint": str(result.checkpoint) if result.checkpoint else None,
        "init_from": args.init_from,
        "reuse": result.reuse.counts() if result.reuse is not None else None,
        "frozen": result.reuse.frozen_parameters() if result.reuse is not None else [],
        "metrics": result.metrics,
    }
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(_report(summary))
    return EXIT_OK


# The synthetic path's defaults (the robot path's come from its run config).
_SYNTHETIC_DEFAULTS = {
    "mask": "hard",
    "steps": 1000,
    "batch_size": 32,
    "lr": 1e-3,
    "eval_every": 0,
    "save_every": 200,
    "seed": 0,
}


def _synthetic_defaults(args: argparse.Namespace) -> None:
    for key, value in _SYNTHETIC_DEFAULTS.items():
        if getattr(args, key, None) is None:
            setattr(args, key, value)


def _robot_flags_only_with_data(args: argparse.Namespace) -> None:
    for flag in ("config", "baseline", "labels", "max_demos"):
        if getattr(args, flag, None) is not None:
            raise CommandError(f"--{flag.replace('_', '-')} applies to --data DATASET only")
    if getattr(args, "resume", False):
        raise CommandError("--resume applies to --data DATASET runs only")


def data_source(args: argparse.Namespace) -> DataSource:
    """The data source the flags name (one of a mutually exclusive group)."""
    from compiler.sources import SyntheticSource

    if args.synthetic is not None:
        try:
            return SyntheticSource(
                args.synthetic,
                train_size=args.train_size,
                held_out_size=args.held_out,
                seed=args.data_seed,
                squares=args.squares,
            )
        except ValueError as error:
            raise CommandError(f"--synthetic {args.synthetic}: {error}") from None
    raise CommandError("name a data source: --synthetic TASK")


def _options(args: argparse.Namespace, name: str) -> Any:
    import dataclasses

    from automa_dsl.commands._train_robot import model_overrides
    from compiler.checkpoint import read_checkpoint
    from compiler.config import ModelConfig, TrainConfig
    from compiler.run import RunOptions

    parent = None
    if args.parent is not None:
        parent_analysis = _analyse(args.parent)
        if not parent_analysis.ok or parent_analysis.hierarchy is None:
            raise CommandError(f"--parent `{args.parent}` is not a valid hierarchy; check it")
        parent = parent_analysis.hierarchy
        if args.init_from is None:
            raise CommandError("--parent needs --init-from PARENT.ckpt (the trained parent)")
    overrides = model_overrides(args)
    model = None
    if overrides:
        base = (
            read_checkpoint(args.init_from).model_config
            if args.init_from is not None
            else ModelConfig()
        )
        model = dataclasses.replace(base, **overrides)
    train = TrainConfig(
        steps=args.steps,
        batch_size=args.batch_size,
        learning_rate=args.lr,
        seed=args.seed,
        threads=args.threads,
    )
    for flag, value in (("--eval-every", args.eval_every), ("--save-every", args.save_every)):
        if value < 0:
            raise CommandError(f"{flag} must be 0 or more, got {value}")
    return RunOptions(
        mask_mode=args.mask,
        model=model,
        train=train,
        init_from=args.init_from,
        parent=parent,
        out=Path(args.out) if args.out else Path("runs") / name,
        eval_every=args.eval_every,
        save_every=args.save_every,
        progress=not args.quiet,
    )


def _analyse(path: str) -> Analysis:
    try:
        return analyse_path(path)
    except UnreadableSource as error:
        raise CommandError(error.diagnostics[0].message) from None


def _report(summary: dict[str, Any]) -> str:
    lines = [
        f"trained {summary['hierarchy']} for {summary['steps']} steps in {summary['seconds']:.0f} s"
    ]
    if summary["reuse"] is not None:
        counts = ", ".join(f"{count} {mode}" for mode, count in summary["reuse"].items())
        lines.append(f"started from {summary['init_from']}: {counts}")
    metrics = summary["metrics"]
    if metrics:
        shown = ", ".join(f"{key} {value:.3g}" for key, value in sorted(metrics.items()))
        lines.append(f"held-out: {shown}")
    if summary["checkpoint"]:
        lines.append(f"wrote {summary['checkpoint']}")
    return "\n".join(lines)
