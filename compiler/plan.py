"""The plan: what a checked hierarchy compiles to (spec section 5), typed and serialisable.

A plan is everything the generic model and its losses need: the token layout, the
attention mask of every layer, one head per supervised module and the supervision
target of every module at its own layer. It never names a file or a framework, so
the same plan drives training, inspection and reuse.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any, Final, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from automa_dsl.model import InputType, Label, ModuleType

PLAN_FORMAT: Final = "automa-plan/1"

MaskMode = Literal["hard", "soft", "none"]
MASK_MODES: tuple[MaskMode, ...] = ("hard", "soft", "none")

# The loss each head type gets by default (the language's type table).
LossKind = Literal["cross_entropy", "l1", "mse"]
HeadType = Literal["category", "point2d", "vector", "action"]


def point_image(sources: Sequence[str], images: Sequence[str]) -> str | None:
    """The image whose pixels a point2d module is in: its first image source, else the first."""
    image_set = set(images)
    return next((name for name in sources if name in image_set), next(iter(images), None))


DEFAULT_LOSS: dict[HeadType, LossKind] = {
    "category": "cross_entropy",
    "point2d": "l1",
    "vector": "mse",
    "action": "l1",
}


class _Frozen(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class TokenBlock(_Frozen):
    """A run of tokens: an input's `count` tokens, or one module's slot."""

    name: str
    kind: Literal["input", "module"]
    start: int = Field(ge=0)
    count: int = Field(ge=0)

    @property
    def stop(self) -> int:
        """One past the last token index."""
        return self.start + self.count


class InputPlan(_Frozen):
    """One observation stream and the tokens it becomes."""

    name: str
    type: InputType
    start: int = Field(ge=0)
    count: int = Field(ge=0)


class ModulePlan(_Frozen):
    """One sub-task module: its slot token, its layer and what it reads."""

    name: str
    type: ModuleType
    layer: int = Field(ge=1)
    slot: int = Field(ge=0, description="token index of the module's slot")
    sources: tuple[str, ...]
    module_sources: tuple[str, ...] = Field(
        description="the sources that are modules: their outputs condition this module's query"
    )
    output: bool = False


class LayerPlan(_Frozen):
    """One attention layer: the modules it computes and its mask.

    The mask is kept as runs of allowed token indices per module row, so that a
    plan for a large hierarchy stays small in memory; `mask` is the dense 0/1 view
    that the JSON form carries.
    """

    index: int = Field(ge=1)
    active: tuple[str, ...]
    allowed: tuple[tuple[tuple[int, int], ...], ...] = Field(
        exclude=True,
        description="per module row (module order): (start, count) runs of allowed tokens",
    )
    width: int = Field(ge=0, exclude=True, description="columns: the total token count")

    @model_validator(mode="before")
    @classmethod
    def _from_dense(cls, data: Any) -> Any:
        # The JSON form carries the dense mask; read it back into runs.
        if isinstance(data, dict) and "mask" in data and "allowed" not in data:
            data = dict(data)
            dense = data.pop("mask")
            data["allowed"] = tuple(_runs(row) for row in dense)
            data["width"] = len(dense[0]) if dense else 0
        return data

    @property
    def mask(self) -> list[list[int]]:
        """Dense mask: a row per module slot, a column per token; 1 = may attend."""
        rows = []
        for runs in self.allowed:
            row = [0] * self.width
            for start, count in runs:
                row[start : start + count] = [1] * count
            rows.append(row)
        return rows

    def allowed_tokens(self, row: int) -> list[int]:
        """Token indices that module row `row` may attend to."""
        return [
            index for start, count in self.allowed[row] for index in range(start, start + count)
        ]


class HeadPlan(_Frozen):
    """The prediction head of one supervised module and its loss."""

    module: str
    type: HeadType
    dim: int = Field(ge=1)
    loss: LossKind
    label: str | None = Field(description="the label in `.hier` form, e.g. `slot(object)`")
    supervision: Label | None = Field(
        default=None, description="the label as a typed record: where l_n of Eq. 2 comes from"
    )
    classes: tuple[str, ...] = ()
    horizon: int = 1
    scale: tuple[int, int] | None = Field(
        default=None, description="point2d: (width, height) in pixels of the image it reads"
    )
    image: str | None = Field(
        default=None, description="point2d: the image input whose pixels it predicts"
    )
    output: bool = False

    @property
    def step_dim(self) -> int:
        """Values per step: `dim` over the chunk's steps (an action chunk is step-major)."""
        return self.dim // self.horizon


class FocusPlan(_Frozen):
    """A source whose supervision target narrows, per sample, to the labelled part."""

    source: str
    kind: Literal["patch", "tokens"]
    start: int = Field(ge=0)
    count: int = Field(ge=0)


class TargetPlan(_Frozen):
    """The keys Eq. 1 pulls a module's attention onto, at its own layer.

    `keys` are the module's allowed keys, or only its focused sources' tokens when it
    has a focus; each focused source narrows further, per sample, to the labelled
    patch or the label's tokens.
    """

    module: str
    layer: int = Field(ge=1)
    keys: tuple[int, ...]
    focus: tuple[FocusPlan, ...] = ()


class LossPlan(_Frozen):
    """Which loss terms the mask mode implies."""

    hierarchy: bool = Field(description="L_h (Eq. 1) is trained")


class Plan(_Frozen):
    """A compiled hierarchy: tokens, layers with masks, heads and attention targets."""

    format: Literal["automa-plan/1"] = PLAN_FORMAT
    hierarchy: str
    version: int
    hash: str
    mask_mode: MaskMode
    depth: int = Field(ge=0)
    tokens: tuple[TokenBlock, ...]
    inputs: tuple[InputPlan, ...]
    modules: tuple[ModulePlan, ...]
    layers: tuple[LayerPlan, ...]
    heads: tuple[HeadPlan, ...]
    targets: tuple[TargetPlan, ...]
    losses: LossPlan
    output: str
    instruction: str
    canonical_text: str

    @property
    def token_count(self) -> int:
        """All tokens: input tokens, then one slot per module."""
        return sum(block.count for block in self.tokens)

    @property
    def output_horizon(self) -> int:
        """Steps per prediction of the output module: H for `action(N, horizon=H)`, else 1."""
        head = self.head(self.output)
        return head.horizon if head is not None else 1

    @property
    def input_token_count(self) -> int:
        """Tokens that are keys and values only."""
        return sum(item.count for item in self.inputs)

    def module(self, name: str) -> ModulePlan:
        """The module called `name` (KeyError if there is none)."""
        for module in self.modules:
            if module.name == name:
                return module
        raise KeyError(name)

    def input(self, name: str) -> InputPlan:
        """The input called `name` (KeyError if there is none)."""
        for item in self.inputs:
            if item.name == name:
                return item
        raise KeyError(name)

    def head(self, module: str) -> HeadPlan | None:
        """The head of `module`, or None for a module without one."""
        return next((head for head in self.heads if head.module == module), None)

    def point_image(self, module: str) -> str | None:
        """The image input whose pixels point2d `module` is in (None without an image)."""
        head = self.head(module)
        if head is not None and head.image is not None:
            return head.image
        # Plans saved before heads named their image: the same rule, from the layout.
        images = [item.name for item in self.inputs if item.type.kind == "image"]
        return point_image(self.module(module).sources, images)

    def target(self, module: str) -> TargetPlan:
        """The attention target of `module`."""
        for target in self.targets:
            if target.module == module:
                return target
        raise KeyError(module)

    def to_dict(self) -> dict[str, Any]:
        """The JSON-ready form, with the dense masks that section 5 names."""
        data = self.model_dump(mode="json")
        for layer_data, layer in zip(data["layers"], self.layers, strict=True):
            layer_data["mask"] = layer.mask
        return data

    def to_json(self, indent: int | None = None) -> str:
        """Deterministic JSON: the same hierarchy and options give the same bytes."""
        if indent is None:
            return json.dumps(self.to_dict(), separators=(",", ":"), ensure_ascii=False)
        return _pretty(self.to_dict(), indent)

    @classmethod
    def from_json(cls, text: str | bytes) -> Plan:
        """Read a plan written by `to_json`."""
        return cls.model_validate(json.loads(text))


def _runs(row: list[int]) -> tuple[tuple[int, int], ...]:
    runs: list[tuple[int, int]] = []
    start = None
    for index, value in enumerate([*row, 0]):
        if value and start is None:
            start = index
        elif not value and start is not None:
            runs.append((start, index - start))
            start = None
    return tuple(runs)


def _pretty(value: Any, indent: int, level: int = 0) -> str:
    # Like json.dumps(indent=...), except that a list of plain values stays on one
    # line, so a mask reads like the matrix it is.
    pad = " " * (indent * (level + 1))
    end = " " * (indent * level)
    if isinstance(value, dict):
        if all(not isinstance(item, dict | list) for item in value.values()):
            inline = (
                f"{json.dumps(k, ensure_ascii=False)}: {_pretty(v, indent)}"
                for k, v in value.items()
            )
            return "{" + ", ".join(inline) + "}"
        items = [
            f"{pad}{json.dumps(key, ensure_ascii=False)}: {_pretty(item, indent, level + 1)}"
            for key, item in value.items()
        ]
        return "{\n" + ",\n".join(items) + "\n" + end + "}"
    if isinstance(value, list):
        if all(not isinstance(item, dict | list) for item in value):
            return "[" + ", ".join(json.dumps(item, ensure_ascii=False) for item in value) + "]"
        items = [pad + _pretty(item, indent, level + 1) for item in value]
        return "[\n" + ",\n".join(items) + "\n" + end + "]"
    return json.dumps(value, ensure_ascii=False)
