"""Collection throughput: env steps/s of automa's fast render path against robosuite's default.

Both paths run the same scripted-expert episodes (same seeds) in the same process:
  default: use_camera_obs=True with robosuite's default render settings (shadows,
           reflections, skybox, MSAA) and its default hard reset;
  fast:    shadows, reflections, skybox and MSAA off, hard_reset=False, plus the per-step
           pixel labels (projection and visibility) that collection records.
Resets are included in the timing, as they are in collection.

    .venv/bin/python bench/bench_collect.py [--tasks stack sort] [--episodes 3] [--image 128]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from automa_dsl.files import atomic_write_text  # noqa: E402

RESULTS = Path(__file__).parent / "results" / "collect.json"


def measure(task: str, fast: bool, episodes: int, image: int) -> dict[str, float]:
    """Steps/s over ``episodes`` expert episodes, including env creation-free resets."""
    from automa_robot.episode import run_episode
    from automa_robot.experts import make_expert
    from automa_robot.tasks import TaskEnv

    task_env = TaskEnv(task, image_size=image, fast_render=fast)
    steps = 0
    started = time.perf_counter()
    for seed in range(episodes):
        if fast:
            demo = run_episode(task_env, seed)
            steps += demo.num_samples
        else:
            task_env.reset(seed)
            for step, action in enumerate(make_expert(task_env).actions()):
                if step >= task_env.spec.max_steps:
                    break
                task_env.step(action)
                steps += 1
    seconds = time.perf_counter() - started
    task_env.close()
    return {"steps": steps, "seconds": seconds, "steps_per_s": steps / seconds}


def main() -> None:
    """Run both paths per task, print a table and write the JSON results."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", default=["stack", "sort"])
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--image", type=int, default=128)
    args = parser.parse_args()
    rows = []
    for task in args.tasks:
        default = measure(task, fast=False, episodes=args.episodes, image=args.image)
        fast = measure(task, fast=True, episodes=args.episodes, image=args.image)
        rows.append(
            {
                "task": task,
                "default_steps_per_s": round(default["steps_per_s"], 2),
                "fast_steps_per_s": round(fast["steps_per_s"], 2),
                "ratio": round(fast["steps_per_s"] / default["steps_per_s"], 2),
                "steps": {"default": default["steps"], "fast": fast["steps"]},
            }
        )
    print(f"{'task':<12}{'default steps/s':>17}{'fast steps/s':>14}{'ratio':>8}")
    for row in rows:
        print(
            f"{row['task']:<12}{row['default_steps_per_s']:>17.1f}"
            f"{row['fast_steps_per_s']:>14.1f}{row['ratio']:>7.2f}x"
        )
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "image": args.image,
        "episodes_per_path": args.episodes,
        "mujoco_gl": os.environ.get("MUJOCO_GL"),
        "cpus": os.cpu_count(),
        "machine": platform.machine(),
        "rows": rows,
    }
    atomic_write_text(RESULTS, json.dumps(payload, indent=2) + "\n")
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
