"""`automa inspect CKPT --data DATASET`: the paper's Table III for any hierarchy."""

from __future__ import annotations

import argparse
import json

from automa_dsl.cli import EXIT_OK, CommandError


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add `automa inspect`."""
    parser = subparsers.add_parser(
        "inspect",
        help="modularity inspection: per-module accuracy, pixel and end-effector errors",
        description="Run a trained policy on a dataset's demos and report, per module, what "
        "its head predicts against its label: accuracy for category modules, pixel error "
        "(mean ± sd) for point2d modules, end-effector position error in cm. Exit 0 done, "
        "2 it could not run.",
    )
    parser.add_argument("checkpoint", metavar="CKPT")
    parser.add_argument("--data", required=True, metavar="DATASET", help="a robot dataset")
    parser.add_argument(
        "--split",
        choices=("auto", "val", "train", "all"),
        default="auto",
        help="val: the run's validation demos; train: its training demos; all: every demo; "
        "auto (default): val when DATASET is the training dataset, else all",
    )
    parser.add_argument("--json", action="store_true", help="print the report as JSON")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Inspect and print."""
    from automa_robot.inspect import inspect_policy, render
    from automa_robot.policy_data import PolicyDataError
    from automa_robot.rollout import PolicyError
    from compiler.batch import DataError
    from compiler.checkpoint import CheckpointError

    try:
        report = inspect_policy(args.checkpoint, args.data, args.split)
    except (PolicyError, PolicyDataError, CheckpointError, DataError) as error:
        raise CommandError(str(error)) from None
    print(json.dumps(report, indent=2) if args.json else render(report))
    return EXIT_OK
