"""Differences in meaning between two hierarchies: what `automa diff` reports.

Two hierarchies are compared item by item, never line by line: the order of
items, comments and layout are not differences. Sources are compared as a set
(attention does not depend on their order), category classes as a list (the
class order is the order of the head's logits).

A module (or input) whose name changed but whose signature did not, and whose
dependants moved with it, is a rename. The signature is the type, the sources
(with focus) and the label; names inside it are read through the renames found
so far, so a chain of renamed modules is found whole.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Literal

from automa_dsl.formatter import format_label, format_type, quote
from automa_dsl.model import DetectLabel, Hierarchy, Input, Label, Module, ReuseRule, Source

Op = Literal["added", "removed", "changed", "renamed"]
What = Literal["input", "module", "source", "label", "type", "output", "meta", "reuse"]
Value = str | int | None

OPS: tuple[Op, ...] = ("added", "removed", "changed", "renamed")
WHATS: tuple[What, ...] = (
    "input",
    "module",
    "source",
    "label",
    "type",
    "output",
    "meta",
    "reuse",
)

# The pseudo-dependant that stands for `output NAME`.
_OUTPUT = "\x00output"
# The name of the `reuse from PARENT` header in changes.
REUSE_FROM = "from"

Item = Input | Module


@dataclass(frozen=True)
class Change:
    """One difference in meaning; `name` is the item's name in B (in A when removed)."""

    op: Op
    what: What
    name: str
    old: Value = None
    new: Value = None

    def to_json(self) -> dict[str, Value]:
        """The record of `automa diff --json`."""
        return {
            "op": self.op,
            "what": self.what,
            "name": self.name,
            "old": self.old,
            "new": self.new,
        }


# --- items and references -----------------------------------------------------


def all_items(hierarchy: Hierarchy) -> list[Item]:
    """Inputs, then modules, in file order."""
    return [*hierarchy.inputs, *hierarchy.modules]


def items_of(hierarchy: Hierarchy) -> dict[str, Item]:
    """Inputs and modules by name; of a name defined twice, the first definition."""
    found: dict[str, Item] = {}
    for item in all_items(hierarchy):
        found.setdefault(item.name, item)
    return found


def dependants_of(hierarchy: Hierarchy) -> dict[str, set[str]]:
    """For each name, the modules that read it (as a source or a `detect` target)."""
    found: dict[str, set[str]] = {}
    for module in hierarchy.modules:
        for source in module.sources:
            found.setdefault(source.name, set()).add(module.name)
        if isinstance(module.label, DetectLabel):
            found.setdefault(module.label.module, set()).add(module.name)
    if hierarchy.output is not None:
        found.setdefault(hierarchy.output, set()).add(_OUTPUT)
    return found


def _label_key(label: Label | None, rename: Mapping[str, str]) -> object:
    if isinstance(label, DetectLabel):
        return ("detect", rename.get(label.module, label.module))
    return label


def _signature(item: Item, rename: Mapping[str, str]) -> tuple[object, ...]:
    if isinstance(item, Input):
        return ("input", item.type)
    sources = frozenset((rename.get(s.name, s.name), s.focus) for s in item.sources)
    return ("module", item.type, sources, _label_key(item.label, rename))


# --- renames ------------------------------------------------------------------


def find_renames(a: Hierarchy, b: Hierarchy) -> dict[str, str]:
    """Names of A that B renamed, old -> new."""
    a_items, b_items = items_of(a), items_of(b)
    removed = [name for name in a_items if name not in b_items]
    added = [name for name in b_items if name not in a_items]
    if not removed or not added:
        return {}
    a_dependants, b_dependants = dependants_of(a), dependants_of(b)
    banned: set[tuple[str, str]] = set()
    while True:
        mapping = _pair_by_signature(a_items, b_items, removed, added, banned)
        # A rename must carry its dependants: whoever read the old name and is
        # still there now reads the new one. Otherwise it is a removal and an addition.
        unmoved = {
            (old, new)
            for old, new in mapping.items()
            if not {
                mapping.get(d, d)
                for d in a_dependants.get(old, set())
                if d == _OUTPUT or mapping.get(d, d) in b_items
            }
            <= b_dependants.get(new, set())
        }
        if not unmoved:
            return mapping
        banned |= unmoved


def _pair_by_signature(
    a_items: Mapping[str, Item],
    b_items: Mapping[str, Item],
    removed: list[str],
    added: list[str],
    banned: set[tuple[str, str]],
) -> dict[str, str]:
    mapping: dict[str, str] = {}
    # Repeat until nothing new pairs up: a module pairs once its renamed sources have.
    progress = True
    while progress:
        progress = False
        taken = set(mapping.values())
        for old in removed:
            if old in mapping:
                continue
            signature = _signature(a_items[old], mapping)
            for new in added:
                if new in taken or (old, new) in banned:
                    continue
                if _signature(b_items[new], {}) == signature:
                    mapping[old] = new
                    taken.add(new)
                    progress = True
                    break
    return mapping


# --- spelling -----------------------------------------------------------------


def spell_source(source: Source) -> str:
    """A source as written: `Image@label` or `Lang`."""
    return source.name + ("@label" if source.focus == "label" else "")


def spell_item(item: Item) -> str:
    """An input's or module's definition without its name: `point2d <- Image@label ~ ...`."""
    text = format_type(item.type)
    if isinstance(item, Module):
        if item.sources:
            text += " <- " + ", ".join(spell_source(s) for s in item.sources)
        if item.label is not None:
            text += " ~ " + format_label(item.label)
    return text


def spell_rule(rule: ReuseRule) -> str:
    """A reuse rule as written: `RedLoc -> TopLoc finetune`, `Image freeze`."""
    if rule.new is not None:
        return f"{rule.old} -> {rule.new} {rule.mode}"
    return f"{rule.old} {rule.mode}"


def _kind(item: Item) -> Literal["input", "module"]:
    return "input" if isinstance(item, Input) else "module"


# --- the diff -----------------------------------------------------------------


def diff(a: Hierarchy, b: Hierarchy) -> list[Change]:
    """Every difference in meaning from A to B, in a stable order."""
    renames = find_renames(a, b)
    changes: list[Change] = []
    changes += _meta(a, b)
    a_items, b_items = items_of(a), items_of(b)
    renamed_from = {new: old for old, new in renames.items()}
    for kind in ("input", "module"):
        a_kind = {n: i for n, i in a_items.items() if _kind(i) == kind}
        b_kind = {n: i for n, i in b_items.items() if _kind(i) == kind}
        for name, item in a_kind.items():
            if name in renames:
                continue
            if name not in b_kind:
                changes.append(Change("removed", kind, name, old=spell_item(item)))
        for name, item in b_kind.items():
            old_name = renamed_from.get(name, name)
            before = a_kind.get(old_name)
            if before is None:
                changes.append(Change("added", kind, name, new=spell_item(item)))
                continue
            if old_name != name:
                changes.append(Change("renamed", kind, name, old=old_name, new=name))
            changes += _item_changes(before, item, renames)
    changes += _output(a, b, renames)
    changes += _reuse(a, b, renames)
    return changes


def _meta(a: Hierarchy, b: Hierarchy) -> list[Change]:
    changes: list[Change] = []
    if a.name != b.name:
        changes.append(Change("changed", "meta", "hierarchy", a.name, b.name))
    if a.version != b.version:
        changes.append(Change("changed", "meta", "version", a.version, b.version))
    if a.parent != b.parent:
        op: Op = "added" if a.parent is None else "removed" if b.parent is None else "changed"
        changes.append(Change(op, "meta", "parent", a.parent, b.parent))
    if a.instruction != b.instruction:
        changes.append(Change("changed", "meta", "instruction", a.instruction, b.instruction))
    return changes


def _item_changes(a: Item, b: Item, renames: Mapping[str, str]) -> list[Change]:
    name, kind = b.name, _kind(b)
    changes: list[Change] = []
    if a.type != b.type:
        changes.append(Change("changed", "type", name, format_type(a.type), format_type(b.type)))
    if isinstance(a, Module) and isinstance(b, Module):
        changes += _sources(a, b, renames)
        a_label, b_label = _label_key(a.label, renames), _label_key(b.label, {})
        if a_label != b_label:
            old = format_label(a.label) if a.label is not None else None
            new = format_label(b.label) if b.label is not None else None
            op: Op = "added" if old is None else "removed" if new is None else "changed"
            changes.append(Change(op, "label", name, old, new))
    if a.doc != b.doc:
        changes.append(Change("changed", kind, name, a.doc, b.doc))
    return changes


def _sources(a: Module, b: Module, renames: Mapping[str, str]) -> list[Change]:
    before = {renames.get(s.name, s.name): s for s in a.sources}
    after = {s.name: s for s in b.sources}
    changes: list[Change] = []
    for source_name, source in after.items():
        old = before.get(source_name)
        if old is None:
            changes.append(Change("added", "source", b.name, new=spell_source(source)))
        elif old.focus != source.focus:
            changes.append(
                Change("changed", "source", b.name, spell_source(old), spell_source(source))
            )
    for source_name, source in before.items():
        if source_name not in after:
            changes.append(Change("removed", "source", b.name, old=spell_source(source)))
    return changes


def _output(a: Hierarchy, b: Hierarchy, renames: Mapping[str, str]) -> list[Change]:
    before = renames.get(a.output, a.output) if a.output is not None else None
    if before == b.output:
        return []
    if a.output is None:
        return [Change("added", "output", b.output or "", None, b.output)]
    if b.output is None:
        return [Change("removed", "output", a.output, a.output, None)]
    return [Change("changed", "output", b.output, a.output, b.output)]


def _rule_target(rule: ReuseRule, renames: Mapping[str, str]) -> str:
    return renames.get(rule.target, rule.target)


def _reuse(a: Hierarchy, b: Hierarchy, renames: Mapping[str, str]) -> list[Change]:
    changes: list[Change] = []
    a_parent = a.reuse.parent if a.reuse else None
    b_parent = b.reuse.parent if b.reuse else None
    if a_parent != b_parent:
        op: Op = "added" if a_parent is None else "removed" if b_parent is None else "changed"
        changes.append(Change(op, "reuse", REUSE_FROM, a_parent, b_parent))
    # Rules are keyed by the child's name they initialise; `X freeze` and
    # `X -> Y freeze` mean the same once X was renamed Y.
    before = {_rule_target(r, renames): r for r in (a.reuse.rules if a.reuse else ())}
    after = {r.target: r for r in (b.reuse.rules if b.reuse else ())}
    for target, rule in after.items():
        old = before.get(target)
        if old is None:
            changes.append(Change("added", "reuse", target, new=spell_rule(rule)))
        elif (old.old, old.mode) != (rule.old, rule.mode):
            changes.append(Change("changed", "reuse", target, spell_rule(old), spell_rule(rule)))
    for target, rule in before.items():
        if target not in after:
            changes.append(Change("removed", "reuse", rule.target, old=spell_rule(rule)))
    return changes


# --- presentation ---------------------------------------------------------------

_SYMBOL: dict[Op, str] = {"added": "+", "removed": "-", "changed": "~", "renamed": ">"}
_COLOR: dict[Op, str] = {"added": "32", "removed": "31", "changed": "33", "renamed": "36"}


def _value(value: Value) -> str:
    if value is None:
        return "(none)"
    return str(value)


def _doc(value: Value) -> str:
    return quote(value) if isinstance(value, str) else "(none)"


def describe(change: Change) -> str:
    """One readable line for a change, without its symbol."""
    op, what, name, old, new = change.op, change.what, change.name, change.old, change.new
    if what in ("input", "module"):
        if op == "renamed":
            return f"{what} {old} renamed to {new}"
        if op == "changed":
            return f"{what} {name}: doc {_doc(old)} -> {_doc(new)}"
        return f"{what} {name} : {_value(new if op == 'added' else old)}"
    if what == "meta":
        if name == "instruction":
            return f"instruction {_doc(old)} -> {_doc(new)}"
        if op == "added":
            return f"{name} {new}"
        if op == "removed":
            return f"{name} {old}"
        return f"{name} {old} -> {new}"
    if what == "output":
        return f"output {_value(old)} -> {_value(new)}"
    if what == "reuse":
        if name == REUSE_FROM:
            if op == "changed":
                return f"reuse from {old} -> {new}"
            return f"reuse from {new if op == 'added' else old}"
        if op == "changed":
            return f"reuse rule for {name}: {old}  (now: {new})"
        return f"reuse rule {_value(new if op == 'added' else old)}"
    # type, source, label of the module or input `name`
    if op == "added":
        return f"{name}: {what} {new}"
    if op == "removed":
        return f"{name}: {what} {old}"
    return f"{name}: {what} {old} -> {new}"


def short(change: Change) -> str:
    """A compact form for one-line summaries (`automa log`)."""
    op, what, name = change.op, change.what, change.name
    symbol = _SYMBOL[op]
    if what in ("input", "module"):
        if op == "renamed":
            return f"{change.old} -> {change.new}"
        if op == "changed":
            return f"~{name} doc"
        return f"{symbol}{what} {name}"
    if what == "meta":
        if name == "instruction":
            return "~instruction"
        if op == "changed":
            return f"{name} {change.old} -> {change.new}"
        return f"{symbol}{name} {change.new if op == 'added' else change.old}"
    if what == "output":
        return f"output {_value(change.old)} -> {_value(change.new)}"
    if what == "reuse":
        if name == REUSE_FROM:
            return f"reuse from {_value(change.old)} -> {_value(change.new)}"
        return f"{symbol}reuse {name}"
    if what == "source":
        value = change.new if op != "removed" else change.old
        return f"~{name} {symbol}source {value}" if op != "changed" else f"~{name} source {value}"
    return f"~{name} {what}"


def one_line(changes: Iterable[Change]) -> str:
    """All changes in one line, or `no change in meaning`."""
    parts = [short(change) for change in changes]
    return ", ".join(parts) if parts else "no change in meaning"


def counts(changes: Iterable[Change]) -> str:
    """`5 changes: 2 added, 1 removed, 1 changed, 1 renamed`."""
    changes = list(changes)
    if not changes:
        return "no change in meaning"
    tally = {op: sum(1 for c in changes if c.op == op) for op in OPS}
    detail = ", ".join(f"{n} {op}" for op, n in tally.items() if n)
    return f"{len(changes)} change{'s' * (len(changes) != 1)}: {detail}"


def render(
    changes: list[Change],
    a_label: str | None = None,
    b_label: str | None = None,
    color: bool = False,
) -> str:
    """The readable summary of `automa diff`: a header, a line per change, the counts."""

    def paint(text: str, code: str) -> str:
        return f"\x1b[{code}m{text}\x1b[0m" if color else text

    lines: list[str] = []
    if a_label is not None and b_label is not None:
        lines.append(paint(f"--- {a_label}", "1"))
        lines.append(paint(f"+++ {b_label}", "1"))
    for change in changes:
        lines.append(paint(f"{_SYMBOL[change.op]} {describe(change)}", _COLOR[change.op]))
    lines.append(counts(changes))
    return "\n".join(lines) + "\n"


def listing(hierarchy: Hierarchy) -> str:
    """The meaning of a hierarchy as sorted lines, one fact each (for line-based diffs)."""
    h = hierarchy
    lines = [f"hierarchy {h.name}", f"version {h.version}"]
    if h.parent is not None:
        lines.append(f"parent {h.parent}")
    lines.append(f"instruction {quote(h.instruction)}")
    items: list[Item] = [*sorted(h.inputs, key=lambda i: i.name)]
    items += sorted(h.modules, key=lambda i: i.name)
    for item in items:
        kind = _kind(item)
        if isinstance(item, Module):
            # Sources are a set: list them sorted so their order is no difference.
            item = item.model_copy(
                update={"sources": tuple(sorted(item.sources, key=lambda s: s.name))}
            )
        lines.append(f"{kind} {item.name} : {spell_item(item)}")
        if item.doc is not None:
            lines.append(f"{kind} {item.name} doc {quote(item.doc)}")
    if h.output is not None:
        lines.append(f"output {h.output}")
    if h.reuse is not None:
        lines.append(f"reuse from {h.reuse.parent}")
        for rule in sorted(h.reuse.rules, key=lambda r: r.target):
            lines.append(f"reuse {spell_rule(rule)}")
    return "\n".join(lines) + "\n"
