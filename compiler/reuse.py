"""Reuse plans: how a child hierarchy's parameters start from a trained parent's.

A plan has one row per parameter group ("unit") of the child model, in the
model's naming (`compiler/model.py`): an input encoder `inputs.<Input>`, a module
slot `modules.<Module>`, a head `heads.<Module>` and an attention layer
`layers.<i>`. Each row is one of

- `freeze`: the parent's values, and no gradient;
- `finetune`: the parent's values, trained further;
- `reinit`: there is a parent counterpart, but the row starts fresh (a rule says
  so, or a shape no longer fits: the reason names the tensor);
- `new`: nothing in the parent to start from.

The rules of the child's `reuse from` block come first (`OLD -> NEW MODE`,
`NAME MODE`), then `* MODE` for everything no rule names (layers included),
then the language's defaults: the same name in parent and child is `finetune`,
a new name is fresh, and what only the parent has is dropped (section 3).

A module's conditioning maps are keyed by its module sources
(`modules.M.condition.S.*`), so they are read through the same renames: when
`Object -> Top`, the parent's `modules.RedLoc.condition.Object` feeds the child's
`modules.RedLoc.condition.Top`. A map for a source the parent module never read
has no counterpart; it starts fresh and is always trained, even in a frozen row.

This module computes plans from shapes alone and imports no framework;
`parameter_shapes` and `apply_reuse` load torch when they are called.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, Final, Literal

from pydantic import BaseModel, ConfigDict, Field

from automa_dsl.diagnostics import did_you_mean
from automa_dsl.formatter import format_label, format_type
from automa_dsl.model import DetectLabel, Hierarchy, Input, Module, ReuseMode, ReuseRule
from automa_dsl.semantic_diff import spell_rule

if TYPE_CHECKING:
    import torch

    from compiler.config import ModelConfig
    from compiler.model import PlanModel
    from compiler.plan import Plan

REUSE_FORMAT: Final = "automa-reuse/1"

UnitKind = Literal["input", "module", "head", "layer"]
RowMode = Literal["freeze", "finetune", "reinit", "new"]
ROW_MODES: tuple[RowMode, ...] = ("freeze", "finetune", "reinit", "new")

# The model's top-level containers, by unit kind.
_CONTAINERS: dict[str, UnitKind] = {
    "inputs": "input",
    "modules": "module",
    "heads": "head",
    "layers": "layer",
}
_CONDITION = "condition"

Shapes = Mapping[str, Sequence[int]]
Item = Input | Module


class ReuseError(ValueError):
    """A reuse plan cannot be made: a one-line reason with a fix.

    `rule` is the index of the reuse rule at fault (for a file position), if any.
    """

    def __init__(self, message: str, rule: int | None = None) -> None:
        super().__init__(message)
        self.rule = rule


class _Frozen(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class ParameterRow(_Frozen):
    """One child tensor and its parent counterpart (None: nothing to start from)."""

    name: str
    shape: tuple[int, ...]
    source: str | None = None
    source_shape: tuple[int, ...] | None = None


class ReuseRow(_Frozen):
    """How one child unit starts: its mode, where from, which rule or default decided."""

    kind: UnitKind
    name: str = Field(description="the input or module name, or the layer index")
    unit: str = Field(description="the parameter prefix, e.g. `heads.Top`")
    mode: RowMode
    source: str | None = Field(description="the parent unit it comes from, e.g. `heads.Object`")
    rule: str | None = Field(description="the reuse rule that decided, as written; None: a default")
    reason: str
    parameters: tuple[ParameterRow, ...]

    @property
    def loads(self) -> bool:
        """True when the row starts from the parent's values."""
        return self.mode in ("freeze", "finetune")

    @property
    def loaded(self) -> tuple[ParameterRow, ...]:
        """The tensors copied from the parent."""
        if not self.loads:
            return ()
        return tuple(p for p in self.parameters if p.source is not None)

    @property
    def fresh(self) -> tuple[ParameterRow, ...]:
        """The tensors that keep their fresh initialisation."""
        if not self.loads:
            return self.parameters
        return tuple(p for p in self.parameters if p.source is None)


class DroppedUnit(_Frozen):
    """A parent unit that no child row starts from."""

    kind: UnitKind
    name: str
    unit: str
    reason: str
    parameters: tuple[str, ...]


class ReusePlan(_Frozen):
    """The reuse plan of a child from a parent: a row per child unit, and what is dropped."""

    format: Literal["automa-reuse/1"] = REUSE_FORMAT
    child: str
    child_hash: str
    parent: str
    parent_hash: str
    rows: tuple[ReuseRow, ...]
    dropped: tuple[DroppedUnit, ...]
    unused: tuple[str, ...] = Field(
        description="parent tensors outside dropped units that nothing loads "
        "(sources of reinit rows, conditioning maps of sources the child dropped)"
    )

    def row(self, unit: str) -> ReuseRow:
        """The row of a unit such as `modules.Top` (KeyError if there is none)."""
        for row in self.rows:
            if row.unit == unit:
                return row
        raise KeyError(unit)

    def loaded_parameters(self) -> dict[str, str]:
        """Child tensor -> the parent tensor it is copied from."""
        return {p.name: p.source for row in self.rows for p in row.loaded if p.source is not None}

    def frozen_parameters(self) -> list[str]:
        """Child tensors that get the parent's values and no gradient."""
        return [p.name for row in self.rows if row.mode == "freeze" for p in row.loaded]

    def counts(self) -> dict[str, int]:
        """Rows per mode, in the order freeze, finetune, reinit, new."""
        return {mode: sum(1 for row in self.rows if row.mode == mode) for mode in ROW_MODES}

    def to_dict(self) -> dict[str, Any]:
        """The JSON-ready form."""
        return self.model_dump(mode="json")

    def to_json(self, indent: int | None = 2) -> str:
        """Deterministic JSON."""
        return json.dumps(self.to_dict(), indent=indent, ensure_ascii=False)


# --- the plan ------------------------------------------------------------------


def plan_reuse(
    child: Hierarchy, parent: Hierarchy, child_shapes: Shapes, parent_shapes: Shapes
) -> ReusePlan:
    """The reuse plan of `child` from `parent`, given both models' tensor shapes."""
    if child.parent is not None and child.parent != parent.name:
        raise ReuseError(
            f"`{child.name}` grows from `{child.parent}`, but the parent given is "
            f"`{parent.name}`; pass {child.parent}.hier (or a checkpoint of it)"
        )
    rules = child.reuse.rules if child.reuse is not None else ()
    explicit, default = _read_rules(rules, child, parent)
    origin = {name: rule.old for name, (_, rule) in explicit.items()}
    child_items = _items(child)
    parent_items = _items(parent)
    for name, item in child_items.items():
        if name not in origin and name in parent_items:
            if _kind(parent_items[name]) == _kind(item):
                origin[name] = name

    child_units = _group(child_shapes)
    parent_units = _group(parent_shapes)
    _require_units(child, child_units, "child")
    rows: list[ReuseRow] = []
    for unit, kind, name in _ordered_units(child, child_units):
        decision = _decide(kind, name, explicit, default, origin, child_items, parent_items)
        rows.append(_row(unit, kind, decision, origin, child_shapes, parent_shapes, parent_units))

    used_units = {row.source for row in rows if row.source is not None}
    loaded = {p.source for row in rows for p in row.loaded}
    dropped: list[DroppedUnit] = []
    unused: list[str] = []
    for unit, names in parent_units.items():
        kind, name = _unit_kind(unit), unit.split(".", 1)[1]
        if unit not in used_units:
            dropped.append(
                DroppedUnit(
                    kind=kind,
                    name=name,
                    unit=unit,
                    reason=_drop_reason(kind, name, child, child_items, explicit),
                    parameters=tuple(names),
                )
            )
        else:
            unused.extend(n for n in names if n not in loaded)
    return ReusePlan(
        child=child.name,
        child_hash=child.hash,
        parent=parent.name,
        parent_hash=parent.hash,
        rows=tuple(rows),
        dropped=tuple(dropped),
        unused=tuple(unused),
    )


_Decision = tuple[RowMode, str | None, str | None, str]  # mode, parent item, rule text, reason


def _read_rules(
    rules: Sequence[ReuseRule], child: Hierarchy, parent: Hierarchy
) -> tuple[dict[str, tuple[int, ReuseRule]], tuple[int, ReuseRule] | None]:
    """Rules by the child name they initialise, and the `*` rule; every name checked."""
    child_items, parent_items = _items(child), _items(parent)
    explicit: dict[str, tuple[int, ReuseRule]] = {}
    default: tuple[int, ReuseRule] | None = None
    for index, rule in enumerate(rules):
        text = f"`{spell_rule(rule)}`"
        if rule.old == "*":
            if default is not None and default[1].mode != rule.mode:
                raise ReuseError(
                    f"reuse rule {text} contradicts `{spell_rule(default[1])}`; keep one `*` rule",
                    index,
                )
            default = default or (index, rule)
            continue
        if rule.old not in parent_items:
            hint = did_you_mean(rule.old, list(parent_items))
            raise ReuseError(
                f"reuse rule {text} names `{rule.old}`, which the parent `{parent.name}` "
                "does not define; " + (hint or f"it has {_listing(parent_items)}"),
                index,
            )
        target = child_items.get(rule.target)
        if target is None:  # the checker reports this (E102); a plan needs it too
            raise ReuseError(
                f"reuse rule {text} names `{rule.target}`, which `{child.name}` does not define",
                index,
            )
        old_kind, new_kind = _kind(parent_items[rule.old]), _kind(target)
        if old_kind != new_kind:
            raise ReuseError(
                f"reuse rule {text} starts the {new_kind} `{rule.target}` from the "
                f"{old_kind} `{rule.old}`; map inputs to inputs and modules to modules",
                index,
            )
        earlier = explicit.get(rule.target)
        if earlier is not None and earlier[1] != rule:
            raise ReuseError(
                f"reuse rule {text} and `{spell_rule(earlier[1])}` both initialise "
                f"`{rule.target}`; keep one of them",
                index,
            )
        explicit.setdefault(rule.target, (index, rule))
    return explicit, default


def _decide(
    kind: UnitKind,
    name: str,
    explicit: Mapping[str, tuple[int, ReuseRule]],
    default: tuple[int, ReuseRule] | None,
    origin: Mapping[str, str],
    child_items: Mapping[str, Item],
    parent_items: Mapping[str, Item],
) -> _Decision:
    """Mode, parent item, deciding rule and reason for one child unit, before shapes."""
    default_mode: ReuseMode = default[1].mode if default is not None else "finetune"
    default_rule = spell_rule(default[1]) if default is not None else None
    if kind == "layer":
        # Layers carry no name in a `.hier` file; layer i starts from the parent's layer i.
        return default_mode, name, default_rule, f"layer {name}, from the parent's layer {name}"
    if name in explicit:
        _, rule = explicit[name]
        source = rule.old
        return (
            rule.mode,
            source,
            spell_rule(rule),
            _changes(child_items[name], parent_items[source], origin, renamed=source != name),
        )
    if name in origin:
        return (
            default_mode,
            name,
            default_rule,
            _changes(child_items[name], parent_items[name], origin, renamed=False),
        )
    if name in parent_items:
        mine, theirs = _kind(child_items[name]), _kind(parent_items[name])
        return "new", None, None, f"`{name}` is {_a(mine)} here and {_a(theirs)} in the parent"
    return "new", None, None, f"the parent has no `{name}`"


def _row(
    unit: str,
    kind: UnitKind,
    decision: _Decision,
    origin: Mapping[str, str],
    child_shapes: Shapes,
    parent_shapes: Shapes,
    parent_units: Mapping[str, list[str]],
) -> ReuseRow:
    """The row for one unit: its tensors matched to the parent's, and shape checks."""
    mode, source_item, rule, reason = decision
    name = unit.split(".", 1)[1]
    names = [tensor for tensor in child_shapes if tensor.startswith(unit + ".")]
    container = unit.split(".", 1)[0]
    source_unit = f"{container}.{source_item}" if source_item is not None else None
    if source_unit is not None and source_unit not in parent_units:
        missing = (
            f"the parent has no layer {name}"
            if kind == "layer"
            else f"the parent's `{source_item}` has no {kind}"
        )
        return _fresh_row(unit, kind, names, child_shapes, missing)

    parameters: list[ParameterRow] = []
    for tensor in names:
        counterpart = (
            _counterpart(tensor, unit, source_unit, origin) if source_unit is not None else None
        )
        if counterpart is not None and counterpart not in parent_shapes:
            counterpart = None
        parameters.append(
            ParameterRow(
                name=tensor,
                shape=tuple(child_shapes[tensor]),
                source=counterpart,
                source_shape=tuple(parent_shapes[counterpart]) if counterpart else None,
            )
        )
    if source_unit is None:
        return ReuseRow(
            kind=kind,
            name=name,
            unit=unit,
            mode="new",
            source=None,
            rule=None,
            reason=reason,
            parameters=tuple(parameters),
        )

    misfit = next(
        (p for p in parameters if p.source is not None and p.shape != p.source_shape), None
    )
    structure = _structure_change(unit, source_unit, names, parent_units[source_unit])
    if misfit is not None:
        mode = "reinit"
        reason = (
            f"{reason}; `{_suffix(misfit.name, unit)}` is {_shape(misfit.shape)} here and "
            f"{_shape(misfit.source_shape)} in the parent, so the {kind} starts fresh"
        )
    elif structure is not None:
        mode = "reinit"
        reason = f"{reason}; {structure}, so the {kind} starts fresh"
    elif mode != "reinit":
        fresh = [_suffix(p.name, unit) for p in parameters if p.source is None]
        if fresh:
            reason += f"; fresh (no counterpart, trained): {', '.join(fresh)}"
    return ReuseRow(
        kind=kind,
        name=name,
        unit=unit,
        mode=mode,
        source=source_unit,
        rule=rule,
        reason=reason,
        parameters=tuple(parameters),
    )


def _fresh_row(
    unit: str, kind: UnitKind, names: Sequence[str], child_shapes: Shapes, reason: str
) -> ReuseRow:
    return ReuseRow(
        kind=kind,
        name=unit.split(".", 1)[1],
        unit=unit,
        mode="new",
        source=None,
        rule=None,
        reason=reason,
        parameters=tuple(ParameterRow(name=n, shape=tuple(child_shapes[n])) for n in names),
    )


def _counterpart(tensor: str, unit: str, source_unit: str, origin: Mapping[str, str]) -> str | None:
    """The parent tensor for a child tensor: same suffix, a conditioning source renamed."""
    suffix = _suffix(tensor, unit)
    parts = suffix.split(".")
    if unit.startswith("modules.") and len(parts) >= 2 and parts[0] == _CONDITION:
        source = origin.get(parts[1])
        if source is None:
            return None  # a source the parent never had: nothing to read it with
        parts[1] = source
    return f"{source_unit}.{'.'.join(parts)}"


def _structure_change(
    unit: str, source_unit: str, names: Sequence[str], parent_names: Sequence[str]
) -> str | None:
    """How the unit's tensors differ in kind (an encoder of another type), if they do."""

    def fixed(all_names: Sequence[str], prefix: str) -> set[str]:
        suffixes = (_suffix(n, prefix) for n in all_names)
        return {s for s in suffixes if not s.startswith(f"{_CONDITION}.")}

    mine, theirs = fixed(names, unit), fixed(parent_names, source_unit)
    if mine == theirs:
        return None
    only_mine = sorted(mine - theirs)
    only_theirs = sorted(theirs - mine)
    parts = []
    if only_mine:
        parts.append(f"only this one has {_few(only_mine)}")
    if only_theirs:
        parts.append(f"only the parent has {_few(only_theirs)}")
    return "its tensors differ (" + "; ".join(parts) + ")"


def _changes(child: Item, parent: Item, origin: Mapping[str, str], renamed: bool) -> str:
    """What differs between a child item and the parent item it starts from."""
    start = f"from the parent's `{parent.name}`" if renamed else "same name"
    found: list[str] = []
    if child.type != parent.type:
        found.append(f"type {format_type(parent.type)} -> {format_type(child.type)}")
    if isinstance(child, Module) and isinstance(parent, Module):
        mine = {(origin.get(s.name, s.name), s.focus): s for s in child.sources}
        theirs = {(s.name, s.focus): s for s in parent.sources}
        added = [_spell(mine[key]) for key in mine if key not in theirs]
        removed = [_spell(theirs[key]) for key in theirs if key not in mine]
        if added:
            found.append("sources +" + ", +".join(added))
        if removed:
            found.append("sources -" + ", -".join(removed))
        if _label(child.label, origin) != _label(parent.label, {}):
            old = format_label(parent.label) if parent.label else "none"
            new = format_label(child.label) if child.label else "none"
            found.append(f"label {old} -> {new}")
    if not found:
        return f"{start}, same signature"
    return f"{start}; {'; '.join(found)}"


def _label(label: Any, origin: Mapping[str, str]) -> object:
    if isinstance(label, DetectLabel):
        return ("detect", origin.get(label.module, label.module))
    return label


def _spell(source: Any) -> str:
    return source.name + ("@label" if source.focus == "label" else "")


def _drop_reason(
    kind: UnitKind,
    name: str,
    child: Hierarchy,
    child_items: Mapping[str, Item],
    explicit: Mapping[str, tuple[int, ReuseRule]],
) -> str:
    if kind == "layer":
        return f"`{child.name}` has fewer layers"
    if name in explicit:
        return f"`{name}` here starts from the parent's `{explicit[name][1].old}` (a rule)"
    if name in child_items:
        return f"`{name}` is {_a(_kind(child_items[name]))} here, of another kind"
    return f"only the parent has `{name}`"


def _a(kind: str) -> str:
    return f"an {kind}" if kind[0] in "aeiou" else f"a {kind}"


# --- shapes and units ------------------------------------------------------------


def _group(shapes: Shapes) -> dict[str, list[str]]:
    """Tensor names by unit (`modules.Top`), in their given order."""
    units: dict[str, list[str]] = {}
    for name in shapes:
        parts = name.split(".")
        if len(parts) < 3 or parts[0] not in _CONTAINERS:
            raise ReuseError(
                f"tensor `{name}` is not named like a model parameter "
                "(inputs.*, modules.*, layers.*, heads.*); was it written by automa?"
            )
        units.setdefault(f"{parts[0]}.{parts[1]}", []).append(name)
    return units


def _unit_kind(unit: str) -> UnitKind:
    return _CONTAINERS[unit.split(".", 1)[0]]


def _ordered_units(
    hierarchy: Hierarchy, units: Mapping[str, list[str]]
) -> list[tuple[str, UnitKind, str]]:
    """Inputs, then each module's slot and head, then layers: the order a reader expects."""
    ordered: list[tuple[str, UnitKind, str]] = []
    for item in hierarchy.inputs:
        ordered.append((f"inputs.{item.name}", "input", item.name))
    for module in hierarchy.modules:
        ordered.append((f"modules.{module.name}", "module", module.name))
        if f"heads.{module.name}" in units:
            ordered.append((f"heads.{module.name}", "head", module.name))
    layers = sorted(
        (unit for unit in units if unit.startswith("layers.")),
        key=lambda unit: int(unit.split(".")[1]) if unit.split(".")[1].isdigit() else 0,
    )
    ordered.extend((unit, "layer", unit.split(".")[1]) for unit in layers)
    return [entry for entry in ordered if entry[0] in units]


def _require_units(hierarchy: Hierarchy, units: Mapping[str, list[str]], what: str) -> None:
    known = {f"inputs.{i.name}" for i in hierarchy.inputs}
    known |= {f"{c}.{m.name}" for m in hierarchy.modules for c in ("modules", "heads")}
    stray = [u for u in units if not u.startswith("layers.") and u not in known]
    if stray:
        raise ReuseError(
            f"the {what} tensors name {_few(stray)}, which `{hierarchy.name}` does not define; "
            "the shapes belong to another hierarchy"
        )


def _items(hierarchy: Hierarchy) -> dict[str, Item]:
    found: dict[str, Item] = {}
    items: list[Item] = [*hierarchy.inputs, *hierarchy.modules]
    for item in items:
        found.setdefault(item.name, item)
    return found


def _kind(item: Item) -> Literal["input", "module"]:
    return "input" if isinstance(item, Input) else "module"


def _suffix(name: str, unit: str) -> str:
    return name[len(unit) + 1 :]


def _shape(shape: Sequence[int] | None) -> str:
    return "(" + ", ".join(str(s) for s in (shape or ())) + ")"


def _few(names: Sequence[str], limit: int = 3) -> str:
    shown = ", ".join(f"`{n}`" for n in names[:limit])
    return shown + (f" and {len(names) - limit} more" if len(names) > limit else "")


def _listing(items: Mapping[str, Item]) -> str:
    return _few(list(items), limit=8)


def verify_sources(plan: ReusePlan, parent_shapes: Shapes) -> None:
    """Raise ReuseError unless every tensor the plan loads exists in the parent with its shape."""
    for row in plan.rows:
        for parameter in row.loaded:
            assert parameter.source is not None
            found = parent_shapes.get(parameter.source)
            if found is None:
                raise ReuseError(
                    f"`{row.unit}` would load `{parameter.source}`, which the parent's tensors "
                    "lack; make the plan from these tensors"
                )
            if tuple(found) != parameter.shape:
                raise ReuseError(
                    f"`{parameter.source}` is {_shape(found)}, `{parameter.name}` needs "
                    f"{_shape(parameter.shape)}; make the plan from these tensors"
                )


# --- with a model ------------------------------------------------------------------


def parameter_shapes(plan: Plan, config: ModelConfig) -> dict[str, tuple[int, ...]]:
    """The shape of every tensor of the model that `plan` and `config` build."""
    from compiler.model import build_model

    # Building the model is the one source of truth for its tensors (a few ms here);
    # the meta device cannot run the plan's mask set-up.
    model = build_model(plan, config)
    return {name: tuple(tensor.shape) for name, tensor in model.state_dict().items()}


def apply_reuse(
    model: PlanModel, plan: ReusePlan, parent_tensors: Mapping[str, torch.Tensor]
) -> dict[str, int]:
    """Copy the parent's values into `model` as the plan says and freeze what it freezes.

    Returns the number of tensors copied, frozen and left fresh.
    """
    import torch

    own = dict(model.named_parameters())
    planned = {p.name for row in plan.rows for p in row.parameters}
    if planned != set(own):
        extra = sorted(set(own) - planned) or sorted(planned - set(own))
        raise ReuseError(
            f"the reuse plan does not fit this model ({_few(extra)}); "
            "make the plan from this model's shapes"
        )
    if plan.child_hash != model.plan.hash:
        raise ReuseError(
            f"the reuse plan is for `{plan.child}` ({plan.child_hash[:12]}), the model is "
            f"`{model.plan.hierarchy}` ({model.plan.hash[:12]}); make the plan for this model"
        )
    copied = frozen = 0
    with torch.no_grad():
        for row in plan.rows:
            for parameter in row.loaded:
                assert parameter.source is not None
                value = parent_tensors.get(parameter.source)
                if value is None:
                    raise ReuseError(
                        f"the parent has no tensor `{parameter.source}` for `{parameter.name}`; "
                        "make the plan from the checkpoint's own tensors (--from)"
                    )
                target = own[parameter.name]
                if tuple(value.shape) != tuple(target.shape):
                    raise ReuseError(
                        f"`{parameter.source}` is {_shape(value.shape)}, `{parameter.name}` "
                        f"needs {_shape(target.shape)}; make the plan from these tensors"
                    )
                target.copy_(value.to(dtype=target.dtype, device=target.device))
                copied += 1
                if row.mode == "freeze":
                    target.requires_grad_(False)
                    frozen += 1
    return {"copied": copied, "frozen": frozen, "fresh": len(own) - copied}
