"""Three-way merge of hierarchies by meaning: what `automa merge` (git's merge driver) does.

Every item of the three versions gets an identity: its name in the common base,
read through the renames each side made, or its own name when a side added it.
Fields (name, type, sources, label, doc, and every meta item and reuse rule)
merge one by one: a field that one side changed takes that side's value, a field
both sides changed the same way takes it once, and a field both changed in
different ways is a conflict. Sources merge as a set, so two branches that give
one module different new sources both land.

A merge that is clean by meaning still prefers git's own text merge when that
is clean and means the same, because it keeps every comment and the layout of
both sides. Otherwise the result is the canonical text, keeping the comments of
ours and those of the items only theirs has. A conflict is written as the
canonical text with git's conflict markers around the lines where the two
possible results differ.
"""

from __future__ import annotations

import difflib
import os
import subprocess
import tempfile
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any, Generic, Literal, TypeVar

from automa_dsl.builder import SourceMap
from automa_dsl.checker import check
from automa_dsl.diagnostics import Span
from automa_dsl.formatter import format_hierarchy, format_type
from automa_dsl.loader import Analysis, analyse_text
from automa_dsl.model import (
    DetectLabel,
    Hierarchy,
    ImageType,
    Input,
    InputType,
    Label,
    Module,
    ModuleType,
    Reuse,
    ReuseMode,
    ReuseRule,
    Source,
    TextType,
    VectorType,
)
from automa_dsl.semantic_diff import diff, find_renames, items_of
from automa_dsl.syntax import Comment

Identity = tuple[str, str]  # ("base", name in the base) or ("new", name where it was added)
RuleKey = Identity | Literal["*"]
DetectRef = tuple[Literal["detect"], Identity]
Side = Literal["ours", "theirs"]
SIDES: tuple[Side, Side] = ("ours", "theirs")
MARKER_SIZE = 7
META = ("name", "version", "parent", "instruction", "output", "reuse")

T = TypeVar("T")


class _Absent:
    """An item, field or rule that a version does not have."""

    def __repr__(self) -> str:
        return "ABSENT"


ABSENT = _Absent()


@dataclass(frozen=True)
class ItemView:
    """An input or module with its references as identities, so versions compare."""

    name: str
    kind: tuple[str, InputType | ModuleType]  # ("input" | "module", its type)
    sources: tuple[tuple[Identity, str | None], ...]
    label: Label | DetectRef | None
    doc: str | None

    def source_map(self) -> dict[Identity, str | None]:
        """Sources as identity -> focus."""
        return dict(self.sources)


@dataclass(frozen=True)
class RuleView:
    """A reuse rule without its target: the parent's name and the mode."""

    old: str
    mode: ReuseMode


@dataclass
class _Version:
    """One of the three versions, seen through identities."""

    hierarchy: Hierarchy | None
    analysis: Analysis | None
    items: dict[Identity, ItemView] = field(default_factory=dict)
    positions: dict[Identity, tuple[str, int]] = field(default_factory=dict)
    rules: dict[RuleKey, RuleView] = field(default_factory=dict)
    rule_positions: dict[RuleKey, int] = field(default_factory=dict)
    output: Identity | None = None

    def get(self, key: Identity) -> ItemView | _Absent:
        """This version's item with identity `key`, or ABSENT."""
        return self.items.get(key, ABSENT)


def _version(
    hierarchy: Hierarchy | None, base: Hierarchy | None, analysis: Analysis | None
) -> _Version:
    version = _Version(hierarchy, analysis)
    if hierarchy is None:
        return version
    base_names = set(items_of(base)) if base is not None else set()
    renamed_from: dict[str, str] = {}
    if base is not None and base is not hierarchy:
        renamed_from = {new: old for old, new in find_renames(base, hierarchy).items()}

    def identity(name: str) -> Identity:
        if name in renamed_from:
            return ("base", renamed_from[name])
        return ("base", name) if name in base_names else ("new", name)

    for kind, group in (("input", hierarchy.inputs), ("module", hierarchy.modules)):
        for index, item in enumerate(group):
            assert isinstance(item, Input | Module)
            key = identity(item.name)
            if key in version.items:
                continue  # a name defined twice: the first definition counts
            version.positions[key] = (kind, index)
            label: Label | DetectRef | None = None
            sources: tuple[tuple[Identity, str | None], ...] = ()
            if isinstance(item, Module):
                label = item.label
                if isinstance(item.label, DetectLabel):
                    label = ("detect", identity(item.label.module))
                sources = tuple((identity(s.name), s.focus) for s in item.sources)
            version.items[key] = ItemView(item.name, (kind, item.type), sources, label, item.doc)
    if hierarchy.output is not None:
        version.output = identity(hierarchy.output)
    if hierarchy.reuse is not None:
        for position, rule in enumerate(hierarchy.reuse.rules):
            rule_key: RuleKey = "*" if rule.target == "*" else identity(rule.target)
            version.rules.setdefault(rule_key, RuleView(rule.old, rule.mode))
            version.rule_positions.setdefault(rule_key, position)
    return version


# --- merging values -------------------------------------------------------------


@dataclass
class _Pick(Generic[T]):
    """The merged value of one field: `ours` and `theirs` differ only in a conflict."""

    ours: T
    theirs: T
    conflict: bool = False


def _pick(base: T | _Absent, ours: T, theirs: T) -> _Pick[T]:
    if ours == theirs or theirs == base:
        return _Pick(ours, ours)
    if ours == base:
        return _Pick(theirs, theirs)
    return _Pick(ours, theirs, conflict=True)


@dataclass
class _Result:
    """Both possible merged versions (equal when the merge is clean) and why they differ."""

    items: dict[Side, dict[Identity, ItemView]]
    meta: dict[Side, dict[str, object]]
    rules: dict[Side, dict[RuleKey, RuleView]]
    order: list[Identity] = field(default_factory=list)
    rule_order: list[RuleKey] = field(default_factory=list)
    conflicts: list[str] = field(default_factory=list)

    def take(self, key: Identity, ours: _Version, theirs: _Version) -> None:
        """Let each side keep its own version of one item (a conflict a person resolves)."""
        for side, version in zip(SIDES, (ours, theirs), strict=True):
            view = version.get(key)
            if isinstance(view, ItemView):
                self.items[side][key] = view
            else:
                self.items[side].pop(key, None)


_Merged = tuple[ItemView | _Absent, ItemView | _Absent, str | None]


def _merge_item(
    base: ItemView | _Absent, ours: ItemView | _Absent, theirs: ItemView | _Absent
) -> _Merged:
    """Merged (ours-side, theirs-side) versions of one item and a conflict, if any."""
    presence = _pick(base, ours, theirs)
    if not presence.conflict:
        return presence.ours, presence.theirs, None
    if isinstance(ours, _Absent) or isinstance(theirs, _Absent):
        kept = theirs if isinstance(ours, _Absent) else ours
        assert isinstance(kept, ItemView)
        who = "ours" if isinstance(ours, _Absent) else "theirs"
        return ours, theirs, f"`{kept.name}`: {who} removed it, the other side changed it"
    old = base if isinstance(base, ItemView) else None
    name = _pick(old.name if old else ABSENT, ours.name, theirs.name)
    kind = _pick(old.kind if old else ABSENT, ours.kind, theirs.kind)
    label = _pick(old.label if old else ABSENT, ours.label, theirs.label)
    doc = _pick(old.doc if old else ABSENT, ours.doc, theirs.doc)
    base_sources = old.source_map() if old is not None else {}
    ours_sources, theirs_sources = ours.source_map(), theirs.source_map()
    merged_sources: dict[Side, list[tuple[Identity, str | None]]] = {"ours": [], "theirs": []}
    source_conflict = False
    keys = list(ours_sources) + [k for k in theirs_sources if k not in ours_sources]
    for source in keys:
        focus = _pick(
            base_sources.get(source, ABSENT),
            ours_sources.get(source, ABSENT),
            theirs_sources.get(source, ABSENT),
        )
        source_conflict |= focus.conflict
        for side, value in zip(SIDES, (focus.ours, focus.theirs), strict=True):
            if not isinstance(value, _Absent):
                merged_sources[side].append((source, value))
    if old is None and ours_sources != theirs_sources:
        # Added on both sides: differing sources are two designs, not two edits.
        source_conflict = True
        merged_sources = {"ours": list(ours.sources), "theirs": list(theirs.sources)}
    picks: dict[str, _Pick[Any]] = {"name": name, "type": kind, "label": label, "doc": doc}
    conflicted = [field for field, pick in picks.items() if pick.conflict]
    conflicted += ["sources"] * source_conflict

    def build(side: Side) -> ItemView:
        return ItemView(
            getattr(name, side),
            getattr(kind, side),
            tuple(merged_sources[side]),
            getattr(label, side),
            getattr(doc, side),
        )

    problem = None
    if conflicted:
        detail = ""
        if kind.conflict:
            detail = f" (ours {format_type(ours.kind[1])}, theirs {format_type(theirs.kind[1])})"
        added = " added by both sides," if old is None else ""
        problem = (
            f"{ours.kind[0]} `{ours.name}`:{added} {', '.join(conflicted)} "
            f"changed both ways{detail}"
        )
    return build("ours"), build("theirs"), problem


def _ordered(first: Iterable[T], second: Iterable[T]) -> list[T]:
    """The keys of `first` in order, with those only `second` has after their predecessor."""
    result = list(dict.fromkeys(first))
    seen = set(result)
    second = list(second)
    others = set(second)
    anchor = -1
    for key in second:
        if key in seen:
            anchor = result.index(key)
            continue
        # After what only `first` added there, so both sides' additions stay in one run each.
        while anchor + 1 < len(result) and result[anchor + 1] not in others:
            anchor += 1
        anchor += 1
        result.insert(anchor, key)
        seen.add(key)
    return result


def _meta_of(version: _Version) -> dict[str, object]:
    h = version.hierarchy
    if h is None:
        return dict.fromkeys(META, ABSENT)
    return {
        "name": h.name,
        "version": h.version,
        "parent": h.parent,
        "instruction": h.instruction,
        "output": version.output,
        "reuse": h.reuse.parent if h.reuse else None,
    }


def _merge(base: _Version, ours: _Version, theirs: _Version) -> _Result:
    result = _Result(
        {"ours": {}, "theirs": {}}, {"ours": {}, "theirs": {}}, {"ours": {}, "theirs": {}}
    )
    order = _ordered(ours.items, theirs.items)
    result.order = order + [k for k in base.items if k not in order]
    for key in result.order:
        merged_ours, merged_theirs, problem = _merge_item(
            base.get(key), ours.get(key), theirs.get(key)
        )
        if problem:
            result.conflicts.append(problem)
        for side, merged in zip(SIDES, (merged_ours, merged_theirs), strict=True):
            if isinstance(merged, ItemView):
                result.items[side][key] = merged

    base_meta, ours_meta, theirs_meta = _meta_of(base), _meta_of(ours), _meta_of(theirs)
    for meta_key in META:
        meta = _pick(base_meta[meta_key], ours_meta[meta_key], theirs_meta[meta_key])
        result.meta["ours"][meta_key], result.meta["theirs"][meta_key] = meta.ours, meta.theirs
        if meta.conflict:
            shown = "reuse from" if meta_key == "reuse" else meta_key
            result.conflicts.append(f"`{shown}` changed both ways")

    rule_order = _ordered(ours.rules, theirs.rules)
    result.rule_order = rule_order + [k for k in base.rules if k not in rule_order]
    for rule_key in result.rule_order:
        rule = _pick(
            base.rules.get(rule_key, ABSENT),
            ours.rules.get(rule_key, ABSENT),
            theirs.rules.get(rule_key, ABSENT),
        )
        for side, value in zip(SIDES, (rule.ours, rule.theirs), strict=True):
            if isinstance(value, RuleView):
                result.rules[side][rule_key] = value
        if rule.conflict:
            result.conflicts.append(
                f"the reuse rule for `{_rule_target(rule_key)}` changed both ways"
            )
    if any(result.meta[side]["reuse"] is None and result.rules[side] for side in SIDES):
        result.conflicts.append("one side removed the reuse block, the other changed its rules")
        result.meta["ours"]["reuse"], result.meta["theirs"]["reuse"] = (
            ours_meta["reuse"],
            theirs_meta["reuse"],
        )
        result.rules["ours"], result.rules["theirs"] = dict(ours.rules), dict(theirs.rules)
    _keep_used(result, base, ours, theirs)
    _separate_clashes(result, ours, theirs)
    return result


def _rule_target(key: RuleKey) -> str:
    return "*" if key == "*" else key[1]


def _references(result: _Result, side: Side) -> set[Identity]:
    used: set[Identity] = set()
    for view in result.items[side].values():
        used.update(source for source, _ in view.sources)
        if isinstance(view.label, tuple):
            used.add(view.label[1])
    output = result.meta[side]["output"]
    if isinstance(output, tuple):
        used.add(output)
    used.update(key for key in result.rules[side] if key != "*")
    return used


def _keep_used(result: _Result, base: _Version, ours: _Version, theirs: _Version) -> None:
    """A side's removal conflicts with the other side's new use of the item."""
    for side in SIDES:
        for key in sorted(_references(result, side) - set(result.items[side])):
            kept = next(
                (v.get(key) for v in (ours, theirs) if isinstance(v.get(key), ItemView)), None
            )
            if key not in base.items or not isinstance(kept, ItemView):
                continue
            remover = "ours" if isinstance(ours.get(key), _Absent) else "theirs"
            result.conflicts.append(f"`{kept.name}`: {remover} removed it, the other side uses it")
            result.take(key, ours, theirs)


def _separate_clashes(result: _Result, ours: _Version, theirs: _Version) -> None:
    """Two identities that end up with one name: each side keeps its own version."""
    for side in SIDES:
        names: dict[str, list[Identity]] = {}
        for key, view in result.items[side].items():
            names.setdefault(view.name, []).append(key)
        for name, keys in names.items():
            if len(keys) > 1:
                result.conflicts.append(f"`{name}` names two different items after the merge")
                for key in keys:
                    result.take(key, ours, theirs)


# --- building the result ----------------------------------------------------------


def _names(result: _Result, side: Side, versions: Iterable[_Version]) -> dict[Identity, str]:
    names: dict[Identity, str] = {}
    for version in versions:
        for key, view in version.items.items():
            names.setdefault(key, view.name)
    names.update({key: view.name for key, view in result.items[side].items()})
    return names


def _build(result: _Result, side: Side, versions: list[_Version]) -> Hierarchy:
    names = _names(result, side, versions)

    def name_of(key: Identity) -> str:
        return names.get(key, key[1])

    inputs: list[Input] = []
    modules: list[Module] = []
    for key in result.order:
        view = result.items[side].get(key)
        if view is None:
            continue
        kind, item_type = view.kind
        if kind == "input":
            assert isinstance(item_type, TextType | ImageType | VectorType)
            inputs.append(Input(name=view.name, type=item_type, doc=view.doc))
            continue
        assert not isinstance(item_type, TextType | ImageType)
        label = view.label
        if isinstance(label, tuple):
            label = DetectLabel(module=name_of(label[1]))
        sources = tuple(
            Source(name=name_of(k), focus="label" if f else None) for k, f in view.sources
        )
        modules.append(
            Module(name=view.name, type=item_type, sources=sources, label=label, doc=view.doc)
        )
    meta = result.meta[side]
    reuse = None
    if isinstance(meta["reuse"], str):
        rules = []
        for rule_key in result.rule_order:
            rule = result.rules[side].get(rule_key)
            if rule is None:
                continue
            if rule_key == "*":
                rules.append(ReuseRule(old="*", mode=rule.mode))
                continue
            target = name_of(rule_key)
            rules.append(
                ReuseRule(old=rule.old, new=None if target == rule.old else target, mode=rule.mode)
            )
        reuse = Reuse(parent=meta["reuse"], rules=tuple(rules))
    output = meta["output"]
    version = meta["version"]
    parent = meta["parent"]
    return Hierarchy(
        name=str(meta["name"]) if isinstance(meta["name"], str) else "merged",
        version=version if isinstance(version, int) else 1,
        parent=parent if isinstance(parent, str) else None,
        instruction=str(meta["instruction"]) if isinstance(meta["instruction"], str) else "",
        inputs=tuple(inputs),
        modules=tuple(modules),
        output=name_of(output) if isinstance(output, tuple) else None,
        reuse=reuse,
    )


# The merged text is laid out as if it had been written in one file: every
# item's lines, with the comments that came with them in its own version, are
# numbered one after another in the order the formatter prints them. The
# formatter then attaches each comment to the same item it had in its version.

Unit = tuple[object, ...]


def _units(analysis: Analysis) -> tuple[dict[Unit, tuple[int, int]], dict[Unit, list[Comment]]]:
    """Each printed unit's lines (first line of its comments, last line) and its comments."""
    spans = analysis.source_map.spans
    anchors: list[tuple[Unit, int, int]] = []
    for key, span in spans.items():
        if len(key) == 2 and key[0] in ("input", "module", "rule"):
            doc = spans.get((*key, "doc"))
            end = max(span.end_line, doc.end_line) if doc else span.end_line
            anchors.append((key, span.line, end))
        elif key in (("name",), ("version",), ("parent",), ("instruction",), ("output",)):
            anchors.append((key, span.line, span.end_line))
        elif key == ("reuse",):
            anchors.append((("reuse", "open"), span.line, span.line))
            anchors.append((("reuse", "close"), span.end_line, span.end_line))
    end_line = analysis.document.end_line if analysis.document else None
    last_comment = max((c.line for c in analysis.comments), default=0)
    if end_line is not None:
        anchors.append((("close",), end_line, end_line))
        anchors.append((("footer",), end_line + 1, max(end_line + 1, last_comment)))
    anchors.sort(key=lambda a: (a[1], a[2]))
    regions: dict[Unit, tuple[int, int]] = {}
    for key, start, end in anchors:
        previous = max((e for _, _, e in anchors if e < start), default=0)
        regions[key] = (min(previous + 1, start), end)
    comments: dict[Unit, list[Comment]] = {key: [] for key in regions}
    for comment in analysis.comments:
        owner = next((key for key, s, e in anchors if regions[key][0] <= comment.line <= e), None)
        if owner is not None:
            comments[owner].append(comment)
    return regions, comments


def _shift(span: Span, lines: int) -> Span:
    return Span(span.line + lines, span.column, span.end_line + lines, span.end_column)


@dataclass
class _Layout:
    comments: list[Comment] = field(default_factory=list)
    source_map: SourceMap = field(default_factory=SourceMap)
    end_line: int | None = None
    cursor: int = 1
    conflicts: list[str] = field(default_factory=list)


def _place(
    layout: _Layout,
    analysis: Analysis,
    units: tuple[dict[Unit, tuple[int, int]], dict[Unit, list[Comment]]],
    unit: Unit,
    new_prefix: Unit | None = None,
) -> int | None:
    """Number one unit's lines next in the merged text; return where its anchor line went."""
    regions, comments = units
    region = regions.get(unit)
    if region is None:
        return None
    first, end = region
    lines = layout.cursor - first
    if new_prefix is not None:
        width = len(unit)
        for key, span in analysis.source_map.spans.items():
            if key[:width] == unit:
                layout.source_map.spans[(*new_prefix, *key[width:])] = _shift(span, lines)
    for comment in comments.get(unit, []):
        layout.comments.append(
            Comment(comment.text, comment.line + lines, comment.column, comment.own_line)
        )
    layout.cursor = end + lines + 1
    anchor_line = analysis.source_map.spans.get(unit)
    return (anchor_line.line if anchor_line else end) + lines


def _layout(
    hierarchy: Hierarchy,
    result: _Result,
    side: Side,
    base: _Version,
    ours: _Version,
    theirs: _Version,
) -> _Layout:
    """Comments and spans for one merged version, the comments of each unit merged three ways."""
    assert ours.analysis is not None
    layout = _Layout()
    analyses = {id(v): v.analysis for v in (base, ours, theirs) if v.analysis is not None}
    units = {key: _units(analysis) for key, analysis in analyses.items()}

    def comments(version: _Version, unit: Unit | None) -> tuple[tuple[str, bool], ...] | None:
        found = units.get(id(version))
        if unit is None or found is None or unit not in found[0]:
            return None
        return tuple((c.text.strip(), c.own_line) for c in found[1].get(unit, []))

    def choose(
        label: str, per_version: Callable[[_Version], Unit | None]
    ) -> tuple[_Version, Unit] | None:
        # Comments merge like fields: one side's edit is taken, two different edits conflict.
        in_ours, in_theirs = per_version(ours), per_version(theirs)
        if in_ours is None or id(ours) not in units:
            return (theirs, in_theirs) if in_theirs is not None and id(theirs) in units else None
        if in_theirs is None or id(theirs) not in units:
            return ours, in_ours
        was = comments(base, per_version(base))
        mine, others = comments(ours, in_ours), comments(theirs, in_theirs)
        if mine == others or others == was:
            return ours, in_ours
        if mine == was:
            return theirs, in_theirs
        layout.conflicts.append(f"the comments of {label} changed both ways")
        return (ours, in_ours) if side == "ours" else (theirs, in_theirs)

    def place(
        label: str, per_version: Callable[[_Version], Unit | None], new_prefix: Unit | None
    ) -> int | None:
        chosen = choose(label, per_version)
        if chosen is None:
            return None
        version, unit = chosen
        analysis = analyses[id(version)]
        assert analysis is not None
        return _place(layout, analysis, units[id(version)], unit, new_prefix)

    def meta(unit: Unit) -> Callable[[_Version], Unit | None]:
        return lambda version: unit

    place("the header", meta(("name",)), ("name",))
    printed = {"version": True, "parent": hierarchy.parent is not None, "instruction": True}
    for keyword, shown in printed.items():
        if shown:
            place(f"`{keyword}`", meta((keyword,)), (keyword,))
    items = result.items[side]
    counters = {"input": 0, "module": 0}
    for kind in ("input", "module"):
        for key in result.order:
            view = items.get(key)
            if view is None or view.kind[0] != kind:
                continue
            new_key = (kind, counters[kind])
            counters[kind] += 1

            def item_unit(version: _Version, key: Identity = key) -> Unit | None:
                return version.positions.get(key)

            place(f"`{view.name}`", item_unit, new_key)
    if hierarchy.output is not None:
        place("`output`", meta(("output",)), ("output",))
    if hierarchy.reuse is not None:
        opened = place("`reuse from`", meta(("reuse", "open")), None)
        rule_keys = [k for k in result.rule_order if k in result.rules[side]]
        for index, rule_key in enumerate(rule_keys):

            def rule_unit(version: _Version, key: RuleKey = rule_key) -> Unit | None:
                position = version.rule_positions.get(key)
                return ("rule", position) if position is not None else None

            place(f"the reuse rule for `{_rule_target(rule_key)}`", rule_unit, ("rule", index))
        closed = place("the end of the reuse block", meta(("reuse", "close")), None)
        if opened is not None and closed is not None:
            # The formatter reads only the lines of the block's span.
            layout.source_map.spans[("reuse",)] = Span(opened, 1, closed, 2)
    layout.end_line = place("the end of the hierarchy", meta(("close",)), None)
    place("the footer", meta(("footer",)), None)
    return layout


def _text(hierarchy: Hierarchy, layout: _Layout) -> str:
    return format_hierarchy(hierarchy, layout.comments, layout.source_map, layout.end_line)


def with_markers(ours: str, theirs: str, marker_size: int = MARKER_SIZE) -> str:
    """One text with conflict markers around the lines where `ours` and `theirs` differ."""
    a, b = ours.splitlines(keepends=True), theirs.splitlines(keepends=True)
    # Column alignment shifts with the longest line of a block; it is no conflict.
    matcher = difflib.SequenceMatcher(
        None, [" ".join(x.split()) for x in a], [" ".join(x.split()) for x in b], autojunk=False
    )
    out: list[str] = []
    for tag, a0, a1, b0, b1 in matcher.get_opcodes():
        if tag == "equal":
            out.extend(a[a0:a1])
            continue
        out.append("<" * marker_size + " ours\n")
        out.extend(a[a0:a1])
        out.append("=" * marker_size + "\n")
        out.extend(b[b0:b1])
        out.append(">" * marker_size + " theirs\n")
    return "".join(out)


# --- the driver's entry point ---------------------------------------------------------


@dataclass
class MergeResult:
    """The merged text and the conflicts that kept it from being clean."""

    text: str
    conflicts: list[str]
    method: Literal["text", "meaning"]

    @property
    def clean(self) -> bool:
        """True when nothing is left for a person to decide."""
        return not self.conflicts


def git_merge_file(
    base: str, ours: str, theirs: str, marker_size: int = MARKER_SIZE
) -> tuple[str, bool] | None:
    """Git's line-based three-way merge: (text, clean), or None when git is missing."""
    with tempfile.TemporaryDirectory(prefix="automa-merge-") as folder:
        paths = []
        for name, text in (("ours", ours), ("base", base), ("theirs", theirs)):
            path = os.path.join(folder, name)
            with open(path, "w", encoding="utf-8") as handle:
                handle.write(text)
            paths.append(path)
        try:
            result = subprocess.run(
                [
                    "git",
                    "merge-file",
                    "-p",
                    f"--marker-size={marker_size}",
                    "-L",
                    "ours",
                    "-L",
                    "base",
                    "-L",
                    "theirs",
                    *paths,
                ],
                capture_output=True,
                timeout=60,
                check=False,
            )
        except (FileNotFoundError, subprocess.TimeoutExpired):
            return None
    if result.returncode < 0 or result.returncode > 127:
        return None
    return result.stdout.decode("utf-8", "replace"), result.returncode == 0


def _errors(hierarchy: Hierarchy) -> set[tuple[str, str]]:
    return {(d.code, d.message) for d in check(hierarchy) if d.severity == "error"}


class Unmergeable(Exception):
    """A version does not parse, so there is no meaning to merge."""


def merge_texts(base: str, ours: str, theirs: str, marker_size: int = MARKER_SIZE) -> MergeResult:
    """Merge three `.hier` texts by meaning; raise Unmergeable if ours or theirs do not parse."""
    analyses = {
        "ours": analyse_text(ours, "ours"),
        "theirs": analyse_text(theirs, "theirs"),
    }
    base_analysis = analyse_text(base, "base") if base.strip() else None
    for name, analysis in (*analyses.items(), ("base", base_analysis)):
        if analysis is not None and analysis.hierarchy is None:
            first = analysis.diagnostics[0].message if analysis.diagnostics else "it does not parse"
            raise Unmergeable(f"{name} is not a hierarchy: {first}")
    base_h = base_analysis.hierarchy if base_analysis else None
    ours_h, theirs_h = analyses["ours"].hierarchy, analyses["theirs"].hierarchy
    assert ours_h is not None and theirs_h is not None
    versions = [
        _version(base_h, base_h, base_analysis),
        _version(ours_h, base_h, analyses["ours"]),
        _version(theirs_h, base_h, analyses["theirs"]),
    ]
    base_v, ours_v, theirs_v = versions
    result = _merge(base_v, ours_v, theirs_v)
    merged = {side: _build(result, side, versions) for side in SIDES}
    if not result.conflicts:
        new_errors = _errors(merged["ours"]) - _errors(ours_h) - _errors(theirs_h)
        if new_errors:
            # Fields merged cleanly but the whole does not hold together: show
            # ours as it was against the merge, and let a person decide.
            code, message = sorted(new_errors)[0]
            result.conflicts.append(f"the merged hierarchy is invalid: {code} {message}")
            result.items["ours"] = dict(ours_v.items)
            result.meta["ours"] = _meta_of(ours_v)
            result.rules["ours"] = dict(ours_v.rules)
            merged["ours"] = _build(result, "ours", versions)
    if not result.conflicts:
        textual = git_merge_file(base, ours, theirs, marker_size)
        if textual is not None and textual[1]:
            reread = analyse_text(textual[0])
            if reread.hierarchy is not None and not diff(reread.hierarchy, merged["ours"]):
                return MergeResult(textual[0], [], "text")
    layouts = {side: _layout(merged[side], result, side, *versions) for side in SIDES}
    conflicts = list(dict.fromkeys(result.conflicts + layouts["ours"].conflicts))
    texts = {side: _text(merged[side], layouts[side]) for side in SIDES}
    if not conflicts:
        return MergeResult(texts["ours"], [], "meaning")
    return MergeResult(
        with_markers(texts["ours"], texts["theirs"], marker_size), conflicts, "meaning"
    )


__all__ = [
    "MergeResult",
    "Unmergeable",
    "git_merge_file",
    "merge_texts",
    "with_markers",
]
