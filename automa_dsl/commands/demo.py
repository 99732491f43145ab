"""`automa demo`: collect a small Lift dataset, train AutoMA, evaluate 10 trials, draw."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from automa_dsl.cli import EXIT_OK, CommandError


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add `automa demo`."""
    parser = subparsers.add_parser(
        "demo",
        help="the main job: collect Lift demos, train AutoMA, evaluate, save a picture",
        description="Collect a small Lift dataset with the scripted expert, train the "
        "hierarchies/lift.hier policy on it, run closed-loop trials in robosuite, print the "
        "success rate (95% Wilson interval) and save a frame strip with the localiser's "
        "attention. Built-in defaults fit 2 CPU cores in under 20 minutes; every stage "
        "resumes. Exit 0 done, 2 it could not run.",
    )
    parser.add_argument("--demos", type=int, default=60, help="Lift demos to collect (60)")
    parser.add_argument("--steps", type=int, default=2500, help="training steps (2500)")
    parser.add_argument("--batch-size", type=int, default=64, help="samples per step (64)")
    parser.add_argument("--trials", type=int, default=10, help="evaluation trials (10)")
    parser.add_argument("--image", type=int, default=128, help="camera image side (128)")
    parser.add_argument("--workers", type=int, default=2, help="collection processes (2)")
    parser.add_argument("--videos", type=int, default=3, help="trials with a GIF (3)")
    parser.add_argument("--out", default="runs/demo", help="run folder (runs/demo)")
    parser.add_argument("--data", default="data/demo_lift.hdf5", help="dataset path")
    parser.add_argument("--seed", type=int, default=0, help="seed of demos and batches (0)")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    parser.add_argument("--json", action="store_true", help="print the report as JSON")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Run the demo and print what it found."""
    from automa_robot.demo import DemoConfig, run_demo
    from automa_robot.policy_data import PolicyDataError
    from automa_robot.rollout import PolicyError
    from compiler.config import ConfigError

    for flag in ("demos", "steps", "batch_size", "trials", "workers", "image"):
        if getattr(args, flag) < 1:
            raise CommandError(f"--{flag.replace('_', '-')} must be at least 1")
    config = DemoConfig(
        demos=args.demos,
        steps=args.steps,
        batch_size=args.batch_size,
        trials=args.trials,
        image=args.image,
        workers=args.workers,
        videos=args.videos,
        out=Path(args.out),
        data=Path(args.data),
        seed=args.seed,
    )
    say = (lambda line: print(line, file=sys.stderr)) if args.json else print
    try:
        report = run_demo(config, progress=not args.quiet, say=say)
    except (ConfigError, PolicyDataError, PolicyError) as error:
        raise CommandError(str(error)) from None
    except OSError as error:
        raise CommandError(f"{error}; choose another --out or --data") from None
    if args.json:
        print(json.dumps(report.as_json(), indent=2))
    else:
        low, high = report.wilson_95
        print(
            f"Lift: {report.successes}/{report.trials} trials succeeded "
            f"({report.success_rate:.0%}, 95% Wilson interval {low:.0%}-{high:.0%}); "
            f"policy {report.policy_ms_per_step:.1f} ms per control step"
        )
        print(f"picture: {report.picture}; videos: {', '.join(report.videos) or 'none'}")
        shown = ", ".join(f"{k} {v:.0f} s" for k, v in report.seconds.items())
        print(f"wall time: {shown}")
    return EXIT_OK
