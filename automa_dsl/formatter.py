"""Typed hierarchy (+ comments) -> canonical `.hier` text.

The canonical layout: two-space indent; items in the order version, parent,
instruction, inputs, modules, output, reuse (inputs and modules keep their
relative order); aligned columns inside the input, module and reuse-rule
blocks; one space after commas. Comments travel with the item they precede or
end the line of.
"""

from __future__ import annotations

import bisect
import re
from collections.abc import Sequence
from dataclasses import dataclass, field

from automa_dsl.builder import SourceMap
from automa_dsl.diagnostics import HierError
from automa_dsl.model import (
    ActionLabel,
    ActionType,
    AskLabel,
    CategoryType,
    DetectLabel,
    FieldLabel,
    Hierarchy,
    ImageType,
    InputType,
    Label,
    LatentType,
    ModuleType,
    Point2dType,
    SlotLabel,
    TextType,
    VectorType,
)
from automa_dsl.syntax import Comment

INDENT = "  "
_BARE_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


def quote(text: str) -> str:
    """A string literal for `text`."""
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def format_type(value: InputType | ModuleType) -> str:
    """The canonical spelling of an input or module type."""
    if isinstance(value, TextType):
        return f"text(tokens={value.tokens})"
    if isinstance(value, ImageType):
        if value.height == value.width:
            return f"image({value.height}, patch={value.patch})"
        return f"image({value.height}, {value.width}, patch={value.patch})"
    if isinstance(value, VectorType):
        return f"vector({value.size})"
    if isinstance(value, CategoryType):
        return f"category({', '.join(value.classes)})"
    if isinstance(value, Point2dType):
        return "point2d"
    if isinstance(value, ActionType):
        if value.horizon != 1:
            return f"action({value.size}, horizon={value.horizon})"
        return f"action({value.size})"
    if isinstance(value, LatentType):
        return "latent"
    raise TypeError(f"not a type: {value!r}")  # pragma: no cover


def format_label(label: Label) -> str:
    """The canonical spelling of a label, without the `~`."""
    if isinstance(label, SlotLabel):
        return f"slot({label.slot})"
    if isinstance(label, AskLabel):
        return f"ask({quote(label.question)})"
    if isinstance(label, DetectLabel):
        return f"detect({label.module})"
    if isinstance(label, FieldLabel):
        key = label.key if _BARE_KEY.match(label.key) else quote(label.key)
        return f"field({key})"
    if isinstance(label, ActionLabel):
        return "action"
    raise TypeError(f"not a label: {label!r}")  # pragma: no cover


# --- comment attachment -------------------------------------------------------


@dataclass
class _Anchor:
    """A place in the output that comments attach to, with its lines in the source."""

    key: str
    start_line: int
    end_line: int
    leading: list[str] = field(default_factory=list)
    trailing: list[str] = field(default_factory=list)


@dataclass
class _Attached:
    anchors: dict[str, _Anchor]
    footer: list[str]

    def leading(self, key: str) -> list[str]:
        anchor = self.anchors.get(key)
        return anchor.leading if anchor else []

    def trailing(self, key: str) -> str | None:
        anchor = self.anchors.get(key)
        if not anchor or not anchor.trailing:
            return None
        return "  ".join(anchor.trailing)


def _anchors(hierarchy: Hierarchy, source_map: SourceMap, end_line: int | None) -> list[_Anchor]:
    anchors: list[_Anchor] = []

    def add(key: str, *path: object, end_path: tuple[object, ...] | None = None) -> None:
        span = source_map.spans.get(path)
        if span is None:
            return
        end = span.end_line
        if end_path is not None:
            end_span = source_map.spans.get(end_path)
            end = end_span.end_line if end_span else end
        anchors.append(_Anchor(key, span.line, end))

    name_span = source_map.spans.get(("name",))
    if name_span is not None:
        anchors.append(_Anchor("open", name_span.line, name_span.line))
    for keyword in ("version", "parent", "instruction", "output"):
        add(keyword, keyword)
    for index, item in enumerate(hierarchy.inputs):
        add(f"input {index}", "input", index, end_path=("input", index, "type"))
        if item.doc is not None:
            add(f"input {index} doc", "input", index, "doc")
    for index, module in enumerate(hierarchy.modules):
        base = ("module", index)
        main_end = next(
            (
                path
                for path in ((*base, "label"), (*base, "sources"), (*base, "type"))
                if path in source_map.spans
            ),
            None,
        )
        add(f"module {index}", *base, end_path=main_end)
        if module.doc is not None:
            add(f"module {index} doc", *base, "doc")
    reuse_span = source_map.spans.get(("reuse",))
    if reuse_span is not None:
        anchors.append(_Anchor("reuse", reuse_span.line, reuse_span.line))
        for position in range(len(hierarchy.reuse.rules) if hierarchy.reuse else 0):
            add(f"rule {position}", "rule", position)
        anchors.append(_Anchor("reuse close", reuse_span.end_line, reuse_span.end_line))
    if end_line is not None:
        anchors.append(_Anchor("close", end_line, end_line))
    return anchors


class _AnchorIndex:
    """Anchors in source order, searchable by line in logarithmic time."""

    def __init__(self, anchors: list[_Anchor]) -> None:
        self.ordered = sorted(anchors, key=lambda a: (a.start_line, a.end_line))
        self.starts = [a.start_line for a in self.ordered]
        self.ending: dict[int, _Anchor] = {}
        for anchor in self.ordered:
            self.ending[anchor.end_line] = anchor  # the last in source order wins
        self.reach: list[int] = []  # the furthest end line of any anchor up to each index
        for anchor in self.ordered:
            self.reach.append(max(anchor.end_line, self.reach[-1] if self.reach else 0))

    def containing(self, line: int) -> _Anchor | None:
        """The last anchor (in source order) whose lines include `line`."""
        index = bisect.bisect_right(self.starts, line) - 1
        while index >= 0 and self.reach[index] >= line:
            if self.ordered[index].end_line >= line:
                return self.ordered[index]
            index -= 1
        return None

    def following(self, line: int) -> _Anchor | None:
        """The first anchor that starts after `line`, else the first that starts on it."""
        index = bisect.bisect_right(self.starts, line)
        if index < len(self.ordered):
            return self.ordered[index]
        index = bisect.bisect_left(self.starts, line)
        return self.ordered[index] if index < len(self.ordered) else None


def _attach(
    hierarchy: Hierarchy, comments: Sequence[Comment], source_map: SourceMap, end_line: int | None
) -> _Attached:
    anchors = _anchors(hierarchy, source_map, end_line)
    index = _AnchorIndex(anchors)
    opening = anchors[0] if anchors and anchors[0].key == "open" else None
    footer: list[str] = []
    last_header_line = 0
    last_footer_line = end_line or 0
    for comment in sorted(comments, key=lambda c: (c.line, c.column)):
        text = comment.text.rstrip()
        # Above and below the block a blank line between comments is kept, as one: it
        # separates a file's history from its description.
        if opening is not None and comment.line < opening.start_line:
            if last_header_line and comment.line > last_header_line + 1:
                opening.leading.append("")
            opening.leading.append(text)
            last_header_line = comment.line
            continue
        if end_line is not None and comment.line > end_line:
            if comment.line > last_footer_line + 1:
                footer.append("")
            footer.append(text)
            last_footer_line = comment.line
            continue
        ending = index.ending.get(comment.line)
        if not comment.own_line and ending is not None:
            ending.trailing.append(text)
            continue
        # A comment inside an item that spans lines goes above the item, which fmt writes
        # on one line; so it stays between the comments before and after it.
        containing = index.containing(comment.line)
        if containing is not None:
            containing.leading.append(text)
            continue
        following = index.following(comment.line)
        if following is None:
            footer.append(text)
        else:
            following.leading.append(text)
    if opening is not None and last_header_line and opening.start_line > last_header_line + 1:
        opening.leading.append("")
    return _Attached({a.key: a for a in anchors}, footer)


# --- layout --------------------------------------------------------------------


@dataclass
class _Row:
    cells: list[str]
    leading: list[str] = field(default_factory=list)
    trailing: str | None = None
    doc: str | None = None
    doc_leading: list[str] = field(default_factory=list)
    doc_trailing: str | None = None


def _layout_block(rows: list[_Row], indent: str, align: bool = True) -> list[str]:
    """Lay out rows with padded columns and aligned trailing comments."""
    columns = max((len(r.cells) for r in rows), default=0)
    widths = [0] * columns
    if align:
        for row in rows:
            last = max((i for i, c in enumerate(row.cells) if c), default=-1)
            for i, cell in enumerate(row.cells[:last]):
                widths[i] = max(widths[i], len(cell))
    texts: list[str] = []
    for row in rows:
        last = max((i for i, c in enumerate(row.cells) if c), default=-1)
        parts = [
            cell.ljust(widths[i]) if i < last else cell
            for i, cell in enumerate(row.cells[: last + 1])
        ]
        texts.append(indent + " ".join(parts).rstrip())
    comment_column = (
        max((len(t) for t, r in zip(texts, rows, strict=True) if r.trailing), default=0) + 2
    )
    lines: list[str] = []
    for text, row in zip(texts, rows, strict=True):
        lines.extend(indent + c for c in row.leading)
        lines.append(text.ljust(comment_column) + row.trailing if row.trailing else text)
        if row.doc is not None:
            doc_indent = indent + INDENT
            lines.extend(doc_indent + c for c in row.doc_leading)
            doc_text = doc_indent + row.doc
            lines.append(f"{doc_text}  {row.doc_trailing}" if row.doc_trailing else doc_text)
    return lines


def format_hierarchy(
    hierarchy: Hierarchy,
    comments: Sequence[Comment] | None = None,
    source_map: SourceMap | None = None,
    end_line: int | None = None,
) -> str:
    """The canonical text of a hierarchy; with comments and a source map, keep the comments."""
    attached = _attach(hierarchy, comments or (), source_map or SourceMap(), end_line)
    h = hierarchy
    lines: list[str] = []
    lines.extend(attached.leading("open"))
    open_line = f"hierarchy {h.name} {{"
    trailing = attached.trailing("open")
    lines.append(f"{open_line}  {trailing}" if trailing else open_line)

    groups: list[list[str]] = []
    meta: list[_Row] = [
        _Row([f"version {h.version}"], attached.leading("version"), attached.trailing("version"))
    ]
    if h.parent is not None:
        meta.append(
            _Row([f"parent {h.parent}"], attached.leading("parent"), attached.trailing("parent"))
        )
    meta.append(
        _Row(
            [f"instruction {quote(h.instruction)}"],
            attached.leading("instruction"),
            attached.trailing("instruction"),
        )
    )
    groups.append(_layout_block(meta, INDENT, align=False))

    if h.inputs:
        rows = []
        for index, item in enumerate(h.inputs):
            key = f"input {index}"
            rows.append(
                _Row(
                    [f"input {item.name}", f": {format_type(item.type)}"],
                    attached.leading(key),
                    attached.trailing(key),
                    quote(item.doc) if item.doc is not None else None,
                    attached.leading(f"{key} doc"),
                    attached.trailing(f"{key} doc"),
                )
            )
        groups.append(_layout_block(rows, INDENT))

    if h.modules:
        rows = []
        for index, module in enumerate(h.modules):
            key = f"module {index}"
            sources = ", ".join(
                s.name + ("@label" if s.focus == "label" else "") for s in module.sources
            )
            rows.append(
                _Row(
                    [
                        f"module {module.name}",
                        f": {format_type(module.type)}",
                        f"<- {sources}" if module.sources else "",
                        f"~ {format_label(module.label)}" if module.label is not None else "",
                    ],
                    attached.leading(key),
                    attached.trailing(key),
                    quote(module.doc) if module.doc is not None else None,
                    attached.leading(f"{key} doc"),
                    attached.trailing(f"{key} doc"),
                )
            )
        groups.append(_layout_block(rows, INDENT))

    if h.output is not None:
        groups.append(
            _layout_block(
                [
                    _Row(
                        [f"output {h.output}"],
                        attached.leading("output"),
                        attached.trailing("output"),
                    )
                ],
                INDENT,
            )
        )

    if h.reuse is not None:
        block = [INDENT + c for c in attached.leading("reuse")]
        head = f"{INDENT}reuse from {h.reuse.parent} {{"
        trailing = attached.trailing("reuse")
        block.append(f"{head}  {trailing}" if trailing else head)
        rules = [
            _Row(
                [rule.old, f"-> {rule.new}" if rule.new is not None else "", rule.mode],
                attached.leading(f"rule {position}"),
                attached.trailing(f"rule {position}"),
            )
            for position, rule in enumerate(h.reuse.rules)
        ]
        block.extend(_layout_block(rules, INDENT * 2))
        block.extend(INDENT * 2 + c for c in attached.leading("reuse close"))
        trailing = attached.trailing("reuse close")
        block.append(f"{INDENT}}}  {trailing}" if trailing else f"{INDENT}}}")
        groups.append(block)

    for index, group in enumerate(groups):
        if index:
            lines.append("")
        lines.extend(group)
    lines.extend(INDENT + c for c in attached.leading("close"))
    trailing = attached.trailing("close")
    lines.append(f"}}  {trailing}" if trailing else "}")
    lines.extend(attached.footer)
    return "\n".join(lines) + "\n"


def format_text(text: str, file: str | None = None) -> str:
    """Format `.hier` text, keeping every comment; raise HierError if it does not parse."""
    from automa_dsl.loader import analyse_text, paused_gc

    analysis = analyse_text(text, file)
    syntax_errors = [d for d in analysis.diagnostics if d.code in ("E000", "E001")]
    if analysis.hierarchy is None or analysis.document is None or syntax_errors:
        raise HierError(syntax_errors or analysis.errors, text)
    with paused_gc():
        return format_hierarchy(
            analysis.hierarchy, analysis.comments, analysis.source_map, analysis.document.end_line
        )
