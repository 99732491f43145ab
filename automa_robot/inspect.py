"""Modularity inspection (the paper's Table III) for any hierarchy's trained policy.

For every category module: accuracy, beside the majority-class rate that a constant guess
would get (a module whose labels hold one class scores 100% and shows nothing). For every
point2d module: pixel error, mean ± sd, in pixels of the image it reads. For every vector
module labelled with the end-effector pose (`field(robot0_eef_pose)`, or `eef_pos`): the
position error in cm, mean ± sd, after undoing the normalisation. Computed on the
validation demos of the run when the dataset is the one it was trained on, else on every
demo of the dataset.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from automa_robot.policy_data import PolicyDataError, _concat, read_demos, z_parameters

EEF_FIELDS = ("robot0_eef_pose", "eef_pos", "robot0_eef_pos")


def inspect_policy(
    checkpoint: str, dataset: str, split: str = "auto", batch_size: int = 128
) -> dict[str, Any]:
    """Table III numbers for `checkpoint` on `dataset`."""
    import torch

    from automa_dsl.model import FieldLabel
    from automa_robot.rollout import Policy, PolicyError
    from compiler.batch import make_batch
    from compiler.checkpoint import read_checkpoint

    policy = Policy.load(checkpoint)
    if policy.kind == "image-bc":
        raise PolicyError("Image-BC has no modules to inspect; inspect an AutoMA or ModAttn run")
    hierarchy = read_checkpoint(checkpoint).hierarchy
    plan = policy.plan
    records, _, _ = read_demos(Path(dataset), hierarchy, plan)
    details = policy.details
    same = (
        Path(details.get("source", "")).resolve() == Path(dataset).resolve()
        or Path(policy.dataset.source).resolve() == Path(dataset).resolve()
    )
    if split == "auto":
        split = "val" if same and details.get("val_demos") else "all"
    if split == "val":
        wanted = set(details.get("val_demos", []))
        records = [r for r in records if r.name in wanted]
        if not records:
            raise PolicyDataError(
                f"{dataset} holds none of the run's validation demos; use --split all"
            )
    demos = _concat(records, plan, policy.stats)
    sums: dict[str, list[np.ndarray]] = {}
    classes: dict[str, list[np.ndarray]] = {}
    model = policy.model
    with torch.no_grad():
        for begin in range(0, len(demos), batch_size):
            rows = list(range(begin, min(begin + batch_size, len(demos))))
            batch = make_batch(plan, demos, rows)
            output = model(batch.inputs)
            for head in plan.heads:
                if head.module not in batch.labels or head.output:
                    continue
                present = batch.present[head.module].numpy()
                prediction = output.predictions[head.module].numpy()[present]
                label = batch.labels[head.module].numpy()[present]
                if head.type == "category":
                    value = (prediction.argmax(-1) == label).astype(np.float64)
                    classes.setdefault(head.module, []).append(label.astype(np.int64))
                elif head.type == "point2d":
                    value = np.linalg.norm(prediction - label, axis=-1)
                elif (
                    isinstance(head.supervision, FieldLabel) and head.supervision.key in EEF_FIELDS
                ):
                    mean, std = z_parameters(policy.stats[f"field/{head.supervision.key}"])
                    error = (prediction - label) * std  # the mean cancels
                    value = np.linalg.norm(error[:, :3], axis=-1) * 100.0
                else:
                    value = np.abs(prediction - label).mean(-1)
                sums.setdefault(head.module, []).append(value)
    report: dict[str, Any] = {
        "checkpoint": checkpoint,
        "dataset": dataset,
        "split": split,
        "kind": policy.kind,
        "demos": len(records),
        "samples": len(demos),
        "category": {},
        "point2d": {},
        "end_effector": {},
        "other": {},
    }
    for head in plan.heads:
        values = np.concatenate(sums.get(head.module, [np.zeros(0)]))
        if head.output or values.size == 0:
            continue
        stats = {
            "mean": float(values.mean()),
            "sd": float(values.std()),
            "samples": int(values.size),
        }
        if head.type == "category":
            labels = np.concatenate(classes[head.module])
            counts = np.bincount(labels)
            report["category"][head.module] = {
                "accuracy": stats["mean"],
                "samples": stats["samples"],
                "classes": int((counts > 0).sum()),
                "majority": float(counts.max() / labels.size),
            }
        elif head.type == "point2d":
            report["point2d"][head.module] = {
                "mean_px": stats["mean"],
                "sd_px": stats["sd"],
                "samples": stats["samples"],
            }
        elif isinstance(head.supervision, FieldLabel) and head.supervision.key in EEF_FIELDS:
            report["end_effector"][head.module] = {
                "mean_cm": stats["mean"],
                "sd_cm": stats["sd"],
                "samples": stats["samples"],
            }
        else:
            report["other"][head.module] = {"mae": stats["mean"], "samples": stats["samples"]}
    return report


def render(report: dict[str, Any]) -> str:
    """The report as a Table III-style text block."""
    lines = [
        f"{report['kind']} policy on {report['demos']} demos ({report['split']}, "
        f"{report['samples']} steps) of {report['dataset']}"
    ]
    for module, value in report["category"].items():
        if value["classes"] == 1:
            baseline = "one class in these labels: says nothing"
        else:
            baseline = f"majority class {value['majority']:.1%} of {value['classes']}"
        lines.append(f"  {module:<12} category  accuracy {value['accuracy']:.1%} ({baseline})")
    for module, value in report["point2d"].items():
        lines.append(f"  {module:<12} point2d   {value['mean_px']:.2f} ± {value['sd_px']:.2f} px")
    for module, value in report["end_effector"].items():
        lines.append(f"  {module:<12} eef       {value['mean_cm']:.2f} ± {value['sd_cm']:.2f} cm")
    for module, value in report["other"].items():
        lines.append(f"  {module:<12} vector    MAE {value['mae']:.3g} (normalised)")
    return "\n".join(lines)
