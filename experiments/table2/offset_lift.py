"""What a Sort policy's Offset module and gripper command read on held-out demos after the lift.

    python experiments/table2/offset_lift.py CKPT DATASET OUT.json [--after N]

In closed loop (`carry_trace.py --window`) the policies that open the hand on an object they
hold read it, through Offset (`field(target_offset)`, target_offset.py), sinking below the
rising hand, and the gripper command falls with it. This asks whether the demos show the
same: on the run's held-out demos, for each step from the lift (the named object first 3 cm
above where it lay) to N steps after it, Offset's vertical error (read less true, cm;
negative reads the object below where it is) and the gripper command of the predicted
chunk's first row, over the demos where the hand still holds the object. If the module
drifts here too, the drift is learnt from the demos; if not, it comes from states the
demos do not show.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

import h5py
import numpy as np

from automa_robot.inspect import load_split, predict
from automa_robot.policy_data import z_parameters

LIFT_M = 0.03
CM_PER_DM = 10.0


def lift_step(group: h5py.Group, object_name: str) -> int | None:
    """The first step of a stored demo where ``object_name`` is LIFT_M above where it lay."""
    names = json.loads(group.attrs["object_names"])
    height = group["labels/object_pos"][:, names.index(object_name), 2]
    lifted = np.flatnonzero(height - height[0] >= LIFT_M)
    return int(lifted[0]) if lifted.size else None


def held_after_lift(loaded: Any, dataset: str, after: int) -> dict[int, list[tuple[int, str]]]:
    """For each k in 0..after: (sample row, named object) of the loaded demos whose hand still
    holds the object k steps after the lift."""
    from localiser_errors import sample_steps

    demo_of, step_of = sample_steps(loaded)
    picked: dict[int, list[tuple[int, str]]] = {k: [] for k in range(after + 1)}
    with h5py.File(dataset, "r") as handle:
        for index, record in enumerate(loaded.records):
            group = handle["data"][record.name]
            held = group["labels/held"][:]
            named = record.slots["object"]
            lift = lift_step(group, named)
            if lift is None:
                continue
            by_step = {int(step_of[row]): int(row) for row in np.flatnonzero(demo_of == index)}
            for k in range(after + 1):
                step = lift + k
                if step in by_step and held[step]:
                    picked[k].append((by_step[step], named))
    return picked


def report(checkpoint: str, dataset: str, after: int) -> dict[str, Any]:
    """Per step after the lift: Offset's vertical error and the gripper command, held out."""
    from offset_trace import offset_module

    loaded = load_split(checkpoint, dataset, "val")
    policy = loaded.policy
    module = offset_module(policy)
    offset_mean, offset_std = z_parameters(policy.stats["field/target_offset"])
    width = len(policy.action_mean)
    read, true, grip = [], [], []
    for batch, output in predict(loaded):
        read.append(output.predictions[module].numpy() * offset_std + offset_mean)
        true.append(batch.labels[module].numpy() * offset_std + offset_mean)
        chunk = output.predictions[loaded.plan.output].numpy()[:, : width * policy.horizon]
        first = chunk.reshape(len(chunk), policy.horizon, width)[:, 0, -1]
        grip.append(first * policy.action_std[-1] + policy.action_mean[-1])
    read_all, true_all, grip_all = np.concatenate(read), np.concatenate(true), np.concatenate(grip)
    rows: dict[int, dict[str, list[float]]] = {
        k: {"error": [], "grip": []} for k in range(after + 1)
    }
    for k, held_rows in held_after_lift(loaded, dataset, after).items():
        for row, _ in held_rows:
            rows[k]["error"].append(float(read_all[row, 2] - true_all[row, 2]) * CM_PER_DM)
            rows[k]["grip"].append(float(grip_all[row]))
    return {
        "checkpoint": checkpoint,
        "dataset": dataset,
        "steps_after_lift": {
            str(k): {
                "demos": len(v["error"]),
                "z_error_cm_median": float(np.median(v["error"])) if v["error"] else None,
                "z_error_cm_p10": float(np.percentile(v["error"], 10)) if v["error"] else None,
                "grip_median": float(np.median(v["grip"])) if v["grip"] else None,
                "grip_below_0": int(np.sum(np.asarray(v["grip"]) < 0)),
            }
            for k, v in rows.items()
        },
    }


def main() -> None:
    """Write OUT.json atomically and print one line per step after the lift."""
    from automa_dsl.files import atomic_write_text

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint")
    parser.add_argument("dataset")
    parser.add_argument("out")
    parser.add_argument("--after", type=int, default=12)
    args = parser.parse_args()
    result = report(args.checkpoint, args.dataset, args.after)
    atomic_write_text(args.out, json.dumps(result, indent=1))
    for k, row in result["steps_after_lift"].items():
        print(
            f"lift+{k:>2}: {row['demos']:3d} demos holding, Offset z error median "
            f"{row['z_error_cm_median']:+.2f} cm (10th percentile {row['z_error_cm_p10']:+.2f}), "
            f"gripper median {row['grip_median']:+.2f}, below 0 in {row['grip_below_0']}"
        )


if __name__ == "__main__":
    main()
