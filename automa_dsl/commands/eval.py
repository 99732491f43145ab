"""`automa eval CKPT --task TASK --trials N`: closed-loop rollouts of a trained policy."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from automa_dsl.cli import EXIT_INTERRUPTED, EXIT_OK, CommandError


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add `automa eval`."""
    parser = subparsers.add_parser(
        "eval",
        help="evaluate a trained policy in robosuite (success rate, Wilson 95%% interval)",
        description="Run closed-loop trials of a policy trained with `automa train --data`, "
        "with episode seeds disjoint from its training demos. Prints the success rate with a "
        "95% Wilson interval and the policy's ms per control step; writes one JSON line per "
        "trial and, with --video, a GIF per trial with each localiser's attention drawn on "
        "the frame. No LLM or VLM runs. Exit 0 evaluated, 2 it could not run.",
    )
    parser.add_argument("checkpoint", metavar="CKPT", help="latest.ckpt or best.ckpt of a run")
    parser.add_argument("--task", help="task to run (default: the task it was trained on)")
    parser.add_argument("--trials", type=int, default=10, help="episodes (10)")
    parser.add_argument("--robot", help="robosuite arm (default: the training data's)")
    parser.add_argument("--video", metavar="DIR", help="write GIFs with the attention drawn")
    parser.add_argument("--videos", type=int, default=10, help="trials with a GIF (first 10)")
    parser.add_argument("--seed", type=int, default=0, help="evaluation seed stream (0)")
    parser.add_argument("--workers", type=int, default=1, help="simulator processes (1)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads in all (1)")
    parser.add_argument("--max-steps", type=int, help="step limit (default: the task's)")
    parser.add_argument(
        "--ensemble-decay",
        type=float,
        metavar="M",
        help="for a chunked policy, weight the chunks covering a step by exp(-M * i), i = 0 "
        "for the oldest: positive trusts the oldest most, negative the newest, 0 all alike "
        "(default: ACT's 0.01)",
    )
    parser.add_argument(
        "--average-with",
        action="append",
        default=[],
        metavar="CKPT",
        help="also run the policy in CKPT and act on the mean of the policies' action chunks "
        "(an ensemble of training runs, e.g. other seeds); repeat for more",
    )
    parser.add_argument(
        "--log",
        metavar="FILE",
        help="per-trial JSON lines (default: beside CKPT, eval_<task>.jsonl)",
    )
    existing = parser.add_mutually_exclusive_group()
    existing.add_argument(
        "--resume",
        action="store_true",
        help="keep the trials already in the log (same checkpoint and seeds) and run only "
        "the missing ones: finish a killed evaluation, or extend one to more --trials",
    )
    existing.add_argument(
        "--overwrite",
        action="store_true",
        help="replace the trials already in the log (without it, or --resume, a log that "
        "holds trials is refused)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--json", action="store_true", help="print the report as JSON")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Evaluate and report."""
    from automa_robot.chunks import DECAY
    from automa_robot.pools import WorkerCrashError
    from automa_robot.rollout import PolicyError, TrialLogError, evaluate_policy, load_policy
    from automa_robot.stages import STAGES
    from automa_robot.tasks import TASKS

    for flag, value in (
        ("--trials", args.trials),
        ("--workers", args.workers),
        ("--threads", args.threads),
    ):
        if value < 1:
            raise CommandError(f"{flag} must be at least 1, got {value}")
    decay = DECAY if args.ensemble_decay is None else args.ensemble_decay
    if not math.isfinite(decay):
        raise CommandError(f"--ensemble-decay must be a finite number, got {args.ensemble_decay}")
    average_with = tuple(args.average_with)
    # Compared by the file each names, not by spelling: `run/latest.ckpt` and
    # `./run/latest.ckpt` are one policy, and averaging one with itself only weights it twice.
    named = {Path(args.checkpoint).resolve(): "the policy being evaluated"}
    for partner in average_with:
        resolved = Path(partner).resolve()
        if resolved in named:
            raise CommandError(
                f"--average-with {partner} is {named[resolved]}; average it with other checkpoints"
            )
        named[resolved] = "given twice"
    try:
        policy = load_policy(args.checkpoint, average_with)
    except PolicyError as error:
        raise CommandError(str(error)) from None
    task = args.task or policy.details.get("task")
    if task not in TASKS:
        raise CommandError(f"unknown task {task!r}; use one of {', '.join(TASKS)}")
    log = args.log or str(Path(args.checkpoint).parent / f"eval_{task}.jsonl")
    bar = None
    if not args.quiet:
        from tqdm import tqdm

        bar = tqdm(
            total=args.trials,
            desc=f"eval {task}",
            unit="trial",
            file=sys.stderr,
            dynamic_ncols=True,
        )

    finished = [0]

    def progress(trial, done) -> None:  # noqa: ANN001
        finished[0] = len(done)
        if bar is not None:
            bar.n = len(done) - 1  # a resumed run starts past the trials it kept
            bar.set_postfix(
                success=f"{sum(t.success for t in done)}/{len(done)}",
                ms=f"{trial.policy_ms:.1f}",
                refresh=False,
            )
            bar.update(1)

    try:
        report, _, _ = evaluate_policy(
            args.checkpoint,
            task,
            args.trials,
            robot=args.robot,
            video_dir=args.video,
            videos=args.videos,
            trial_log=log,
            seed=args.seed,
            workers=args.workers,
            threads=args.threads,
            max_steps=args.max_steps,
            on_trial=progress,
            resume=args.resume,
            overwrite=args.overwrite,
            ensemble_decay=decay,
            average_with=average_with,
        )
    except (PolicyError, TrialLogError, WorkerCrashError) as error:
        raise CommandError(str(error)) from None
    except KeyboardInterrupt:
        if bar is not None:
            bar.close()
        print(
            f"automa eval: interrupted after {finished[0]} of {args.trials} trials; they are "
            f"in {log}: the same command with --resume runs the rest",
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED
    finally:
        if bar is not None:
            bar.close()
    summary = report.as_json()
    summary_path = Path(log).with_suffix(".json")
    from automa_dsl.files import atomic_write_text

    atomic_write_text(summary_path, json.dumps(summary, indent=2) + "\n")
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        low, high = report.wilson_95
        print(
            f"{task}: {report.successes}/{report.trials} succeeded "
            f"({report.success_rate:.0%}, 95% Wilson interval {low:.0%}-{high:.0%}); "
            f"policy {report.policy_ms_per_step:.1f} ms per control step "
            f"(p95 {report.policy_ms_p95:.1f}); {report.kind} policy"
            + (
                f" averaged with {len(average_with)} other{'s' if len(average_with) > 1 else ''}"
                if average_with
                else ""
            )
            + ", no LLM/VLM at run time"
            + (f"; {report.resumed} trials kept from the log" if report.resumed else "")
        )
        stages = report.stages
        if stages.get("scored"):
            print(
                "how far the trials got: "
                + ", ".join(f"{name} {stages[name]}" for name in STAGES if name in stages)
                + f" of {stages['scored']}"
                + (f" scored ({report.trials} in all)" if stages["scored"] < report.trials else "")
                + (
                    f"; the named object was knocked over in {report.tipped}"
                    if report.tipped is not None
                    else ""
                )
            )
        print(
            f"wrote {log} and {summary_path}" + (f"; videos in {args.video}" if args.video else "")
        )
    return EXIT_OK
