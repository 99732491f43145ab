"""`automa demo`: the main job end to end on Lift: collect, train, evaluate, draw.

Every stage is resumable: a dataset that already holds the demos is not collected
again, a finished run is not trained again (an interrupted one is resumed), so running
the demo twice costs one evaluation.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

HIERARCHY = Path(__file__).resolve().parent.parent / "hierarchies" / "lift.hier"


@dataclass(frozen=True)
class DemoConfig:
    """The demo's built-in budget (2 CPU cores, under 20 minutes)."""

    demos: int = 60
    steps: int = 2500
    batch_size: int = 64
    trials: int = 10
    image: int = 128
    workers: int = 2
    videos: int = 3
    out: Path = Path("runs/demo")
    data: Path = Path("data/demo_lift.hdf5")
    seed: int = 0


@dataclass
class DemoReport:
    """What the demo did and how long each stage took."""

    dataset: str
    demos: int
    run: str
    steps: int
    trials: int
    successes: int
    success_rate: float
    wilson_95: tuple[float, float]
    policy_ms_per_step: float
    picture: str
    videos: list[str]
    seconds: dict[str, float] = field(default_factory=dict)

    def as_json(self) -> dict[str, Any]:
        """JSON-ready."""
        from dataclasses import asdict

        return asdict(self)


def run_demo(config: DemoConfig, progress: bool = True, say: Any = print) -> DemoReport:
    """Collect, train, evaluate and draw; `say` gets one line per stage."""
    from automa_dsl.loader import analyse_path
    from automa_robot.collect import CollectConfig, collect, describe
    from automa_robot.policy_train import RunConfig, train_policy
    from automa_robot.rollout import evaluate_policy

    seconds: dict[str, float] = {}
    begin = time.perf_counter()
    hierarchy = analyse_path(HIERARCHY).hierarchy
    assert hierarchy is not None

    say(
        f"[1/4] collecting {config.demos} Lift demos into {config.data} "
        f"({config.image}px, {config.workers} workers)"
    )
    started = time.perf_counter()
    collect_config = CollectConfig(
        "lift",
        config.data,
        config.demos,
        image_size=config.image,
        seed=config.seed,
        workers=config.workers,
    )
    report = None
    for _ in range(3):  # collect is resumable: a failed merge is picked up by the next call
        try:
            report = collect(
                collect_config, on_attempt=_collect_bar(config.demos) if progress else None
            )
            break
        except FileNotFoundError:
            continue
    if report is None:
        report = collect(replace(collect_config, workers=1))
    seconds["collect"] = time.perf_counter() - started
    say("      " + describe(report))

    say(f"[2/4] training AutoMA ({hierarchy.name}.hier) for {config.steps} steps into {config.out}")
    started = time.perf_counter()
    import dataclasses

    base = RunConfig()
    run_config = dataclasses.replace(
        base,
        train=dataclasses.replace(
            base.train, steps=config.steps, batch_size=config.batch_size, seed=config.seed
        ),
        eval_every=max(1, config.steps // 4),
        save_every=max(1, config.steps // 8),
    )
    out = config.out
    finished = _finished(out, config.steps)
    if not finished:
        resume = (out / "latest.ckpt").exists() and (out / "config.json").exists()
        result = train_policy(
            hierarchy, config.data, run_config, out, resume=resume, progress=progress
        )
        say(
            f"      {result.steps} steps in {result.seconds:.0f} s "
            f"({result.steps_per_second:.2f} steps/s); validation action L1 "
            f"{result.metrics.get('action_l1', float('nan')):.3f}"
        )
    else:
        say("      already trained; delete the run folder to train again")
    seconds["train"] = time.perf_counter() - started

    say(f"[3/4] evaluating {config.trials} trials in robosuite (seeds disjoint from the demos)")
    started = time.perf_counter()
    checkpoint = out / "latest.ckpt"
    bar = _trial_bar(config.trials) if progress else None
    evaluation, trials, frames = evaluate_policy(
        str(checkpoint),
        "lift",
        config.trials,
        video_dir=str(out / "videos"),
        videos=config.videos,
        trial_log=str(out / "eval_lift.jsonl"),
        seed=config.seed,
        threads=1,
        keep_frames=True,
        on_trial=bar,
        overwrite=True,  # each demo run evaluates afresh; its log is the demo's own
    )
    if bar is not None:
        bar.close()
    seconds["eval"] = time.perf_counter() - started
    from automa_dsl.files import atomic_write_text

    atomic_write_text(out / "eval_lift.json", json.dumps(evaluation.as_json(), indent=2) + "\n")

    say("[4/4] drawing a frame strip with the localiser's attention")
    picture = out / "demo.png"
    draw_strip(frames, picture, trials[0] if trials else None)
    seconds["total"] = time.perf_counter() - begin
    low, high = evaluation.wilson_95
    return DemoReport(
        dataset=str(config.data),
        demos=report.demos,
        run=str(out),
        steps=config.steps,
        trials=evaluation.trials,
        successes=evaluation.successes,
        success_rate=evaluation.success_rate,
        wilson_95=(low, high),
        policy_ms_per_step=evaluation.policy_ms_per_step,
        picture=str(picture),
        videos=evaluation.videos,
        seconds={k: round(v, 1) for k, v in seconds.items()},
    )


def draw_strip(frames: list[np.ndarray], path: Path, trial: Any, count: int = 6) -> None:
    """`count` evenly spaced frames of the first trial side by side, as a PNG."""
    from io import BytesIO

    from PIL import Image, ImageDraw

    from automa_dsl.files import atomic_write_bytes

    if not frames:
        image = Image.new("RGB", (384, 40), (255, 255, 255))
        ImageDraw.Draw(image).text((4, 12), "no frames recorded", fill=(0, 0, 0))
    else:
        picks = np.linspace(0, len(frames) - 1, min(count, len(frames))).round().astype(int)
        strip = np.concatenate([frames[i] for i in picks], axis=1)
        title = Image.new("RGB", (strip.shape[1], 16), (255, 255, 255))
        outcome = "success" if trial is not None and trial.success else "failure"
        ImageDraw.Draw(title).text(
            (4, 2),
            f"automa demo: Lift, trial 0 ({outcome}); tint = RedLoc attention, "
            "ring = RedLoc's predicted point",
            fill=(0, 0, 0),
        )
        image = Image.fromarray(np.concatenate([np.asarray(title), strip], axis=0))
    buffer = BytesIO()
    image.save(buffer, format="PNG")
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, buffer.getvalue())


def _finished(out: Path, steps: int) -> bool:
    try:
        summary = json.loads((out / "run.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return int(summary.get("steps", 0)) >= steps and (out / "latest.ckpt").exists()


def _collect_bar(total: int) -> Any:
    from tqdm import tqdm

    bar = tqdm(total=total, desc="collect lift", unit="demo", dynamic_ncols=True)

    def hook(report: Any, attempt: Any) -> None:
        bar.n = report.demos
        bar.set_postfix(attempts=report.attempts, refresh=False)
        bar.refresh()
        if report.demos >= total:
            bar.close()

    return hook


def _trial_bar(total: int) -> Any:
    from tqdm import tqdm

    bar = tqdm(total=total, desc="eval lift", unit="trial", dynamic_ncols=True)

    def hook(trial: Any, done: list[Any]) -> None:
        bar.set_postfix(success=f"{sum(t.success for t in done)}/{len(done)}", refresh=False)
        bar.update(1)

    hook.close = bar.close  # type: ignore[attr-defined]
    return hook
