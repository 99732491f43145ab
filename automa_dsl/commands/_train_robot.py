"""`automa train X.hier --data DATASET`: the robot-dataset path of `automa train`.

Kept apart from train.py, whose synthetic path it leaves alone: the flags are the same,
the config is a `automa_robot.policy_train.RunConfig` (built-in defaults, then --config,
then explicit flags), and the run writes config.json, log.jsonl, latest.ckpt, best.ckpt.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path
from typing import Any

from automa_dsl.cli import EXIT_OK, CommandError
from automa_dsl.model import Hierarchy


def model_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The model settings given as flags (`--width`, `--heads`, ...), by config field."""
    given = (
        ("width", args.width),
        ("heads", args.heads),
        ("text_encoder", args.text_encoder),
        ("seed", args.init_seed),
    )
    return {key: value for key, value in given if value is not None}


def robot_config(args: argparse.Namespace) -> Any:
    """The run config: built-in defaults, then --config FILE, then the flags given."""
    from automa_robot.policy_train import RunConfig, load_config

    config = load_config(args.config) if args.config else RunConfig()
    model = model_overrides(args)
    train = {
        key: value
        for key, value in (
            ("steps", args.steps),
            ("batch_size", args.batch_size),
            ("learning_rate", args.lr),
            ("seed", args.seed),
            ("threads", args.threads),
        )
        if value is not None
    }
    data = {"max_demos": args.max_demos} if args.max_demos is not None else {}
    if args.labels is not None:
        data["labels"] = args.labels
    top: dict[str, Any] = {}
    for key in ("mask", "baseline", "eval_every", "save_every"):
        if getattr(args, key, None) is not None:
            top[key] = getattr(args, key)
    return dataclasses.replace(
        config,
        model=dataclasses.replace(config.model, **model),
        train=dataclasses.replace(config.train, **train),
        data=dataclasses.replace(config.data, **data),
        **top,
    )


def _given(args: argparse.Namespace) -> list[str]:
    names = (
        "config",
        "width",
        "heads",
        "text_encoder",
        "init_seed",
        "mask",
        "steps",
        "batch_size",
        "lr",
        "threads",
        "eval_every",
        "save_every",
        "baseline",
        "labels",
        "max_demos",
        "init_from",
        "seed",
    )
    return [f"--{n.replace('_', '-')}" for n in names if getattr(args, n, None) is not None]


def run_robot(args: argparse.Namespace, hierarchy: Hierarchy) -> int:
    """Train on a robot dataset and report."""
    from automa_robot.policy_data import PolicyDataError
    from automa_robot.policy_train import Interrupted, train_policy
    from compiler.baselines import BaselineCheckpointError
    from compiler.batch import DataError
    from compiler.checkpoint import CheckpointError
    from compiler.config import ConfigError
    from compiler.reuse import ReuseError

    if args.parent is not None:
        raise CommandError("--parent applies to --synthetic runs; --init-from is checked itself")
    default_name = hierarchy.name + (f"-{args.baseline}" if args.baseline else "")
    out = Path(args.out) if args.out else Path("runs") / default_name
    try:
        if args.resume:
            given = _given(args)
            if given:
                raise CommandError(
                    f"--resume continues with the run's saved config; drop {', '.join(given)}"
                )
            config = None
        else:
            config = robot_config(args)
        result = train_policy(
            hierarchy,
            args.data,
            config,  # type: ignore[arg-type]
            out,
            resume=args.resume,
            init_from=args.init_from,
            progress=not args.quiet,
        )
    except Interrupted as stop:
        print(
            f"automa train: interrupted at step {stop.step}; latest.ckpt is saved. Continue "
            f"with: automa train {args.path} --data {args.data} --out {stop.out} --resume",
            file=sys.stderr,
        )
        return 130
    except (
        ConfigError,
        PolicyDataError,
        DataError,
        CheckpointError,
        BaselineCheckpointError,
        ReuseError,
    ) as error:
        raise CommandError(str(error)) from None
    except OSError as error:
        raise CommandError(
            f"cannot write the run: {error.strerror or error}; choose another --out"
        ) from None
    summary = {
        "hierarchy": hierarchy.name,
        "hash": hierarchy.hash,
        "baseline": getattr(config, "baseline", None) if config else None,
        "data": str(args.data),
        "out": str(result.out),
        "steps": result.steps,
        "resumed_from": result.resumed_from,
        "seconds": round(result.seconds, 3),
        "steps_per_second": round(result.steps_per_second, 3),
        "samples": result.samples,
        "val_samples": result.val_samples,
        "world_size": result.world,
        "latest": str(result.latest),
        "best": str(result.best_path) if result.best_path else None,
        "best_step": result.best.get("step"),
        "metrics": result.metrics,
        "warnings": result.warnings,
    }
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        lines = [
            f"trained {hierarchy.name} for {result.steps} steps in {result.seconds:.0f} s "
            f"({result.samples} samples, {result.val_samples} held out)"
        ]
        if result.metrics:
            shown = ", ".join(f"{k} {v:.3g}" for k, v in sorted(result.metrics.items()))
            lines.append(f"validation: {shown}")
        lines.append(
            f"wrote {result.latest}"
            + (f" and {result.best_path} (step {result.best['step']})" if result.best_path else "")
        )
        print("\n".join(lines))
    return EXIT_OK
