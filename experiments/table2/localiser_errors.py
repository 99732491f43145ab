"""Where a run's localiser goes wrong on a split of its demos: by named object, and at what.

Usage: python experiments/table2/localiser_errors.py CKPT DATASET [--split val|train|all]
       [--max-demos N] [--json OUT]

`automa inspect` gives a point2d module's pixel error as mean ± sd over every frame. This
script breaks it down: per named object, the mean, the median and the share of frames more
than 10 px off; per demo, how many frames are, and, at its first such frame, which object on
the table (from `labels/object_uv`) the prediction lies nearest. A localiser that has
learned the named object's looks is off in a few frames where the arm hides the object; one
that has learned where the arm is heading, or its training demos' layouts, points at another
object in whole held-out episodes.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from automa_robot.inspect import load_split, predict

FAR_PX = 10.0


def sample_errors(loaded: Any, module: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(sample index, prediction, error in px) for every labelled frame of ``module``."""
    rows, predictions, errors = [], [], []
    begin = 0
    for batch, output in predict(loaded):
        present = batch.present[module].numpy()
        prediction = output.predictions[module].numpy()
        label = batch.labels[module].numpy()
        rows.append(np.arange(begin, begin + len(present))[present])
        predictions.append(prediction[present])
        errors.append(np.linalg.norm(prediction[present] - label[present], axis=-1))
        begin += len(present)
    return np.concatenate(rows), np.concatenate(predictions), np.concatenate(errors)


def sample_steps(loaded: Any) -> tuple[np.ndarray, np.ndarray]:
    """(demo index, step in the demo) of every sample, as `records_to_samples` laid them."""
    horizon = loaded.plan.output_horizon
    demo_of, step_of = [], []
    for index, record in enumerate(loaded.records):
        steps = record.kept_rows(horizon)
        demo_of.append(np.full(len(steps), index))
        step_of.append(steps)
    return np.concatenate(demo_of), np.concatenate(step_of)


def nearest_object(group: h5py.Group, step: int, point: np.ndarray) -> tuple[str, float]:
    """The object of the demo whose recorded pixel lies nearest ``point`` at ``step``."""
    names = json.loads(group.attrs["object_names"])
    pixels = group["labels/object_uv"][step]
    distances = np.linalg.norm(pixels - point, axis=-1)
    nearest = int(distances.argmin())
    return names[nearest], float(distances[nearest])


def report(checkpoint: str, dataset: str, split: str, max_demos: int | None) -> dict[str, Any]:
    """The breakdown for the run's first point2d module."""
    loaded = load_split(checkpoint, dataset, split, max_demos=max_demos)
    head = next((h for h in loaded.plan.heads if h.type == "point2d"), None)
    if head is None:
        sys.exit(f"{checkpoint}: the run's hierarchy has no point2d module to break down")
    if any("object" not in record.slots for record in loaded.records):
        sys.exit(f"{dataset}: its instructions name no `object` slot (a Sort task's do)")
    resized = loaded.policy.details["bindings"].get("resize", {})
    if loaded.plan.point_image(head.module) in resized:
        sys.exit(f"{head.module} reads a resized image; its pixels are not the dataset's")
    rows, predictions, errors = sample_errors(loaded, head.module)
    demo_of, step_of = sample_steps(loaded)
    demo_of, step_of = demo_of[rows], step_of[rows]
    named = np.array([loaded.records[d].slots["object"] for d in demo_of])
    by_object = {
        name: {
            "frames": int((named == name).sum()),
            "mean_px": float(errors[named == name].mean()),
            "median_px": float(np.median(errors[named == name])),
            "far": float((errors[named == name] > FAR_PX).mean()),
        }
        for name in sorted(set(named))
    }
    demos = []
    with h5py.File(dataset, "r") as handle:
        for index, record in enumerate(loaded.records):
            mine = demo_of == index
            far = mine & (errors > FAR_PX)
            entry: dict[str, Any] = {
                "demo": record.name,
                "object": record.slots["object"],
                "frames": int(mine.sum()),
                "far_frames": int(far.sum()),
                "mean_px": float(errors[mine].mean()) if mine.any() else None,
            }
            if far.any():
                first = int(np.flatnonzero(far)[0])
                nearest, distance = nearest_object(
                    handle["data"][record.name], int(step_of[first]), predictions[first]
                )
                entry.update(
                    first_far_step=int(step_of[first]), nearest=nearest, nearest_px=distance
                )
            demos.append(entry)
    return {
        "checkpoint": checkpoint,
        "dataset": dataset,
        "split": loaded.split,
        "module": head.module,
        "frames": int(errors.size),
        "mean_px": float(errors.mean()),
        "percentiles_px": {q: float(np.percentile(errors, q)) for q in (50, 90, 95, 99)},
        "far_px": FAR_PX,
        "far": float((errors > FAR_PX).mean()),
        "by_object": by_object,
        "demos": demos,
    }


def render(result: dict[str, Any]) -> str:
    """The breakdown as text."""
    lines = [
        f"{result['module']} on {result['frames']} frames ({result['split']}): "
        f"mean {result['mean_px']:.2f} px, "
        + ", ".join(f"p{q} {v:.1f}" for q, v in result["percentiles_px"].items())
        + f", {100 * result['far']:.1f}% over {result['far_px']:.0f} px"
    ]
    for name, row in result["by_object"].items():
        lines.append(
            f"  {name:<8} {row['frames']:>6} frames  mean {row['mean_px']:5.2f}  "
            f"median {row['median_px']:5.2f}  {100 * row['far']:5.1f}% far"
        )
    off = [d for d in result["demos"] if d["far_frames"]]
    lines.append(
        f"demos with a frame over {result['far_px']:.0f} px: {len(off)} of {len(result['demos'])}"
    )
    for d in off:
        lines.append(
            f"  {d['demo']:<9} {d['object']:<7} {d['far_frames']:>4}/{d['frames']:<4} far, "
            f"first at step {d['first_far_step']}, nearest {d['nearest']} "
            f"({d['nearest_px']:.1f} px)"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint")
    parser.add_argument("dataset")
    parser.add_argument("--split", default="auto")
    parser.add_argument("--max-demos", type=int)
    parser.add_argument("--json", type=Path, help="also write the breakdown here")
    args = parser.parse_args()
    result = report(args.checkpoint, args.dataset, args.split, args.max_demos)
    print(render(result))
    if args.json:
        temporary = args.json.with_name(args.json.name + ".tmp")
        temporary.write_text(json.dumps(result, indent=1) + "\n")
        temporary.replace(args.json)


if __name__ == "__main__":
    main()
