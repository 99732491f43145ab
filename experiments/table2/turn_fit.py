"""How much of the expert's opening turn a trained Sort policy predicts on its own demos.

Usage: python experiments/table2/turn_fit.py CKPT DATASET [--split train|val] [--object cereal]
    [--steps 15]

Sort's expert makes its whole turn in the first 7-27 steps, from the home pose, where every
demo looks alike but for the object. For each demo of `--object`, this sums the turn
(`rz`, in action units) over the first `--steps` learnt steps of the expert's actions and
of the policy's prediction for them (the first step of each chunk), and prints the share
of the turn predicted, by the size of the expert's turn. A share near 1 on the training
demos means the policy can tell from its inputs which way and how far to turn; near 0
means it cannot, and in closed loop it then turns too little.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch
from action_fit import load_or_exit

from automa_robot.inspect import predict

TURN = 5  # rz in the 7-wide OSC action (dx, dy, dz, rx, ry, rz, grip)
TRAIN_DEMOS = 120
# Bands of the expert's summed turn in action units (0.5 per step when it turns fastest).
BANDS = ((0.0, 1.0), (1.0, 3.0), (3.0, 6.0), (6.0, 100.0))


def main() -> None:
    """Print the table for one checkpoint and dataset."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint")
    parser.add_argument("dataset")
    parser.add_argument("--split", choices=("val", "train"), default="train")
    parser.add_argument("--object", default="cereal")
    parser.add_argument("--steps", type=int, default=15)
    args = parser.parse_args()
    torch.set_num_threads(1)
    loaded = load_or_exit(args.checkpoint, args.dataset, args.split, TRAIN_DEMOS)
    output_name = loaded.plan.output
    predictions, labels = [], []
    for batch, output in predict(loaded, batch_size=256):
        rows = len(batch.labels[output_name])
        predictions.append(output.predictions[output_name].numpy()[:, TURN])
        labels.append(batch.labels[output_name].numpy().reshape(rows, -1)[:, TURN])
    prediction, label = np.concatenate(predictions), np.concatenate(labels)
    mean = float(np.asarray(loaded.policy.action_mean)[TURN])
    std = float(np.asarray(loaded.policy.action_std)[TURN])
    # In action units, as the rollout undoes the training set's normalisation.
    label, prediction = label * std + mean, prediction * std + mean
    horizon = loaded.plan.output_horizon
    turns: list[tuple[float, float]] = []
    offset = 0
    for record in loaded.records:
        # The samples are the records' learnt rows, in order.
        count = len(record.kept_rows(horizon))
        first = slice(offset, offset + min(args.steps, count))
        offset += count
        if record.slots.get("object") == args.object:
            turns.append((float(label[first].sum()), float(prediction[first].sum())))
    if offset != len(label):
        raise SystemExit(f"error: {offset} learnt rows in the records, {len(label)} samples")
    print(
        f"{args.checkpoint}: the first {args.steps} steps of {len(turns)} {args.object} "
        f"{args.split} demos of {args.dataset}"
    )
    print("| expert's turn (action units) | demos | share predicted (median) | same sign |")
    print("|---|---|---|---|")
    for low, high in BANDS:
        band = [(e, p) for e, p in turns if low <= abs(e) < high]
        if not band:
            continue
        shares = [p / e for e, p in band]
        same = sum(np.sign(p) == np.sign(e) for e, p in band)
        print(f"| {low:g}-{high:g} | {len(band)} | {np.median(shares):.2f} | {same}/{len(band)} |")


if __name__ == "__main__":
    main()
