"""Turn a hierarchy's label expressions into per-step training targets for a dataset.

Output file layout:
  /                       attrs: automa_format, hierarchy, hierarchy_hash, dataset, detector,
                                 corrupt, seed
  /demo_<i>/<Module>/target     (T, ...) the module's target at each step
  /demo_<i>/<Module>/mask       (T,) bool: False where there is no usable label (dropped,
                                the object out of view, or the label kind is unavailable)
  /demo_<i>/<Module>/corrupted  (T,) bool: where --corrupt replaced or dropped the label
  each <Module> group has attrs kind (slot|detect|field|action|ask) and, for categories,
  classes (JSON). slot targets on a category are class indices (int64); detect targets are
  (u, v) = (column, row) pixels (float32).
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from automa_dsl.model import (
    ActionLabel,
    AskLabel,
    CategoryType,
    DetectLabel,
    FieldLabel,
    Hierarchy,
    ImageType,
    Module,
    SlotLabel,
)
from automa_robot.bindings import FIELD_PREFIXES
from automa_robot.dataset import demo_names, open_dataset
from compiler.plan import point_image

FORMAT = "automa-labels/1"
DETECTORS = ("sim", "owlvit")


@dataclass
class Target:
    """One module's labels for one demo."""

    kind: str
    target: np.ndarray
    mask: np.ndarray
    classes: tuple[str, ...] | None = None


class LabelError(Exception):
    """A label that cannot be produced from this dataset (run ``check --data`` for detail)."""


def _field(demo: Any, key: str) -> np.ndarray:
    for prefix in FIELD_PREFIXES:
        if prefix + key in demo:
            return np.asarray(demo[prefix + key][:])
    raise LabelError(f"field({key}) is not in the dataset")


def _slot_value(module: Module, slots: dict[str, str], slot: str) -> str:
    if slot not in slots:
        raise LabelError(f"module `{module.name}`: slot({slot}) is not filled by the demo")
    return str(slots[slot])


def label_camera(hierarchy: Hierarchy, module: Module, demo: Any) -> str | None:
    """The added camera whose pixels ``module``'s detect label is in; None for the dataset's.

    The module's pixels are those of its image (`compiler.plan.point_image`). An image
    input named after a camera added to the dataset (`automa data add-camera`) reads that
    camera, and its objects are projected under ``labels/<camera>/``; every other image
    input reads the dataset's camera, whose labels are ``labels/object_uv``.
    """
    images = [item.name for item in hierarchy.inputs if isinstance(item.type, ImageType)]
    image = point_image(module.source_names, images)
    if image is None:
        return None
    if f"labels/{image}/object_uv" in demo:
        return image
    if f"obs/{image}_image" in demo:
        raise LabelError(
            f"detect(...) of `{module.name}` is in pixels of camera {image}, and the "
            f"dataset has its frames but not its labels; run `automa data add-camera FILE "
            f"--camera {image}` to add them"
        )
    return None


def module_targets(hierarchy: Hierarchy, demo: Any, detector: Any = None) -> dict[str, Target]:
    """Targets for every labelled module of ``hierarchy`` on one demo group."""
    steps = int(demo.attrs["num_samples"])
    slots = json.loads(demo.attrs["slots"])
    objects = json.loads(demo.attrs["object_names"])
    everywhere = np.ones(steps, dtype=bool)
    out: dict[str, Target] = {}
    for module in hierarchy.modules:
        label = module.label
        if isinstance(label, SlotLabel):
            value = _slot_value(module, slots, label.slot)
            if isinstance(module.type, CategoryType):
                classes = module.type.classes
                if value not in classes:
                    raise LabelError(f"category of `{module.name}` has no class {value!r}")
                target = np.full(steps, classes.index(value), dtype=np.int64)
                out[module.name] = Target("slot", target, everywhere.copy(), classes)
            else:
                target = np.array([value] * steps, dtype=object).astype("S")
                out[module.name] = Target("slot", target, everywhere.copy())
        elif isinstance(label, DetectLabel):
            source = hierarchy.module(label.module)
            if source is None or not isinstance(source.label, SlotLabel):
                raise LabelError(f"detect({label.module}) needs a module labelled by a slot")
            name = _slot_value(source, slots, source.label.slot)
            if name not in objects:
                raise LabelError(f"detect({label.module}): {name!r} is not a labelled object")
            if detector is None:
                k = objects.index(name)
                camera = label_camera(hierarchy, module, demo)
                prefix = "labels/" if camera is None else f"labels/{camera}/"
                uv = np.asarray(demo[f"{prefix}object_uv"][:, k], dtype=np.float32)
                visible = np.asarray(demo[f"{prefix}object_visible"][:, k], dtype=bool)
            else:
                uv, visible = detector.locate(demo, name)
            out[module.name] = Target("detect", uv, visible)
        elif isinstance(label, FieldLabel):
            values = _field(demo, label.key).astype(np.float32)
            out[module.name] = Target("field", values, everywhere.copy())
        elif isinstance(label, ActionLabel):
            actions = np.asarray(demo["actions"][:], dtype=np.float32)
            out[module.name] = Target("action", actions, everywhere.copy())
        elif isinstance(label, AskLabel):
            # Answered by a language model at labelling time; nothing to derive offline.
            out[module.name] = Target("ask", np.zeros(steps, dtype=np.int64), ~everywhere)
    return out


def corrupt(
    target: Target, fraction: float, rng: np.random.Generator, image_size: int
) -> np.ndarray:
    """Replace or drop (half and half) a ``fraction`` of ``target``'s labels, in place.

    Replacements are plausible wrong values: another class, a random pixel, or the value
    from another step. Returns the corrupted-step mask.
    """
    steps = len(target.mask)
    hit = rng.random(steps) < fraction
    drop = hit & (rng.random(steps) < 0.5)
    replace = hit & ~drop
    target.mask[drop] = False
    rows = np.flatnonzero(replace)
    if rows.size:
        if target.classes is not None and len(target.classes) > 1:
            shift = rng.integers(1, len(target.classes), rows.size)
            target.target[rows] = (target.target[rows] + shift) % len(target.classes)
        elif target.kind == "detect":
            target.target[rows] = rng.uniform(0, image_size - 1, (rows.size, 2))
            target.mask[rows] = True
        elif target.target.dtype.kind == "f":
            target.target[rows] = target.target[rng.integers(0, steps, rows.size)]
    return hit


def write_labels(
    hierarchy: Hierarchy,
    dataset: Path,
    out: Path,
    detector_name: str = "sim",
    fraction: float = 0.0,
    seed: int = 0,
    detector: Any = None,
) -> dict[str, Any]:
    """Label every demo of ``dataset`` for ``hierarchy`` into ``out`` (atomically)."""
    import h5py

    rng = np.random.default_rng(seed)
    out.parent.mkdir(parents=True, exist_ok=True)
    handle_fd, temp_name = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)
    os.close(handle_fd)
    temp = Path(temp_name)
    counts: dict[str, dict[str, int]] = {}
    try:
        with open_dataset(dataset) as source, h5py.File(temp, "w") as sink:
            image_size = int(source["data"].attrs["image_size"])
            sink.attrs.update(
                {
                    "automa_format": FORMAT,
                    "hierarchy": hierarchy.name,
                    "hierarchy_hash": hierarchy.hash,
                    "dataset": str(dataset),
                    "detector": detector_name,
                    "corrupt": fraction,
                    "seed": seed,
                }
            )
            names = demo_names(source)
            for name in names:
                targets = module_targets(hierarchy, source["data"][name], detector)
                group = sink.create_group(name)
                for module_name, target in targets.items():
                    hit = (
                        corrupt(target, fraction, rng, image_size)
                        if fraction > 0
                        else np.zeros(len(target.mask), dtype=bool)
                    )
                    entry = group.create_group(module_name)
                    entry.create_dataset("target", data=target.target)
                    entry.create_dataset("mask", data=target.mask)
                    entry.create_dataset("corrupted", data=hit)
                    entry.attrs["kind"] = target.kind
                    if target.classes is not None:
                        entry.attrs["classes"] = json.dumps(list(target.classes))
                    tally = counts.setdefault(
                        module_name, {"steps": 0, "labelled": 0, "corrupted": 0}
                    )
                    tally["steps"] += len(target.mask)
                    tally["labelled"] += int(target.mask.sum())
                    tally["corrupted"] += int(hit.sum())
        os.replace(temp, out)
    finally:
        temp.unlink(missing_ok=True)
    return {"output": str(out), "demos": len(names), "modules": counts}
