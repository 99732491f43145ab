"""What a Sort policy does with an object it lifted and never carried over its bin.

    python experiments/table2/carry_trace.py CKPT EVAL_LOG OUT.json [--trials N] [--stage S]

Runs the checkpoint again on the first N trials of an evaluation log whose stage is
`lifted` (or another `--stage`, e.g. `success` for carries to hold the failed ones against;
the same episode seeds) and records, from the step the named object first rose
3 cm above where it lay:
- *held steps*: how long both finger pads stayed on it, and the finger opening (cm) then;
- *opened*: the first step the policy commanded an open while the pads were on it;
- *dropped*: the object fell back below 3 cm while the hand was away from it;
- the hand's and the object's nearest approach to the goal (cm, seen from above), and
  where the hand was at the end: over the goal, over another bin compartment, or elsewhere;
- *gripper*: the share of steps the policy commanded a close after the lift;
- for a hierarchy with a category module of (empty, held): the steps it said `empty` while
  the pads were on the object, and what it said when the hand opened on it;
- with `--window`, the steps from WINDOW before the lift to WINDOW after it (or after the
  first open, if later): the hand's height, the finger opening and what the pose module
  read of it, the gripper command of the chunk made that step (its first row and its mean)
  and the one acted on after the chunks' ensemble, to tell a hand that slipped from one the
  policy opened, and a flip of the command from a drift; and how far each localiser's point
  lies from the named object's projection into the image (px), to tell an Offset that
  drifted on its own from one handed a point that stayed behind; and the hand's rotation
  (axis-angle as recorded, before canonical_pose makes it continuous for Arm) and how far
  the object has tilted from how it stood.
A rollout here is not the evaluation's own step for step (another process, another thread
count), so a logged failure can succeed here; such rows are counted apart.
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter, deque
from typing import Any

import numpy as np

LIFT_M = 0.03
NEAR_GOAL_M = 0.04
HELD = ("empty", "held")


def _field_module(policy: Any, key: str) -> str | None:
    """The module labelled `field(key)`, if the policy has one."""
    return next((h.module for h in policy.plan.heads if h.label == f"field({key})"), None)


def _projector(task_env: Any) -> Any:
    """The policy's own camera's projector, at the size its images are read."""
    from automa_robot.projection import CameraProjector

    size = task_env.image_size
    return CameraProjector(task_env.env, task_env.camera, size, size)


def _localiser_errors(
    policy: Any, projector: Any, extras: dict[str, Any], centre: np.ndarray
) -> dict[str, float]:
    """Per localiser on the policy's own camera: its point's distance (px) from the named
    object's projection (a wrist localiser is left out: another camera's pixels)."""
    primary = f"{policy.details.get('camera', 'agentview')}_image"
    truth = projector.project(np.asarray(centre, dtype=np.float64))
    return {
        module: round(float(np.linalg.norm(np.asarray(point) - truth)), 1)
        for module, point in (extras.get("points") or {}).items()
        if policy.bindings[policy.localiser_image(module)] == primary
    }


def trace_trial(policy: Any, task_env: Any, seed: int, window: int = 0) -> dict[str, Any]:
    """One rollout on ``seed``: the carry after the first lift."""
    from automa_robot.rollout import eef_pose, grip_position
    from automa_robot.stages import tilt_deg

    episode = task_env.reset(seed)
    policy.reset()
    # The hand pose's last value is the finger opening; target_offset (target_offset.py) is
    # the object from the hand in decimetres.
    pose_module = _field_module(policy, "robot0_eef_pose")
    offset_module = _field_module(policy, "target_offset")
    offset_error_at_open: list[float] | None = None
    before: deque[dict[str, Any]] = deque(maxlen=window)
    steps_seen: list[dict[str, Any]] = []
    # A category module of (empty, held) is read each step: what it said while the hand held.
    held_module = next(
        (h.module for h in policy.plan.heads if h.type == "category" and h.classes == HELD),
        None,
    )
    reading = held_module is not None or bool(window)
    projector = _projector(task_env) if window else None
    held_said_empty = 0
    said_at_open: str | None = None
    grip_cm: float | None = None
    start_height = float(task_env.object_points()[0][2])
    start_rotation = task_env.named_object_box().rotation
    goal = np.asarray(task_env.goal_point(), dtype=np.float64)
    lifted_at: int | None = None
    held_steps = closing_steps = after = 0
    opened_while_held_at: int | None = None
    dropped_at: int | None = None
    nearest_hand = nearest_object = float("inf")
    success = False
    was_held = False
    step = 0
    for step in range(task_env.spec.max_steps):
        action, extras = policy.act(task_env.last_obs, episode.instruction, task_env, reading)
        task_env.step(action)
        said = (extras.get("categories") or {}).get(held_module) if held_module else None
        centre = task_env.object_points()[0]
        hand = grip_position(task_env)
        lift = float(centre[2]) - start_height
        if window:
            read = (extras.get("vectors") or {}).get(pose_module) if pose_module else None
            record = {
                "step": step,
                "hand_cm": round(float(hand[2] - start_height) * 100.0, 1),
                "open_cm": round(
                    float(np.abs(task_env.last_obs["robot0_gripper_qpos"]).sum()) * 100, 2
                ),
                "read_open_cm": round(read[-1] * 100, 2) if read else None,
                "chunk_first": round(float(extras["chunk"][0, -1]), 2),
                "chunk_mean": round(float(extras["chunk"][:, -1].mean()), 2),
                "acted": round(float(action[-1]), 2),
                "held": bool(task_env.named_object_held()),
                # The object from the hand (cm, world frame) and what the other vector
                # modules read, to see which input moved when the command did.
                "object_from_hand_cm": [round(float(v) * 100.0, 1) for v in centre - hand],
                "vectors": {
                    module: [round(v, 3) for v in values]
                    for module, values in (extras.get("vectors") or {}).items()
                    if module != pose_module
                },
                "localiser_error_px": _localiser_errors(policy, projector, extras, centre),
                "hand_rotvec": [
                    round(float(v), 3) for v in eef_pose(task_env, task_env.last_obs)[3:6]
                ],
                "object_tilt_deg": round(tilt_deg(start_rotation, task_env.named_object_box()), 1),
            }
            last = max(lifted_at or step, opened_while_held_at or 0)
            if lifted_at is None and lift < LIFT_M:
                before.append(record)
            elif step <= last + window:
                steps_seen.append(record)
        if lifted_at is None and lift >= LIFT_M:
            lifted_at = step
        if lifted_at is not None:
            after += 1
            held = task_env.named_object_held()
            closing = bool(action[-1] > 0)
            held_steps += held
            if said is not None and held:
                held_said_empty += said == "empty"
            closing_steps += closing
            # The hand lets go a few steps after the open command, so "held" is the step before.
            if held and grip_cm is None:
                grip_cm = round(
                    float(np.abs(task_env.last_obs["robot0_gripper_qpos"]).sum()) * 100, 2
                )
            if not closing and was_held and opened_while_held_at is None:
                opened_while_held_at = step
                said_at_open = said
                offset_read = (
                    record["vectors"].get(offset_module) if window and offset_module else None
                )
                if offset_read:
                    # Read less true, cm: negative z is the object read below where it is.
                    true_offset = record["object_from_hand_cm"]
                    offset_error_at_open = [
                        round(value * 10.0 - true, 1)
                        for value, true in zip(offset_read, true_offset, strict=True)
                    ]
            was_held = held
            if dropped_at is None and lift < LIFT_M and np.linalg.norm(hand - centre) > 0.05:
                dropped_at = step
            nearest_hand = min(nearest_hand, float(np.linalg.norm(hand[:2] - goal[:2])))
            if lift >= LIFT_M:
                nearest_object = min(nearest_object, float(np.linalg.norm(centre[:2] - goal[:2])))
        if task_env.success():
            success = True
            break
    hand = grip_position(task_env)
    windowed = (
        {"window": list(before) + steps_seen, "offset_error_at_open_cm": offset_error_at_open}
        if window
        else {}
    )
    return {
        **windowed,
        "seed": seed,
        "object": episode.object_names[0],
        "success_here": success,
        "lifted_at": lifted_at,
        "steps_after_lift": after,
        "held_steps": held_steps,
        "closing_share": round(closing_steps / after, 2) if after else None,
        "opened_while_held_at": opened_while_held_at,
        "held_said_empty": held_said_empty if reading else None,
        "said_at_open": said_at_open,
        "grip_cm": grip_cm,
        "dropped_at": dropped_at,
        "hand_nearest_goal_cm": round(nearest_hand * 100.0, 1),
        "object_nearest_goal_cm": round(nearest_object * 100.0, 1),
        "hand_end_from_goal_cm": round(float(np.linalg.norm(hand[:2] - goal[:2])) * 100.0, 1),
        "hand_end_height_cm": round(float(hand[2] - start_height) * 100.0, 1),
        "goal_from_start_cm": round(
            float(np.linalg.norm(goal[:2] - np.asarray(task_env.object_points()[0][:2]))) * 100.0, 1
        ),
    }


def summarise(rows: list[dict[str, Any]]) -> list[str]:
    """How the carries that failed here ended."""
    failed = [r for r in rows if not r["success_here"] and r["lifted_at"] is not None]
    if not failed:
        return ["no trial lifted and failed here"]
    kinds: Counter[str] = Counter()
    for row in failed:
        opened = row["opened_while_held_at"] is not None
        over_goal = row["hand_nearest_goal_cm"] <= NEAR_GOAL_M * 100.0
        if row["held_steps"] == 0:
            kinds["pushed it up without holding it"] += 1
        elif opened and not over_goal:
            kinds["opened the hand before the goal"] += 1
        elif opened:
            kinds["opened the hand over the goal and missed"] += 1
        elif row["dropped_at"] is not None:
            kinds["slipped out of a closed hand"] += 1
        elif over_goal:
            kinds["held it over the goal and did not let go"] += 1
        else:
            kinds["held it and never went over the goal"] += 1
    return [
        f"{len(failed)} failed here after a lift "
        f"({sum(r['success_here'] for r in rows)} of {len(rows)} succeeded here): "
        + ", ".join(f"{kind} {count}" for kind, count in kinds.most_common())
    ]


def main(argv: list[str] | None = None) -> int:
    """Trace the trials, write OUT.json atomically and print the summary."""
    from grasp_trace import logged_trials, rerun

    from automa_robot.stages import STAGES

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint")
    parser.add_argument("eval_log")
    parser.add_argument("out")
    parser.add_argument("--trials", type=int, default=16)
    parser.add_argument("--skip", type=int, default=0, help="start at this trial of the stage")
    parser.add_argument("--window", type=int, default=0, help="steps each side of the lift")
    parser.add_argument(
        "--stage",
        default="lifted",
        choices=STAGES,
        help="the logged stage of the trials run",
    )
    args = parser.parse_args(argv)
    logged = logged_trials(args.eval_log)
    chosen = [t["seed"] for t in logged if t.get("stage") == args.stage]
    seeds = chosen[args.skip : args.skip + args.trials]
    rows = rerun(
        args.checkpoint,
        seeds,
        args.out,
        lambda policy, task_env, seed: trace_trial(policy, task_env, seed, args.window),
    )
    for line in summarise(rows):
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
