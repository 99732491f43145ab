"""How well a trained policy fits each action dimension, before and after the first grasp.

Usage: python experiments/table2/action_fit.py CKPT DATASET [--split val|train] [--by SLOT]

Prints R^2 (1 - mean squared error / variance, in the normalised action units the model is
trained on) for each of the 7 action dimensions (dx, dy, dz, rx, ry, rz, gripper) on the
run's validation demos (or on 30 of its training demos), over all steps, over the steps
before the demo's first close ("approach") and over the rest. For a chunked CTRL, the first
step of each chunk is scored. `--by SLOT` adds the approach rows for each value of an
instruction slot (Sort: `--by object`). R^2 near 1 on the training demos too means the model fits
that dimension; low on both means it does not (it underfits), not that it overfits.
R^2 is relative to each dataset's own spread, so a second table gives the mean absolute
error in the controller's own action units, which compares across datasets.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from automa_robot.inspect import SplitDemos, load_split, predict
from automa_robot.policy_data import PolicyDataError
from automa_robot.rollout import PolicyError
from compiler.checkpoint import CheckpointError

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


def load_or_exit(
    checkpoint: str, dataset: str, split: str, train_demos: int = TRAIN_DEMOS
) -> SplitDemos:
    """The checkpoint with its validation demos (or ``train_demos`` training demos), or a
    one-line exit."""
    try:
        limit = train_demos if split == "train" else None
        return load_split(checkpoint, dataset, split, max_demos=limit)
    except (PolicyError, PolicyDataError, CheckpointError) as error:
        raise SystemExit(f"error: {error}") from None


def main() -> None:
    """Print the table for one checkpoint and dataset."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint")
    parser.add_argument("dataset")
    parser.add_argument("--split", choices=("val", "train"), default="val")
    parser.add_argument("--by", metavar="SLOT", help="also score the approach per slot value")
    args = parser.parse_args()
    torch.set_num_threads(1)
    loaded = load_or_exit(args.checkpoint, args.dataset, args.split)
    records, output_name = loaded.records, loaded.plan.output
    predictions, labels = [], []
    for batch, output in predict(loaded, batch_size=256):
        rows = len(batch.labels[output_name])
        predictions.append(output.predictions[output_name].numpy()[:, :WIDTH])
        labels.append(batch.labels[output_name].numpy().reshape(rows, -1)[:, :WIDTH])
    prediction, label = np.concatenate(predictions), np.concatenate(labels)
    approach, groups = [], []
    horizon = loaded.plan.output_horizon
    for record in records:
        if args.by is not None and args.by not in record.slots:
            known = ", ".join(sorted(record.slots)) or "none"
            raise SystemExit(f"error: `{record.name}` has no slot `{args.by}` (its slots: {known})")
        # Only the steps training learns from are scored (a demo's deliberate miss is not).
        rows = np.asarray(record.kept_rows(horizon))
        groups += [record.slots.get(args.by, "")] * len(rows)
        learnt = record.actions[rows]
        closed = np.flatnonzero(learnt[:, 6] > 0)
        first = closed[0] if closed.size else len(rows)
        approach.append(np.arange(len(rows)) < first)
    before = np.concatenate(approach)
    print(f"{args.checkpoint} on {len(records)} {args.split} demos of {args.dataset}")
    print("| steps | n | " + " | ".join(NAMES) + " |")
    print("|---" * (WIDTH + 2) + "|")
    rows = [("all", np.ones_like(before)), ("approach", before), ("after", ~before)]
    group = np.array(groups)
    rows += [(f"approach, {value}", before & (group == value)) for value in sorted(set(groups))]
    listed = rows if args.by else rows[:3]
    for name, mask in listed:
        scores = r_squared(prediction[mask], label[mask])
        print(f"| {name} | {mask.sum()} | " + " | ".join(f"{s:.2f}" for s in scores) + " |")
    # Normalised errors times the training set's std are errors in action units.
    std = np.asarray(loaded.policy.action_std, dtype=np.float64)[:WIDTH]
    print("\nmean absolute error, action units")
    print("| steps | n | " + " | ".join(NAMES) + " |")
    print("|---" * (WIDTH + 2) + "|")
    for name, mask in listed:
        error = np.abs(prediction[mask] - label[mask]).mean(axis=0) * std
        print(f"| {name} | {mask.sum()} | " + " | ".join(f"{e:.3f}" for e in error) + " |")


if __name__ == "__main__":
    main()
