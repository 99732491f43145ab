"""How well a trained policy fits each action dimension, before and after the first grasp.

Usage: python experiments/table2/action_fit.py CKPT DATASET [--split val|train]

Prints R^2 (1 - mean squared error / variance, in the normalised action units the model is
trained on) for each of the 7 action dimensions (dx, dy, dz, rx, ry, rz, gripper) on the
run's validation demos (or on 30 of its training demos), over all steps, over the steps
before the demo's first close ("approach") and over the rest. For a chunked CTRL, the first
step of each chunk is scored. R^2 near 1 on the training demos too means the model fits
that dimension; low on both means it does not (it underfits), not that it overfits.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from automa_robot.policy_data import _concat, read_demos
from automa_robot.rollout import Policy
from compiler.batch import make_batch
from compiler.checkpoint import read_checkpoint

NAMES = ("dx", "dy", "dz", "rx", "ry", "rz", "grip")
WIDTH = len(NAMES)
TRAIN_DEMOS = 30


def r_squared(prediction: np.ndarray, label: np.ndarray) -> list[float]:
    """R^2 per column; NaN where the label does not vary."""
    scores = []
    for column in range(label.shape[1]):
        variance = label[:, column].var()
        error = ((prediction[:, column] - label[:, column]) ** 2).mean()
        scores.append(float(1 - error / variance) if variance > 1e-9 else float("nan"))
    return scores


def main() -> None:
    """Print the table for one checkpoint and dataset."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint")
    parser.add_argument("dataset")
    parser.add_argument("--split", choices=("val", "train"), default="val")
    args = parser.parse_args()
    torch.set_num_threads(1)
    policy = Policy.load(args.checkpoint)
    hierarchy = read_checkpoint(args.checkpoint).hierarchy
    plan = policy.plan
    records, _, _ = read_demos(Path(args.dataset), hierarchy, plan)
    held_out = set(policy.details.get("val_demos", []))
    if args.split == "val":
        records = [r for r in records if r.name in held_out]
    else:
        records = [r for r in records if r.name not in held_out][:TRAIN_DEMOS]
    demos = _concat(records, plan, policy.stats)
    predictions, labels = [], []
    with torch.no_grad():
        for begin in range(0, len(demos), 256):
            rows = list(range(begin, min(begin + 256, len(demos))))
            batch = make_batch(plan, demos, rows)
            output = policy.model(batch.inputs)
            predictions.append(output.predictions[plan.output].numpy()[:, :WIDTH])
            labels.append(batch.labels[plan.output].numpy().reshape(len(rows), -1)[:, :WIDTH])
    prediction, label = np.concatenate(predictions), np.concatenate(labels)
    approach = []
    for record in records:
        closed = np.flatnonzero(record.actions[:, 6] > 0)
        first = closed[0] if closed.size else len(record.actions)
        approach.append(np.arange(len(record.actions)) < first)
    before = np.concatenate(approach)
    print(f"{args.checkpoint} on {len(records)} {args.split} demos of {args.dataset}")
    print("| steps | n | " + " | ".join(NAMES) + " |")
    print("|---" * (WIDTH + 2) + "|")
    for name, mask in (("all", np.ones_like(before)), ("approach", before), ("after", ~before)):
        scores = r_squared(prediction[mask], label[mask])
        print(f"| {name} | {mask.sum()} | " + " | ".join(f"{s:.2f}" for s in scores) + " |")


if __name__ == "__main__":
    main()
