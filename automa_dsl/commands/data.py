"""``automa data info FILE``: summarise a robot dataset."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from automa_dsl.cli import CommandError


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``data`` sub-command group."""
    parser = subparsers.add_parser("data", help="inspect robot datasets")
    actions = parser.add_subparsers(dest="data_command", metavar="ACTION", required=True)
    info = actions.add_parser("info", help="summarise a dataset")
    info.add_argument("file", type=Path)
    info.add_argument("--json", action="store_true", help="print as JSON")
    info.set_defaults(handler=run_info)


def run_info(args: argparse.Namespace) -> int:
    """Print the dataset summary."""
    from automa_robot.dataset import DatasetError, summarise

    try:
        summary = summarise(args.file)
    except DatasetError as error:
        raise CommandError(f"{error}; collect one with `automa collect TASK`") from None
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    steps = summary["steps_per_demo"]
    print(
        f"{summary['path']}: task {summary['task']}, robot {summary['robot']}, "
        f"camera {summary['camera']} {summary['image_size']}px ({summary['env_name']})"
    )
    print(
        f"  {summary['demos']} demos, {summary['total_steps']} steps "
        f"(per demo mean {steps['mean']:.1f}, min {steps['min']}, max {steps['max']})"
    )
    print(f"  {summary['instructions']} distinct instructions; slot values:")
    for slot, values in summary["slot_values"].items():
        print(f"    {slot}: {', '.join(values)}")
    print("  per-step keys:")
    for key, spec in summary["keys"].items():
        print(f"    {key:<28} {spec['dtype']:<8} {tuple(spec['shape'])}")
    print(f"  pixel labels: {summary['uv_convention']}")
    if summary["action_noise"]:
        print(
            f"  collected with action noise {summary['action_noise']:g}: `actions` are the "
            "expert's, `executed_actions` what the simulator stepped"
        )
    if summary["mistakes"]:
        print(
            f"  collected with mistakes {summary['mistakes']:g}: that share of demos first lets "
            "go or grasps beside its target, then recovers; training skips the miss "
            "(`labels/imitate`)"
        )
    return 0
