"""Where a Sort policy's hand is when it first closes, and how far off its localiser was then.

    python experiments/table2/grasp_trace.py CKPT EVAL_LOG OUT.json [--trials N]

Runs the checkpoint again on the first N failed and the first N successful trials of an
evaluation log (the same episode seeds) and records, at the first close command:
- *gap*: the hand's distance (cm) to the named object's collision box, 0 inside it;
- *turn*: the angle (degrees, -90..90) between the hand's closing axis and the box's narrow
  horizontal side; a parallel gripper closes the same at +-180, and a box wider than the
  8 cm opening (the cereal box's 10 cm side) cannot be gripped near +-90;
- *held*: whether both finger pads touched the object before the hand opened again;
- *pixel error*: the localiser's point against the object's projected centre, at the close
  and over the 20 steps before it, with the centimetres one pixel spans there;
- *yaw read*: for a policy with a module labelled `field(object_yaw)`, the angle (degrees,
  -90..90) between the way that module says the object lies and the box's narrow side.
A rollout here is not the evaluation's own step for step (another process, another thread
count; a closed loop amplifies the last float digit), so a logged failure can succeed here;
rows are grouped by what happened here. Prints one line per trial and a summary by group.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from collections.abc import Callable
from typing import Any

import numpy as np

TRACE_STEPS = 400  # the first close comes within ~100 steps; retries follow
BEFORE_STEPS = 20


def _turn_degrees(hand_rotation: np.ndarray, box: Any) -> float:
    half = box.half_extents
    narrow = box.rotation[:, 0] if half[0] <= half[1] else box.rotation[:, 1]
    closing = hand_rotation[:, 0]
    angle = np.degrees(np.arctan2(closing[1], closing[0]) - np.arctan2(narrow[1], narrow[0]))
    return float((angle + 90.0) % 180.0 - 90.0)


def _yaw_module(policy: Any) -> str | None:
    """The module labelled `field(object_yaw)`, if the policy has one."""
    return next(
        (h.module for h in policy.plan.heads if h.label == "field(object_yaw)"),
        None,
    )


def _yaw_read_degrees(reading: list[float], box: Any) -> float:
    """Angle between the doubled yaw a module reads and the box's narrow side, -90..90."""
    from grasp_state import doubled_yaw

    truth = doubled_yaw(box)
    angle = np.arctan2(reading[1], reading[0]) - np.arctan2(truth[1], truth[0])
    return float((np.degrees(angle) / 2.0 + 90.0) % 180.0 - 90.0)


def trace_trial(policy: Any, task_env: Any, seed: int) -> dict[str, Any]:
    """One rollout on ``seed``: the first close and what led up to it."""
    from automa_robot.experts import SortExpert
    from automa_robot.projection import CameraProjector
    from automa_robot.rollout import grip_position

    episode = task_env.reset(seed)
    policy.reset()
    expert = SortExpert(task_env)  # for its geometry and grasp test only; it does not act
    size = task_env.image_size
    projector = CameraProjector(task_env.env, task_env.camera, size, size)
    localiser = policy.localisers[0]
    errors: list[float] = []
    first: dict[str, Any] | None = None
    held = False
    success = False
    for step in range(min(TRACE_STEPS, task_env.spec.max_steps)):
        action, extras = policy.act(task_env.last_obs, episode.instruction, task_env, True)
        centre = task_env.object_points()[0]
        truth = projector.project(centre[None])[0]
        errors.append(float(np.linalg.norm(np.asarray(extras["points"][localiser]) - truth)))
        closing = bool(action[-1] > 0)
        if first is None and closing:
            box = task_env.named_object_box()
            beside = projector.project((centre + np.array([0.01, 0.0, 0.0]))[None])[0]
            first = {
                "step": step,
                "gap_cm": round(box.gap(grip_position(task_env)) * 100.0, 2),
                "turn_deg": round(_turn_degrees(expert.eef_rot(), box), 1),
                "pixel_error": round(errors[-1], 2),
                "pixel_error_before": round(float(np.mean(errors[-BEFORE_STEPS:])), 2),
                "cm_per_pixel": round(1.0 / float(np.linalg.norm(beside - truth)), 2),
            }
            yaw_module = _yaw_module(policy)
            if yaw_module is not None:
                reading = extras["vectors"][yaw_module]
                first["yaw_read_deg"] = round(_yaw_read_degrees(reading, box), 1)
        if first is not None and "opened_at" not in first and closing and not held:
            held = expert.grasping(expert.obj)
        if first is not None and not closing and step > first["step"]:
            first.setdefault("opened_at", step)
        task_env.step(action)
        if task_env.success():
            success = True
            break
    return {
        "seed": seed,
        "object": episode.object_names[0],
        "success_here": success,
        "first_close": first,
        "held": held,
    }


def summarise(rows: list[dict[str, Any]]) -> list[str]:
    """Median gap, pixel error and turn at the first close, for failures and successes here."""
    lines = []
    for label, wanted in (("failed here", False), ("succeeded here", True)):
        group = [r for r in rows if r["success_here"] == wanted and r["first_close"]]
        if not group:
            continue
        closes = [r["first_close"] for r in group]
        cereal = [r["first_close"] for r in group if "cereal" in r["object"].lower()]
        held = sum(r["held"] for r in group)
        lines.append(
            f"{label}: {len(group)} trials, held at the first close {held}, "
            f"off the object (gap > 0.5 cm) {sum(c['gap_cm'] > 0.5 for c in closes)}, "
            f"pixel error at the close {statistics.median(c['pixel_error'] for c in closes):.2f} "
            f"(20 steps before {statistics.median(c['pixel_error_before'] for c in closes):.2f}), "
            f"{statistics.median(c['cm_per_pixel'] for c in closes):.2f} cm/px; cereal turns "
            + (", ".join(f"{c['turn_deg']:+.0f}" for c in cereal) or "none")
            + (
                "; the yaw read at those closes "
                + ", ".join(f"{c['yaw_read_deg']:+.0f}" for c in cereal)
                if cereal and all("yaw_read_deg" in c for c in cereal)
                else ""
            )
        )
    return lines


def policy_env(policy: Any) -> Any:
    """A TaskEnv of the policy's task, image size, camera and the extra cameras it reads."""
    from automa_robot.tasks import TaskEnv

    return TaskEnv(
        policy.details.get("task", "sort"),
        "Panda",
        int(policy.details.get("image_size", 128)),
        policy.details.get("camera", "agentview"),
        extra_cameras=policy.extra_cameras(),
    )


def rerun(
    checkpoint: str,
    seeds: list[int],
    out: str,
    trace: Callable[[Any, Any, int], dict[str, Any]],
) -> list[dict[str, Any]]:
    """``trace(policy, task_env, seed)`` for each seed, printed; OUT is written atomically."""
    import torch

    from automa_dsl.files import atomic_write_text
    from automa_robot.rollout import Policy

    torch.set_num_threads(1)
    policy = Policy.load(checkpoint)
    task_env = policy_env(policy)
    rows = []
    try:
        for seed in seeds:
            row = trace(policy, task_env, seed)
            rows.append(row)
            print(json.dumps(row), flush=True)
    finally:
        task_env.close()
    atomic_write_text(out, json.dumps({"checkpoint": checkpoint, "trials": rows}, indent=1))
    return rows


def logged_trials(eval_log: str) -> list[dict[str, Any]]:
    """The trials of an evaluation log."""
    with open(eval_log) as handle:
        return [json.loads(line) for line in handle if line.strip()]


def failed_then_solved(logged: list[dict[str, Any]], trials: int) -> list[int]:
    """The seeds of the first ``trials`` failed and then the first ``trials`` solved trials."""
    seeds = [t["seed"] for t in logged if not t["success"]][:trials]
    return seeds + [t["seed"] for t in logged if t["success"]][:trials]


def main(argv: list[str] | None = None) -> int:
    """Trace the trials, write OUT.json atomically and print the summary."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint")
    parser.add_argument("eval_log")
    parser.add_argument("out")
    parser.add_argument("--trials", type=int, default=16, help="failures and successes each")
    args = parser.parse_args(argv)
    seeds = failed_then_solved(logged_trials(args.eval_log), args.trials)
    rows = rerun(args.checkpoint, seeds, args.out, trace_trial)
    for line in summarise(rows):
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
