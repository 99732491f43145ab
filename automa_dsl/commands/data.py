"""``automa data info FILE``: summarise a robot dataset."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from automa_dsl.cli import CommandError


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``data`` sub-command group."""
    parser = subparsers.add_parser("data", help="inspect robot datasets")
    actions = parser.add_subparsers(dest="data_command", metavar="ACTION", required=True)
    info = actions.add_parser("info", help="summarise a dataset")
    info.add_argument("file", type=Path)
    info.add_argument("--json", action="store_true", help="print as JSON")
    info.set_defaults(handler=run_info)
    camera = actions.add_parser(
        "add-camera",
        help="render another camera's images into a dataset from its stored states",
        description="Every demo keeps its simulator state per step, so a camera that was not "
        "recorded (e.g. the wrist camera robot0_eye_in_hand) can be rendered afterwards, "
        "without running the expert again. The dataset's own camera is rendered again at a "
        "few steps and must match the stored frames. An image input named after the camera "
        "(`input robot0_eye_in_hand : image(...)`) reads the new frames.",
    )
    camera.add_argument("file", type=Path)
    camera.add_argument("--camera", required=True, help="robosuite camera to render")
    camera.add_argument("--out", type=Path, help="write here instead of replacing FILE")
    camera.add_argument("--workers", type=int, default=1, help="renderer processes")
    camera.add_argument(
        "--relabel",
        action="store_true",
        help="project the objects into the camera again, replacing its labels; frames kept",
    )
    camera.add_argument("--no-progress", action="store_true", help="no progress bar")
    camera.add_argument("--json", action="store_true", help="print the report as JSON")
    camera.set_defaults(handler=run_add_camera)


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
    if summary.get("turn_mistakes"):
        print(
            f"  collected with turn mistakes {summary['turn_mistakes']:g}: that share of demos "
            "first comes above the object turned short, then turns the rest; training skips "
            "the short approach (`labels/imitate`)"
        )
    if summary.get("top_mistakes"):
        print(
            f"  collected with top mistakes {summary['top_mistakes']:g}: that share of demos "
            "first comes down off the centre onto the object's top, then rises; training "
            "skips the descent (`labels/imitate`)"
        )
    if summary.get("grasp_jitter"):
        print(
            f"  collected with grasp jitter {summary['grasp_jitter']:g}: that share of demos "
            "first grasps off the centre and turned off; training skips its approach "
            "(`labels/imitate`)"
        )
    if summary.get("open_low"):
        print("  expert opens low: its deliberate miss opens where it closed, before it rises")
    if summary.get("turn_first"):
        print("  expert turns first: to its grasp yaw in place, before it moves over the object")
    if summary["grasp_turn"] != "mesh":
        print(
            f"  expert grasp turn {summary['grasp_turn']!r}: it turns the hand only as far as "
            "each object's grasp needs"
        )
    for policy, counts in summary["dagger"].items():
        print(
            f"  {counts['demos']} demo{'' if counts['demos'] == 1 else 's'} driven by "
            f"{policy} (DAgger; it succeeded in "
            f"{counts['policy_successes']}): `actions` are the expert's labels, "
            "`executed_actions` what the policy did"
        )
    return 0


def run_add_camera(args: argparse.Namespace) -> int:
    """Render the camera into the dataset; one-line errors for bad input."""
    from automa_robot.cameras import add_camera
    from automa_robot.dataset import DatasetError
    from automa_robot.pools import WorkerCrashError

    if args.workers < 1:
        raise CommandError("--workers must be at least 1")
    bars: list[Any] = []  # made at the first rendered demo, so errors print on a clean line
    show = not args.no_progress  # on stderr, beside --json's report on stdout

    def progress(done: int, total: int) -> None:
        if not show:
            return
        if not bars:
            from tqdm import tqdm

            bars.append(tqdm(total=total, unit="demo", desc=args.camera, dynamic_ncols=True))
        bars[0].n = done
        bars[0].refresh()

    try:
        report = add_camera(
            args.file, args.camera, args.out, args.workers, on_demo=progress, relabel=args.relabel
        )
    except (DatasetError, WorkerCrashError) as error:
        raise CommandError(str(error)) from None
    finally:
        for bar in bars:
            bar.close()
    if args.json:
        print(json.dumps(report.as_json(), indent=2))
    else:
        print(
            f"{report.out}: obs/{report.key} for {report.demos} demos ({report.frames} frames); "
            f"stored frames rendered again within {report.largest_difference:.2f} grey levels"
        )
    return 0
