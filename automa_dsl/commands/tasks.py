"""``automa tasks``: list the robot tasks, their instructions and success checks."""

from __future__ import annotations

import argparse
import json


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``tasks`` sub-command."""
    parser = subparsers.add_parser("tasks", help="list the robot tasks")
    parser.add_argument("--json", action="store_true", help="print as JSON")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Print the task table."""
    from dataclasses import asdict

    from automa_robot.tasks import TASKS

    if args.json:
        print(json.dumps([asdict(spec) for spec in TASKS.values()], indent=2))
        return 0
    for spec in TASKS.values():
        print(
            f"{spec.name:<11} {spec.instruction!r}  slots: {', '.join(spec.slots)}; "
            f"distractors: {spec.distractors}; paper: {spec.paper_demos} demos, "
            f"~{spec.paper_steps} steps"
        )
        print(f"{'':<11} success: {spec.success}")
        if spec.goal:
            print(f"{'':<11} goal: {spec.goal}")
    return 0
