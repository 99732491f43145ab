"""``automa collect TASK``: record scripted-expert demos of a robot task into an HDF5 dataset."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from automa_dsl.cli import CommandError


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``collect`` sub-command."""
    parser = subparsers.add_parser(
        "collect",
        help="record expert demos of a robot task (resumable; re-run to top up)",
        description="Run the scripted expert until the dataset holds --demos successful demos. "
        "Interrupted runs lose no finished demo; re-run the same command to continue.",
    )
    parser.add_argument("task", help="the robot task (`automa tasks` lists them)")
    parser.add_argument("--demos", type=int, required=True, help="demos the file should hold")
    parser.add_argument("--out", type=Path, help="dataset path (default data/TASK.hdf5)")
    parser.add_argument("--robot", default="Panda", help="robosuite arm (default Panda)")
    parser.add_argument("--image", type=int, default=128, help="camera image side in pixels")
    parser.add_argument("--camera", default="agentview", help="robosuite camera name")
    parser.add_argument("--seed", type=int, default=0, help="base seed of the episode stream")
    parser.add_argument("--workers", type=int, default=1, help="simulator processes")
    parser.add_argument(
        "--merge-every",
        type=int,
        default=25,
        help="demos between merges into --out while it is small (default 25); a larger "
        "dataset waits for a quarter of its size, since each merge copies it",
    )
    parser.add_argument(
        "--action-noise",
        type=float,
        default=0.0,
        metavar="SD",
        help="drift the executed arm motion by correlated noise of this sd (action units; "
        "0.2 is about 1 cm) while recording the expert's correction, as in DART (default 0)",
    )
    parser.add_argument(
        "--mistakes",
        type=float,
        default=0.0,
        metavar="P",
        help="share of demos whose expert first misses 3-7 cm beside its target and then "
        "recovers (stack tasks: the placement; lift and sort tasks: the grasp); the "
        "controller learns the recovery, not the miss, and with data.mistake_steps = "
        '"modules" the other modules learn from the miss too (default 0)',
    )
    parser.add_argument(
        "--grasp-turn",
        choices=("mesh", "needed"),
        default="mesh",
        help="sort tasks: the yaw the expert grasps at. mesh: across the collision mesh's "
        "narrow side, which for the can, milk carton and bread no camera shows; needed: only "
        "as far as the grasp needs (none for the round can, at most a quarter turn for the "
        "square carton and the bread) (default mesh)",
    )
    parser.add_argument(
        "--turn-mistakes",
        type=float,
        default=0.0,
        metavar="P",
        help="sort tasks: share of demos whose expert first comes above the object with the "
        "hand turned short of the grasp (0-60%% of the turn) and turns the rest there; "
        "the controller learns the turn in place, not the short approach (default 0)",
    )
    parser.add_argument(
        "--turn-first",
        action="store_true",
        help="sort tasks: the expert turns the hand to its grasp yaw in place, where it "
        "starts, before it moves over the object; by default it turns while it moves off",
    )
    parser.add_argument(
        "--top-mistakes",
        type=float,
        default=0.0,
        metavar="P",
        help="sort tasks: share of demos whose expert first comes down 0.3-1.5 cm inside the "
        "object's edge, one finger onto its top (half of them turned 25-50 degrees wrong where "
        "the grasp must turn), and rises when it rests there; the controller learns the "
        'rise, not the descent. Trained with data.mistake_steps = "modules", 300 Sort '
        "demos collected with 0.5 reached 33 of 100 trials, against 68 without either "
        "(see the README) (default 0)",
    )
    parser.add_argument(
        "--open-low",
        action="store_true",
        help="sort tasks, with --mistakes: the deliberate miss opens the empty hand where it "
        "closed, beside the object, instead of after rising to the travel height, so no demo "
        "shows a closed hand opening at the height objects are carried at",
    )
    parser.add_argument(
        "--grasp-jitter",
        type=float,
        default=0.0,
        metavar="P",
        help="sort tasks: share of demos whose expert's first grasp closes 0.5-2 cm off the "
        "object's centre and up to 12 degrees off its yaw, as cloned policies grip; when it "
        "holds, the controller learns the rise and the carry from it, not its approach "
        "(default 0)",
    )
    parser.add_argument(
        "--dagger",
        type=Path,
        metavar="CKPT",
        help="let this trained policy drive and record the state-reactive expert's action at "
        "every state it reaches (DAgger; sort tasks). Every episode is kept; point --out at "
        "the policy's own dataset (or a copy) to aggregate, and --demos counts them all",
    )
    parser.add_argument(
        "--expert-share",
        type=float,
        default=0.0,
        metavar="BETA",
        help="with --dagger, the share of steps the expert's action is stepped instead of "
        "the policy's (DAgger's beta; default 0)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--json", action="store_true", help="print the run report as JSON")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Collect demos as asked; one-line errors for bad input (CollectConfig checks the task)."""
    if args.demos < 1 or args.workers < 1:
        raise CommandError("--demos and --workers must be at least 1")
    if args.image < 16:
        raise CommandError("--image must be at least 16 (pixels per side)")
    from automa_robot.collect import (
        CollectConfig,
        check_dagger_policy,
        collect,
        describe,
        report_json,
    )
    from automa_robot.dagger import DaggerError
    from automa_robot.dataset import DatasetError

    try:
        config = CollectConfig(
            task=args.task,
            out=args.out or Path("data") / f"{args.task}.hdf5",
            demos=args.demos,
            robot=args.robot,
            image_size=args.image,
            seed=args.seed,
            workers=args.workers,
            camera=args.camera,
            merge_every=max(1, args.merge_every),
            action_noise=args.action_noise,
            mistakes=args.mistakes,
            grasp_turn=args.grasp_turn,
            turn_mistakes=args.turn_mistakes,
            turn_first=args.turn_first,
            top_mistakes=args.top_mistakes,
            open_low=args.open_low,
            grasp_jitter=args.grasp_jitter,
            dagger=args.dagger,
            expert_share=args.expert_share,
        )
    except DatasetError as error:
        raise CommandError(str(error)) from None
    if config.dagger is not None:
        try:
            # Before the progress bar, so a wrong checkpoint reads as one line.
            check_dagger_policy(config)
        except DatasetError as error:
            raise CommandError(str(error)) from None
    bar = None
    # The bar is on stderr, so it stays beside --json as train's and eval's do.
    if not args.no_progress:
        from tqdm import tqdm

        bar = tqdm(total=config.demos, unit="demo", desc=args.task, dynamic_ncols=True)

    def progress(report, attempt) -> None:  # noqa: ANN001
        if bar is None:
            return
        bar.n = report.demos
        rate = report.successes / report.attempts
        who = "policy " if config.dagger else ""
        bar.set_postfix_str(
            f"{who}success {rate:.0%}, {report.steps / max(report.seconds, 1e-9):.0f} steps/s",
            refresh=False,
        )
        bar.refresh()

    try:
        report = collect(config, on_attempt=progress)
    except (DatasetError, DaggerError) as error:
        raise CommandError(str(error)) from None
    except ValueError as error:  # robosuite rejects an unknown robot or camera
        raise CommandError(f"{error}; check --robot / --camera") from None
    finally:
        if bar is not None:
            bar.close()
    print(report_json(report) if args.json else describe(report), file=sys.stdout)
    return 0
