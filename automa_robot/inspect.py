"""Modularity inspection (the paper's Table III) for any hierarchy's trained policy.

For every category module: accuracy, beside the majority-class rate that a constant guess
would get (a module whose labels hold one class scores 100% and shows nothing). For every
point2d module: pixel error, mean ± sd, in pixels of the image it reads. For every vector
module labelled with the end-effector pose (`field(robot0_eef_pose)`, or `eef_pos`): the
position error in cm, mean ± sd, after undoing the normalisation. For every other vector
module: the mean absolute error per dimension in z-units (`mae`) and, when a recorded field
labels it, in that field's own units (`mae_field`, with the field's name). Computed on the
validation demos of the run when the dataset is the one it was trained on, else on every
demo of the dataset; `load_split` and `predict` serve other per-demo scores too.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from automa_robot.policy_data import (
    DemoRecord,
    PolicyDataError,
    demo_seeds,
    read_demos,
    records_to_samples,
    z_parameters,
)
from automa_robot.rollout import Policy, PolicyError
from compiler.batch import Demos
from compiler.plan import Plan

EEF_FIELDS = ("robot0_eef_pose", "eef_pos", "robot0_eef_pos")


SPLITS = ("auto", "val", "train", "all")


@dataclass
class SplitDemos:
    """A loaded policy and the demos of one split of a dataset, normalised as it was trained."""

    policy: Policy
    plan: Plan
    records: list[DemoRecord]
    demos: Demos
    split: str


def load_split(
    checkpoint: str, dataset: str, split: str = "auto", max_demos: int | None = None
) -> SplitDemos:
    """Load `checkpoint` and the demos of `dataset` in `split` (auto: val on its own data)."""
    from compiler.checkpoint import read_checkpoint

    if split not in SPLITS:
        raise PolicyDataError(f"unknown split {split!r}; use one of {', '.join(SPLITS)}")
    policy = Policy.load(checkpoint)
    if policy.kind == "image-bc":
        raise PolicyError("Image-BC has no modules to inspect; inspect an AutoMA or ModAttn run")
    hierarchy = read_checkpoint(checkpoint).hierarchy
    plan = policy.plan
    details = policy.details
    stored = demo_seeds(Path(dataset))
    same = _is_training_dataset(details, policy.dataset.source, dataset, set(stored.values()))
    if split == "auto":
        split = "val" if same and details.get("val_demos") else "all"
    names: list[str] | None = None
    if split in ("val", "train"):
        if not same:
            raise PolicyDataError(
                f"{dataset} is not the dataset this run was trained on (its demos have other "
                "episode seeds), so it has no validation or training split; use --split all"
            )
        # Demo names, not positions, because a dataset grows by appending demos.
        wanted = set(details.get(f"{split}_demos", []))
        names = [name for name in stored if name in wanted]
        if not names:
            kind = "validation" if split == "val" else "training"
            raise PolicyDataError(
                f"{dataset} holds none of the run's {kind} demos; use --split all"
            )
    # Only the split's demos are read: a run's validation demos are a tenth of its dataset.
    records, _, _ = read_demos(Path(dataset), hierarchy, plan, None, max_demos, names=names)
    demos = records_to_samples(records, plan, policy.stats)
    return SplitDemos(policy, plan, records, demos, split)


def _is_training_dataset(
    details: dict[str, Any], source: str, dataset: str, stored_seeds: set[int]
) -> bool:
    """Whether `dataset` holds the run's demos: every episode seed it trained on, or its path."""
    seeds = details.get("demo_seeds")
    if seeds:
        # Seeds name episodes; demo names (demo_0, ...) repeat in every dataset.
        return set(seeds) <= stored_seeds
    resolved = Path(dataset).resolve()
    return (
        Path(details.get("source", "")).resolve() == resolved or Path(source).resolve() == resolved
    )


def field_scale(stats: dict[str, Any], head: Any) -> tuple[str, np.ndarray] | None:
    """(field, per-dimension std) that turns a field-labelled head's z-units into the field's."""
    key = getattr(head.supervision, "key", None)
    if key is None or f"field/{key}" not in stats:
        return None
    return key, z_parameters(stats[f"field/{key}"])[1]


def predict(loaded: SplitDemos, batch_size: int = 128) -> Iterator[tuple[Any, Any]]:
    """(batch, model output) over the loaded demos in order, without gradients."""
    import torch

    from compiler.batch import make_batch

    with torch.no_grad():
        for begin in range(0, len(loaded.demos), batch_size):
            rows = list(range(begin, min(begin + batch_size, len(loaded.demos))))
            batch = make_batch(loaded.plan, loaded.demos, rows)
            yield batch, loaded.policy.model(batch.inputs)


def inspect_policy(
    checkpoint: str, dataset: str, split: str = "auto", batch_size: int = 128
) -> dict[str, Any]:
    """Table III numbers for `checkpoint` on `dataset`."""
    from automa_dsl.model import FieldLabel

    loaded = load_split(checkpoint, dataset, split)
    policy, plan, records, demos = loaded.policy, loaded.plan, loaded.records, loaded.demos
    sums: dict[str, list[np.ndarray]] = {}
    field_sums: dict[str, list[np.ndarray]] = {}
    classes: dict[str, list[np.ndarray]] = {}
    # Looked up once: every batch of a head undoes the same normalisation.
    scales = {
        head.module: scale
        for head in plan.heads
        if (scale := field_scale(policy.stats, head)) is not None
    }
    for batch, output in predict(loaded, batch_size):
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
            elif isinstance(head.supervision, FieldLabel) and head.supervision.key in EEF_FIELDS:
                error = (prediction - label) * scales[head.module][1]  # the mean cancels
                value = np.linalg.norm(error[:, :3], axis=-1) * 100.0
            else:
                value = np.abs(prediction - label).mean(-1)
                if head.module in scales:
                    # The same error in the recorded field's units, which a reader can
                    # compare with the task (decimetres for Offset) where z-units say little.
                    field_error = np.abs((prediction - label) * scales[head.module][1]).mean(-1)
                    field_sums.setdefault(head.module, []).append(field_error)
            sums.setdefault(head.module, []).append(value)
    report: dict[str, Any] = {
        "checkpoint": checkpoint,
        "dataset": dataset,
        "split": loaded.split,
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
            other: dict[str, Any] = {"mae": stats["mean"], "samples": stats["samples"]}
            if head.module in field_sums:
                other["field"] = scales[head.module][0]
                other["mae_field"] = float(np.concatenate(field_sums[head.module]).mean())
            report["other"][head.module] = other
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
        line = f"  {module:<12} vector    MAE {value['mae']:.3g} (normalised)"
        if "mae_field" in value:
            line += f", {value['mae_field']:.3g} in the units of {value['field']}"
        lines.append(line)
    return "\n".join(lines)
