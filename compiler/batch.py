"""Training samples -> batches keyed by the plan's names, with every label resolved.

`Demos` is a columnar set of samples as any data source can fill it (the synthetic
task, a robot dataset). `make_batch` turns rows of it into a `Batch` for a plan:
inputs by input name, and one label per supervised module, found the way the
module's `~ label` says (the language's section 3).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np
import torch

from automa_dsl.model import AskLabel, DetectLabel, FieldLabel, SlotLabel
from compiler.plan import HeadPlan, Plan

Span = tuple[int, int]
_SLOT = re.compile(r"\{([A-Za-z_][A-Za-z0-9_]*)\}")


class DataError(ValueError):
    """The data does not fit the plan: a one-line reason naming the module and a fix."""


@dataclass
class Batch:
    """One batch for a plan.

    inputs: by input name; text -> list of instructions, image -> B x 3 x H x W
    (uint8 or floats in [0, 1]), vector -> B x N floats.
    labels: by module; category -> class indices B, point2d -> pixels B x 2,
    vector -> B x N, action -> B x (N * horizon).
    present: by module, False where a sample has no label (it is left out of the loss).
    label_spans: by category module, the character span of its label in the
    instruction, or None where the instruction does not spell it.
    """

    inputs: dict[str, torch.Tensor | list[str]]
    labels: dict[str, torch.Tensor] = field(default_factory=dict)
    present: dict[str, torch.Tensor] = field(default_factory=dict)
    label_spans: dict[str, list[Span | None]] = field(default_factory=dict)

    @property
    def size(self) -> int:
        """Samples in the batch."""
        first = next(iter(self.inputs.values()))
        return len(first)

    def to(self, device: torch.device | str) -> Batch:
        """The same batch with its tensors on `device`."""

        def move(value: torch.Tensor | list[str]) -> torch.Tensor | list[str]:
            return value.to(device) if isinstance(value, torch.Tensor) else value

        return Batch(
            {k: move(v) for k, v in self.inputs.items()},
            {k: v.to(device) for k, v in self.labels.items()},
            {k: v.to(device) for k, v in self.present.items()},
            dict(self.label_spans),
        )


@dataclass
class Demos:
    """Samples in columns: what a data source provides, before a plan names anything.

    observations: by input name (images N x 3 x H x W, vectors N x D); text inputs
    read `instructions`. objects: per sample, the pixel location (u, v) of each
    named object, for `detect(...)` labels. objects_by_image: the same, by image
    input, for images from another camera than `objects` is in (a wrist camera); a
    detect module reads the table of its image (`Plan.point_image`), else `objects`. fields:
    recorded arrays by key, for `field(KEY)`. answers: per `ask("question")`, one
    answer per sample.
    """

    instructions: list[str]
    observations: dict[str, np.ndarray]
    actions: np.ndarray | None = None
    objects: list[dict[str, tuple[float, float]]] | None = None
    fields: dict[str, np.ndarray] = field(default_factory=dict)
    answers: dict[str, list[str]] = field(default_factory=dict)
    objects_by_image: dict[str, list[dict[str, tuple[float, float]]]] = field(default_factory=dict)
    # Per sample, False where its action is not to be learnt (a step of a deliberate
    # mistake, kept for the other labels); None means every action is.
    action_present: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.instructions)


def slot_spans(pattern: str, instruction: str) -> dict[str, Span] | None:
    """Where each `{slot}` of the instruction pattern is filled in `instruction`, or None."""
    parts = _SLOT.split(pattern)
    regex = []
    seen: set[str] = set()
    for position, part in enumerate(parts):
        if position % 2 == 0:
            regex.append(re.escape(part))
        elif part in seen:
            regex.append(f"(?P={part})")
        else:
            seen.add(part)
            regex.append(f"(?P<{part}>.+?)")
    match = re.fullmatch("".join(regex), instruction.strip(), flags=re.IGNORECASE)
    if match is None:
        return None
    offset = len(instruction) - len(instruction.lstrip())
    return {name: (match.start(name) + offset, match.end(name) + offset) for name in seen}


def word_span(word: str, instruction: str) -> Span | None:
    """The first whole-word occurrence of `word` in `instruction` (any case), or None."""
    found = re.search(rf"(?<!\w){re.escape(word)}(?!\w)", instruction, flags=re.IGNORECASE)
    return found.span() if found else None


class _Resolver:
    """Finds each module's label value for one row of the data."""

    def __init__(self, plan: Plan, demos: Demos) -> None:
        self.plan = plan
        self.demos = demos
        self.heads = {head.module: head for head in plan.heads}
        self._spans: dict[int, dict[str, Span] | None] = {}
        self._object_tables: dict[str, list[dict[str, tuple[float, float]]] | None] = {}

    def spans(self, row: int) -> dict[str, Span] | None:
        if row not in self._spans:
            self._spans[row] = slot_spans(self.plan.instruction, self.demos.instructions[row])
        return self._spans[row]

    def category(self, module: str, row: int) -> tuple[int | None, Span | None]:
        """(class index, its span in the instruction) of a category module, or (None, None)."""
        head = self.heads[module]
        label = head.supervision
        instruction = self.demos.instructions[row]
        value: object = None
        span: Span | None = None
        if isinstance(label, SlotLabel):
            spans = self.spans(row)
            if spans is None:
                raise DataError(
                    f"sample {row}: the instruction {instruction!r} does not match the pattern "
                    f"{self.plan.instruction!r}, so `{module}` has no `slot({label.slot})` value; "
                    "fix the instruction or the hierarchy's `instruction`"
                )
            span = spans[label.slot]
            value = instruction[span[0] : span[1]]
        elif isinstance(label, AskLabel):
            value = self._column(self.demos.answers, label.question, module, "answers")[row]
        elif isinstance(label, FieldLabel):
            value = self._column(self.demos.fields, label.key, module, "fields")[row]
        else:
            return None, None
        index = _class_index(head, value, module, row)
        if span is None:
            span = word_span(head.classes[index], instruction)
        return index, span

    def point(self, module: str, row: int) -> tuple[float, float] | None:
        """Pixel location (u, v) for a point2d module, or None where it is unknown."""
        label = self.heads[module].supervision
        if isinstance(label, FieldLabel):
            u, v = self._column(self.demos.fields, label.key, module, "fields")[row][:2]
            return float(u), float(v)
        if isinstance(label, DetectLabel):
            named, _ = self.category(label.module, row)
            table = self._objects(module)
            if named is None or table is None:
                return None
            name = self.heads[label.module].classes[named]
            location = table[row].get(name)
            return None if location is None else (float(location[0]), float(location[1]))
        return None

    def _objects(self, module: str) -> list[dict[str, tuple[float, float]]] | None:
        # Asked once per row; the module's table is the same for every row, so find it once.
        if module not in self._object_tables:
            image = self.plan.point_image(module)
            self._object_tables[module] = (
                self.demos.objects_by_image[image]
                if image in self.demos.objects_by_image
                else self.demos.objects
            )
        return self._object_tables[module]

    def _column(self, table: dict, key: str, module: str, what: str):  # noqa: ANN001, ANN202
        if key not in table:
            raise DataError(
                f"`{module}` is labelled from `{key}`, but the data has no such {what[:-1]}; "
                f"the data has {', '.join(map(repr, table)) or f'no {what}'}"
            )
        return table[key]


def _class_index(head: HeadPlan, value: object, module: str, row: int) -> int:
    # Recorded fields arrive as one-wide float rows; a whole number there is a class index.
    if isinstance(value, np.ndarray) and value.size == 1:
        value = value.reshape(()).item()
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        if 0 <= int(value) < len(head.classes):
            return int(value)
    else:
        text = str(value.decode() if isinstance(value, bytes) else value).strip()
        lowered = [c.lower() for c in head.classes]
        if text.lower() in lowered:
            return lowered.index(text.lower())
    raise DataError(
        f"sample {row}: `{module}` got the value {value!r}, which is not one of its classes "
        f"({', '.join(head.classes)}); add it to the module's category"
    )


def make_batch(plan: Plan, demos: Demos, rows: list[int] | np.ndarray) -> Batch:
    """The batch of `rows` of `demos` for `plan`: inputs, labels, presence and label spans."""
    rows = [int(r) for r in rows]
    instructions = [demos.instructions[r] for r in rows]
    inputs: dict[str, torch.Tensor | list[str]] = {}
    for item in plan.inputs:
        if item.type.kind == "text":
            inputs[item.name] = instructions
            continue
        if item.name not in demos.observations:
            raise DataError(
                f"the plan's input `{item.name}` has no observations in the data; "
                f"it has {', '.join(map(repr, demos.observations)) or 'none'}"
            )
        values = torch.from_numpy(np.ascontiguousarray(demos.observations[item.name][rows]))
        inputs[item.name] = values if values.dtype == torch.uint8 else values.float()

    resolver = _Resolver(plan, demos)
    batch = Batch(inputs)
    for head in plan.heads:
        if head.supervision is None:
            continue
        present = [True] * len(rows)
        if head.type == "category":
            found = [resolver.category(head.module, r) for r in rows]
            present = [index is not None for index, _ in found]
            values = torch.tensor([index or 0 for index, _ in found], dtype=torch.long)
            batch.label_spans[head.module] = [span for _, span in found]
        elif head.type == "point2d":
            points = [resolver.point(head.module, r) for r in rows]
            present = [p is not None for p in points]
            values = torch.tensor([p or (0.0, 0.0) for p in points], dtype=torch.float32)
        elif head.type == "action":
            if demos.actions is None:
                raise DataError(
                    f"`{head.module}` is labelled `~ action`, but the data has no actions"
                )
            values = torch.as_tensor(demos.actions[rows], dtype=torch.float32).reshape(
                len(rows), -1
            )
            if demos.action_present is not None:
                present = demos.action_present[rows].tolist()
        else:  # vector: always a field
            label = head.supervision
            assert isinstance(label, FieldLabel)
            column = resolver._column(demos.fields, label.key, head.module, "fields")
            values = torch.as_tensor(column[rows], dtype=torch.float32).reshape(len(rows), -1)
            # A step whose field holds a NaN has no label: the module skips it, as a
            # point2d module skips a frame where its object is hidden.
            labelled = torch.isfinite(values).all(dim=1)
            if not bool(labelled.all()):
                present = labelled.tolist()
                values = torch.nan_to_num(values, nan=0.0, posinf=0.0, neginf=0.0)
        if values.dim() == 2 and values.shape[1] != head.dim:
            raise DataError(
                f"`{head.module}` needs labels of width {head.dim}, "
                f"the data has {values.shape[1]}; fix the module's type or the data"
            )
        batch.labels[head.module] = values
        batch.present[head.module] = torch.tensor(present, dtype=torch.bool)
    return batch
