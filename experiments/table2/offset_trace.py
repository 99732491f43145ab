"""How far off a Sort policy's Offset module reads in closed loop, by where the hand is.

    python experiments/table2/offset_trace.py CKPT EVAL_LOG OUT.json [--trials N]
    python experiments/table2/offset_trace.py --summarise OUT.json

Offset (`field(target_offset)`, from target_offset.py) says where the named object is from
the hand, in decimetres. Held out on the demos it is a few millimetres off per axis, but the
demos hold few states where the hand goes down beside the object. This runs the checkpoint
again on the first N failed and the first N successful trials of an evaluation log (the same
episode seeds) and, at every step, compares the module's reading with the truth (the named
object's position minus the hand's). Steps are grouped by where the hand is:
- *held*: the object is in the hand;
- *fallen*: the object has tilted more than 45 degrees from how it stood (knocked over);
- *low, over it*: within 12 cm above the object's centre and within 1.5 cm of it across;
- *low, beside it*: as low, and 1.5 cm or more beside it across, where a grasp fails;
- *high*: anywhere else.
For each group it prints the steps, the mean horizontal error (cm) and the mean share of the
true horizontal offset the reading gives (1 reads it whole, 0 reads the hand as over it).
A rollout here is not the evaluation's own step for step (another process, another thread
count), so the rows are grouped by what happened here. `--summarise` prints the summary of a
trace written before.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

import numpy as np
from grasp_trace import failed_then_solved, logged_trials, rerun
from target_offset import DECIMETRES_PER_METRE

LOW_M = 0.12  # the hand this near above the object's centre is going down to it
BESIDE_M = 0.015  # and this far off it across is where the fingers land on its top
GROUPS = ("low, over it", "low, beside it", "high", "held", "fallen")


def offset_module(policy: Any) -> str:
    """The module labelled `field(target_offset)`; SystemExit if the policy has none."""
    for head in policy.plan.heads:
        if head.label == "field(target_offset)":
            return str(head.module)
    sys.exit("offset_trace.py: the policy has no module labelled field(target_offset)")


def group_of(truth_m: np.ndarray, held: bool = False, tilt_deg: float = 0.0) -> str:
    """Which group a step falls in: by whether the object is held or fallen, else by the true
    object-minus-hand offset in metres."""
    from automa_robot.stages import TIPPED_DEG

    if held:
        return "held"
    if tilt_deg > TIPPED_DEG:
        return "fallen"
    if not -LOW_M <= truth_m[2] <= 0.0:
        return "high"
    return "low, beside it" if np.hypot(*truth_m[:2]) >= BESIDE_M else "low, over it"


def trace_trial(policy: Any, task_env: Any, seed: int) -> dict[str, Any]:
    """One rollout on ``seed``: per group, the horizontal errors and the share read."""
    from automa_robot.stages import tilt_deg

    episode = task_env.reset(seed)
    policy.reset()
    start = task_env.named_object_box().rotation
    module = offset_module(policy)
    env = task_env.env
    robot = env.robots[0]
    site = robot.eef_site_id[robot.arms[0]]
    errors: dict[str, list[float]] = {name: [] for name in GROUPS}
    shares: dict[str, list[float]] = {name: [] for name in GROUPS}
    success = False
    for _ in range(task_env.spec.max_steps):
        action, extras = policy.act(task_env.last_obs, episode.instruction, task_env, True)
        read_m = np.asarray(extras["vectors"][module]) / DECIMETRES_PER_METRE
        truth_m = env.object_pos(env.target_index) - np.asarray(env.sim.data.site_xpos[site])
        tilt = tilt_deg(start, task_env.named_object_box())
        name = group_of(truth_m, task_env.named_object_held(), tilt)
        errors[name].append(float(np.hypot(*(read_m[:2] - truth_m[:2])) * 100.0))
        across = float(np.hypot(*truth_m[:2]))
        if across >= BESIDE_M:
            shares[name].append(float(read_m[:2] @ truth_m[:2]) / across**2)
        task_env.step(action)
        if task_env.success():
            success = True
            break
    return {
        "seed": seed,
        "object": episode.object_names[0],
        "success_here": success,
        "errors_cm": errors,
        "shares": shares,
    }


def summarise(rows: list[dict[str, Any]]) -> list[str]:
    """One line per outcome and group: steps, mean horizontal error, mean share read."""
    lines = []
    for label, wanted in (("failed here", False), ("succeeded here", True)):
        group = [r for r in rows if r["success_here"] == wanted]
        if not group:
            continue
        parts = []
        for name in GROUPS:
            errors = [e for r in group for e in r["errors_cm"].get(name, [])]
            shares = [s for r in group for s in r["shares"].get(name, [])]
            if not errors:
                continue
            share = f", share read {np.mean(shares):.2f}" if shares else ""
            parts.append(f"{name}: {len(errors)} steps, {np.mean(errors):.2f} cm off{share}")
        lines.append(f"{label} ({len(group)} trials): " + "; ".join(parts))
    return lines


def main(argv: list[str] | None = None) -> int:
    """Trace the trials, write OUT.json atomically and print the summary."""
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) == 2 and argv[0] == "--summarise":
        with open(argv[1]) as handle:
            rows = json.load(handle)["trials"]
        for line in summarise(rows):
            print(line)
        return 0
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint")
    parser.add_argument("eval_log")
    parser.add_argument("out")
    parser.add_argument("--trials", type=int, default=8, help="failures and successes each")
    args = parser.parse_args(argv)
    seeds = failed_then_solved(logged_trials(args.eval_log), args.trials)
    rows = rerun(args.checkpoint, seeds, args.out, trace_trial)
    for line in summarise(rows):
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
