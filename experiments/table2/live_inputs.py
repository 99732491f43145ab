"""Whether a policy reads a demo's states the same live as from the dataset, through the lift.

    python experiments/table2/live_inputs.py CKPT DATASET OUT.json [--demos N] [--after N]

In closed loop Sort-dist's Offset (`field(target_offset)`, target_offset.py) reads a held,
rising object sinking below the hand (`carry_trace.py --window`); on held-out demos it does
not (`offset_lift.py`). Those two read their inputs by different paths: evaluation builds
them from the live env (`Policy.inputs`), training and inspect from the stored arrays. This
sets the env to each stored state of the first N held-out demos that lift the named object,
from 6 steps before the lift to N after it, renders and observes it as evaluation does, and
compares Offset's reading with the one on the stored inputs (cm), and the live frame with
the stored one (mean grey-level difference). Readings that agree put the drift in the
closed-loop states, not in how the inputs are built.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

import h5py
import numpy as np
from grasp_trace import policy_env
from offset_lift import CM_PER_DM, lift_step

from automa_robot.inspect import load_split, predict
from automa_robot.policy_data import z_parameters

BEFORE = 6


def report(checkpoint: str, dataset: str, demos: int, after: int) -> dict[str, Any]:
    """Per compared step: Offset live and stored (cm), the truth, and the frame difference."""
    from localiser_errors import sample_steps
    from offset_trace import offset_module

    loaded = load_split(checkpoint, dataset, "val", max_demos=demos)
    policy = loaded.policy
    module = offset_module(policy)
    mean, std = z_parameters(policy.stats["field/target_offset"])
    stored = np.concatenate([out.predictions[module].numpy() for _, out in predict(loaded)])
    stored = stored * std + mean
    demo_of, step_of = sample_steps(loaded)
    camera = policy.details.get("camera", "agentview")
    task_env = policy_env(policy)
    steps: list[dict[str, Any]] = []
    try:
        with h5py.File(dataset, "r") as handle:
            for index, record in enumerate(loaded.records):
                group = handle["data"][record.name]
                lift = lift_step(group, record.slots["object"])
                if lift is None:
                    continue
                states = group["states"][:]
                task_env.reset(int(group.attrs["seed"]))
                sim = task_env.env.sim
                rows = {int(step_of[row]): row for row in np.flatnonzero(demo_of == index)}
                for step in range(max(0, lift - BEFORE), min(lift + after + 1, len(states))):
                    if step not in rows:
                        continue
                    sim.set_state_from_flattened(states[step])
                    sim.forward()
                    obs = task_env.env._get_observations(force_update=True)
                    task_env.last_obs = obs
                    _, output = policy.chunk(obs, record.instruction, task_env, True)
                    live = np.asarray(policy.vector_readings(output)[module])
                    frame = group[f"obs/{camera}_image"][step].astype(np.int16)
                    steps.append(
                        {
                            "demo": record.name,
                            "from_lift": step - lift,
                            "stored_cm": np.round(stored[rows[step]] * CM_PER_DM, 2).tolist(),
                            "live_cm": np.round(live * CM_PER_DM, 2).tolist(),
                            "true_cm": np.round(
                                group["labels/target_offset"][step] * CM_PER_DM, 2
                            ).tolist(),
                            "frame_difference": round(
                                float(np.abs(obs[f"{camera}_image"] - frame).mean()), 3
                            ),
                        }
                    )
    finally:
        task_env.close()
    difference = np.array([np.subtract(s["live_cm"], s["stored_cm"]) for s in steps])
    return {
        "checkpoint": checkpoint,
        "dataset": dataset,
        "steps": steps,
        "live_less_stored_cm": {
            "mean": np.round(difference.mean(axis=0), 3).tolist(),
            "largest": np.round(np.abs(difference).max(axis=0), 3).tolist(),
        },
        "frame_difference_largest": max(s["frame_difference"] for s in steps),
    }


def main() -> None:
    """Write OUT.json atomically and print the summary."""
    from automa_dsl.files import atomic_write_text

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint")
    parser.add_argument("dataset")
    parser.add_argument("out")
    parser.add_argument("--demos", type=int, default=4, help="held-out demos to load")
    parser.add_argument("--after", type=int, default=12)
    args = parser.parse_args()
    result = report(args.checkpoint, args.dataset, args.demos, args.after)
    atomic_write_text(args.out, json.dumps(result, indent=1))
    summary = result["live_less_stored_cm"]
    print(
        f"{len(result['steps'])} steps: Offset live less stored, mean {summary['mean']} cm, "
        f"largest {summary['largest']} cm; frames differ by at most "
        f"{result['frame_difference_largest']:.2f} grey levels on average"
    )


if __name__ == "__main__":
    main()
