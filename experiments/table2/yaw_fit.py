"""How far a module labelled `field(object_yaw)` reads the way each object lies, offline.

Usage: python experiments/table2/yaw_fit.py CKPT DATASET [--split val|train]

On the run's held-out demos (or 30 training demos, as `action_fit.py`), for each object named by the
instruction: the median and the 90th percentile of the angle (degrees, 0..90) between the
narrow side the module reads and the true one, over the steps before the demo's first close
(the approach, where the hand turns) and over all steps. The label is (cos 2a, sin 2a), so
the angle is half the angle between the two vectors. The round can has no narrow side a
camera can see and the square milk carton one only modulo a quarter turn, so only the
cereal box and the bread are expected to read well.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch
from action_fit import load_or_exit

from automa_robot.inspect import predict
from automa_robot.policy_data import z_parameters


def half_angles(prediction: np.ndarray, label: np.ndarray) -> np.ndarray:
    """Degrees 0..90 between the yaws that doubled-angle vectors stand for."""
    doubled = np.arctan2(prediction[:, 1], prediction[:, 0]) - np.arctan2(label[:, 1], label[:, 0])
    return np.abs((np.degrees(doubled) / 2.0 + 90.0) % 180.0 - 90.0)


def main() -> None:
    """Print the table for one checkpoint and dataset."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint")
    parser.add_argument("dataset")
    parser.add_argument("--split", choices=("val", "train"), default="val")
    args = parser.parse_args()
    torch.set_num_threads(1)
    loaded = load_or_exit(args.checkpoint, args.dataset, args.split)
    module = next((h.module for h in loaded.plan.heads if h.label == "field(object_yaw)"), None)
    if module is None:
        raise SystemExit(f"error: {args.checkpoint} has no module labelled field(object_yaw)")
    mean, std = z_parameters(loaded.policy.stats["field/object_yaw"])
    predictions, labels = [], []
    for batch, output in predict(loaded, batch_size=256):
        predictions.append(output.predictions[module].numpy() * std + mean)
        labels.append(batch.labels[module].numpy() * std + mean)
    angle = half_angles(np.concatenate(predictions), np.concatenate(labels))
    horizon = loaded.plan.output_horizon
    objects, approach = [], []
    for record in loaded.records:
        rows = np.asarray(record.kept_rows(horizon))
        closed = np.flatnonzero(record.actions[rows][:, 6] > 0)
        first = closed[0] if closed.size else len(rows)
        objects += [record.slots.get("object", "")] * len(rows)
        approach.append(np.arange(len(rows)) < first)
    before, named = np.concatenate(approach), np.array(objects)
    print(f"{args.checkpoint}: {module} on {len(loaded.records)} {args.split} demos")
    print("| object | steps | approach: median | approach: 90% | all: median | all: 90% |")
    print("|---|---|---|---|---|---|")
    for value in sorted(set(objects)):
        mine = named == value
        cells = [f"{(mine & before).sum()}"]
        for mask in (mine & before, mine):
            cells += [f"{np.median(angle[mask]):.0f}", f"{np.percentile(angle[mask], 90):.0f}"]
        print(f"| {value} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
