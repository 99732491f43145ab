"""Check a hierarchy's label bindings against a recorded dataset.

Codes:
  E501  a field(KEY) (or the action) missing from the dataset, or of the wrong width; pixel
        labels missing for a detect(MODULE) (on an added camera: its labels/<camera>/)
  E502  a category misses a value seen in the data
  E503  a slot(NAME) that the dataset's demos do not fill
  E504  a detect(MODULE) whose values are not labelled objects of the dataset
  W501  an image input whose size differs from the dataset's images
"""

from __future__ import annotations

import difflib
import json
from pathlib import Path
from typing import Any

from automa_dsl.diagnostics import Diagnostic, Span
from automa_dsl.model import (
    ActionLabel,
    ActionType,
    CategoryType,
    DetectLabel,
    FieldLabel,
    Hierarchy,
    ImageType,
    Module,
    Point2dType,
    SlotLabel,
    VectorType,
)
from automa_robot.dataset import demo_names, open_dataset

# Where field(KEY) is looked up in a demo group, in order.
FIELD_PREFIXES = ("obs/", "labels/", "")


class DatasetFacts:
    """What the bindings are checked against, read once from the dataset."""

    def __init__(self, path: Path) -> None:
        with open_dataset(path) as handle:
            data = handle["data"]
            names = demo_names(handle)
            self.demos = len(names)
            self.image_size = int(data.attrs["image_size"])
            self.fields: dict[str, tuple[int, ...]] = {}
            self.slot_values: dict[str, set[str]] = {}
            self.unlabelled: dict[str, set[str]] = {}  # slot -> values that name no object
            self.slot_missing: dict[str, int] = {}
            if names:
                first = data[names[0]]
                first.visititems(self._add_field)
            all_slots = set()
            per_demo = []
            for name in names:
                attrs = data[name].attrs
                slots = json.loads(attrs["slots"])
                objects = set(json.loads(attrs["object_names"]))
                per_demo.append(slots)
                all_slots |= set(slots)
                for slot, value in slots.items():
                    self.slot_values.setdefault(slot, set()).add(str(value))
                    if str(value) not in objects:
                        self.unlabelled.setdefault(slot, set()).add(str(value))
            for slot in all_slots:
                self.slot_missing[slot] = sum(1 for s in per_demo if slot not in s)

    def _add_field(self, key: str, item: Any) -> None:
        if hasattr(item, "shape"):
            self.fields[key] = tuple(item.shape[1:])

    def field_shape(self, key: str) -> tuple[str, tuple[int, ...]] | None:
        """(stored path, per-step shape) of field ``key``, or None if absent."""
        for prefix in FIELD_PREFIXES:
            if prefix + key in self.fields:
                return prefix + key, self.fields[prefix + key]
        return None


def _width_needed(module: Module) -> int | None:
    kind = module.type
    if isinstance(kind, VectorType | ActionType):
        return kind.size
    if isinstance(kind, Point2dType):
        return 2
    return None


def _span(source_map: Any, *key: object) -> Span | None:
    return source_map.get(*key) if source_map is not None else None


def check_bindings(
    hierarchy: Hierarchy, dataset_path: str | Path, source_map: Any = None
) -> list[Diagnostic]:
    """Diagnostics for every binding of ``hierarchy`` the dataset cannot satisfy.

    ``source_map`` (the loader's ``Analysis.source_map``) gives the diagnostics spans.
    Raises ``automa_robot.dataset.DatasetError`` if the file is not a readable dataset.
    """
    facts = DatasetFacts(Path(dataset_path))
    found: list[Diagnostic] = []
    for index, item in enumerate(hierarchy.inputs):
        if (
            isinstance(item.type, ImageType)
            and facts.image_size
            and ((item.type.height, item.type.width) != (facts.image_size, facts.image_size))
        ):
            found.append(
                Diagnostic(
                    "W501",
                    f"input `{item.name}` is {item.type.height}x{item.type.width} but the "
                    f"dataset's images are {facts.image_size}x{facts.image_size}",
                    _span(source_map, "input", index, "type"),
                    hint=f"collect with --image {item.type.height}, or resize when training",
                    severity="warning",
                )
            )
    for index, module in enumerate(hierarchy.modules):
        found.extend(_check_module(hierarchy, module, index, facts, source_map))
    return found


def _check_module(
    hierarchy: Hierarchy, module: Module, index: int, facts: DatasetFacts, source_map: Any
) -> list[Diagnostic]:
    label = module.label
    where = _span(source_map, "module", index, "label")
    argument = _span(source_map, "module", index, "label", "argument") or where
    if isinstance(label, FieldLabel):
        return _check_field(module, label.key, facts, argument)
    if isinstance(label, ActionLabel):
        return _check_field(module, "actions", facts, where, shown="action")
    if isinstance(label, SlotLabel):
        type_span = _span(source_map, "module", index, "type")
        return _check_slot(module, label.slot, facts, argument, type_span)
    if isinstance(label, DetectLabel):
        return _check_detect(hierarchy, module, label.module, facts, argument)
    return []


def _check_field(
    module: Module, key: str, facts: DatasetFacts, span: Span | None, shown: str | None = None
) -> list[Diagnostic]:
    shown = shown or f"field({key})"
    stored = facts.field_shape(key)
    if stored is None:
        close = difflib.get_close_matches(
            key, [k.split("/")[-1] for k in facts.fields], n=3, cutoff=0.5
        )
        hint = (
            f"did you mean {', '.join(close)}?"
            if close
            else "run `automa data info DATASET` to list the recorded fields"
        )
        return [
            Diagnostic(
                "E501", f"module `{module.name}`: {shown} is not in the dataset", span, hint=hint
            )
        ]
    path, shape = stored
    needed = _width_needed(module)
    width = shape[-1] if shape else 1
    if needed is not None and (len(shape) != 1 or width != needed):
        return [
            Diagnostic(
                "E501",
                f"module `{module.name}` needs width {needed} but {shown} (`{path}`) is "
                f"{'x'.join(map(str, shape)) or 'scalar'} per step in the dataset",
                span,
                hint=f"change the module's type to match width {width}, or bind another field",
            )
        ]
    return []


def _check_slot(
    module: Module, slot: str, facts: DatasetFacts, span: Span | None, type_span: Span | None
) -> list[Diagnostic]:
    if slot not in facts.slot_values or facts.slot_missing.get(slot):
        known = ", ".join(sorted(facts.slot_values)) or "none"
        return [
            Diagnostic(
                "E503",
                f"module `{module.name}`: slot({slot}) is not filled by every demo",
                span,
                hint=f"the dataset's slots: {known}",
            )
        ]
    if not isinstance(module.type, CategoryType):
        return []
    missing = sorted(facts.slot_values[slot] - set(module.type.classes))
    if not missing:
        return []
    return [
        Diagnostic(
            "E502",
            f"category of `{module.name}` misses {', '.join(missing)}, seen as slot({slot})",
            type_span or span,
            hint=f"add {', '.join(missing)} to the category",
        )
    ]


def _check_detect(
    hierarchy: Hierarchy, module: Module, target: str, facts: DatasetFacts, span: Span | None
) -> list[Diagnostic]:
    source = hierarchy.module(target)
    if source is None or not isinstance(source.label, SlotLabel):
        return []  # the front end's checker reports a detect() that names no slot module
    if "labels/object_uv" not in facts.fields:
        return [
            Diagnostic(
                "E501",
                f"module `{module.name}`: detect({target}) needs pixel labels "
                "(labels/object_uv), which the dataset lacks",
                span,
                hint="collect the dataset with a camera (--image)",
            )
        ]
    images = {item.name for item in hierarchy.inputs if isinstance(item.type, ImageType)}
    for name in module.source_names:
        if (
            name in images
            and f"obs/{name}_image" in facts.fields
            and f"labels/{name}/object_uv" not in facts.fields
        ):
            return [
                Diagnostic(
                    "E501",
                    f"module `{module.name}`: detect({target}) is in pixels of camera {name}, "
                    f"whose labels (labels/{name}/object_uv) the dataset lacks",
                    span,
                    hint=f"run `automa data add-camera DATASET --camera {name}` to add them",
                )
            ]
    unlabelled = sorted(facts.unlabelled.get(source.label.slot, set()))
    if unlabelled:
        return [
            Diagnostic(
                "E504",
                f"module `{module.name}`: detect({target}) values {', '.join(unlabelled)} "
                "are not labelled objects of the dataset",
                span,
            )
        ]
    return []
