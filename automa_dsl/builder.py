"""Syntax tree -> typed hierarchy, with a source map that remembers where each part was written."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from automa_dsl.diagnostics import Diagnostic, Span, did_you_mean
from automa_dsl.model import (
    ActionLabel,
    ActionType,
    AskLabel,
    CategoryType,
    DetectLabel,
    FieldLabel,
    Hierarchy,
    ImageType,
    Input,
    LatentType,
    Module,
    Point2dType,
    Reuse,
    ReuseRule,
    SlotLabel,
    Source,
    TextType,
    VectorType,
)
from automa_dsl.syntax import Document, ItemNode, LabelNode, TypeArg, TypeNode

INPUT_TYPES = ("text", "image", "vector")
MODULE_TYPES = ("category", "point2d", "vector", "action", "latent")
LABEL_KINDS = ("slot", "ask", "detect", "field", "action")
SINGLE_ITEMS = ("version", "parent", "instruction", "output", "reuse")

SourceKey = tuple[object, ...]


@dataclass
class SourceMap:
    """Spans of a hierarchy's parts, keyed like ("module", 2, "source", 1)."""

    spans: dict[SourceKey, Span] = field(default_factory=dict)

    def get(self, *key: object) -> Span | None:
        """The span at `key`, falling back to the nearest enclosing part."""
        while key:
            span = self.spans.get(key)
            if span is not None:
                return span
            key = key[:-1]
        return None

    def set(self, span: Span, *key: object) -> None:
        """Remember where `key` was written."""
        self.spans[key] = span


@dataclass
class Built:
    """A typed hierarchy (None when the tree could not be typed), its map and problems."""

    hierarchy: Hierarchy | None
    source_map: SourceMap
    diagnostics: list[Diagnostic]


class _Builder:
    def __init__(self) -> None:
        self.source_map = SourceMap()
        self.problems: list[Diagnostic] = []

    def error(self, message: str, span: Span | None, hint: str | None = None) -> None:
        self.problems.append(Diagnostic("E001", message, span, hint=hint))

    # --- types ---------------------------------------------------------------

    def _positional_ints(self, node: TypeNode, expected: str) -> list[int] | None:
        args = node.args or ()
        values: list[int] = []
        for arg in args:
            if arg.key is not None or not isinstance(arg.value, int):
                self.error(f"`{node.name.value}` takes {expected}", arg.span)
                return None
            values.append(arg.value)
        return values

    def _keywords(
        self, node: TypeNode, allowed: tuple[str, ...]
    ) -> tuple[list[TypeArg], dict[str, int]] | None:
        positional: list[TypeArg] = []
        keywords: dict[str, int] = {}
        for arg in node.args or ():
            if arg.key is None:
                if keywords:
                    self.error("a positional argument after a keyword argument", arg.span)
                    return None
                positional.append(arg)
                continue
            key = arg.key.value
            if key not in allowed:
                hint = did_you_mean(key, list(allowed))
                options = ", ".join(f"`{a}=`" for a in allowed) or "none"
                self.error(
                    f"`{node.name.value}` has no argument `{key}` (it takes {options})",
                    arg.key.span,
                    hint,
                )
                return None
            if key in keywords:
                self.error(f"`{key}=` is given twice", arg.key.span)
                return None
            keywords[key] = int(arg.value)
        return positional, keywords

    def _int_positionals(self, node: TypeNode, args: list[TypeArg], what: str) -> list[int] | None:
        values = []
        for arg in args:
            if not isinstance(arg.value, int):
                self.error(f"`{node.name.value}` takes {what}, not `{arg.value}`", arg.span)
                return None
            values.append(arg.value)
        return values

    def input_type(self, node: TypeNode) -> TextType | ImageType | VectorType | None:
        name = node.name.value
        if name == "text":
            parsed = self._keywords(node, ("tokens",))
            if parsed is None:
                return None
            positional, keywords = parsed
            if positional or "tokens" not in keywords:
                self.error("write a text input as `text(tokens=N)`", node.span)
                return None
            return TextType(tokens=keywords["tokens"])
        if name == "image":
            parsed = self._keywords(node, ("patch",))
            if parsed is None:
                return None
            positional, keywords = parsed
            sizes = self._int_positionals(node, positional, "sizes in pixels")
            if sizes is None:
                return None
            if len(sizes) not in (1, 2) or "patch" not in keywords:
                self.error(
                    "write an image input as `image(S, patch=P)` or `image(H, W, patch=P)`",
                    node.span,
                )
                return None
            height, width = (sizes[0], sizes[0]) if len(sizes) == 1 else (sizes[0], sizes[1])
            return ImageType(height=height, width=width, patch=keywords["patch"])
        if name == "vector":
            values = self._exactly_one_int(node, "write a vector as `vector(N)`")
            return None if values is None else VectorType(size=values)
        if name in MODULE_TYPES:
            self.error(
                f"`{name}` is a module type, not an input type",
                node.name.span,
                hint="inputs are `text(tokens=N)`, `image(S, patch=P)` or `vector(N)`",
            )
            return None
        self.error(
            f"unknown input type `{name}`",
            node.name.span,
            did_you_mean(name, list(INPUT_TYPES)) or "use `text`, `image` or `vector`",
        )
        return None

    def _exactly_one_int(self, node: TypeNode, usage: str) -> int | None:
        if node.args is None or len(node.args) != 1:
            self.error(usage, node.span)
            return None
        values = self._positional_ints(node, "one number")
        return None if values is None else values[0]

    def module_type(
        self, node: TypeNode
    ) -> CategoryType | Point2dType | VectorType | ActionType | LatentType | None:
        name = node.name.value
        if name == "category":
            classes = []
            for arg in node.args or ():
                if arg.key is not None or not isinstance(arg.value, str):
                    self.error("category classes are names, e.g. `category(red, green)`", arg.span)
                    return None
                classes.append(arg.value)
            return CategoryType(classes=tuple(classes))
        if name in ("point2d", "latent"):
            if node.args is not None:
                self.error(f"`{name}` takes no arguments", node.span, hint=f"write `{name}`")
                return None
            return Point2dType() if name == "point2d" else LatentType()
        if name == "vector":
            values = self._exactly_one_int(node, "write a vector as `vector(N)`")
            return None if values is None else VectorType(size=values)
        if name == "action":
            parsed = self._keywords(node, ("horizon",))
            if parsed is None:
                return None
            positional, keywords = parsed
            sizes = self._int_positionals(node, positional, "a width")
            if sizes is None or len(sizes) != 1:
                self.error("write an action as `action(N)` or `action(N, horizon=H)`", node.span)
                return None
            return ActionType(size=sizes[0], horizon=keywords.get("horizon", 1))
        if name in INPUT_TYPES:
            self.error(
                f"`{name}` is an input type, not a module type",
                node.name.span,
                hint="modules are `category(...)`, `point2d`, `vector(N)`, `action(N)` or `latent`",
            )
            return None
        self.error(
            f"unknown module type `{name}`",
            node.name.span,
            did_you_mean(name, list(MODULE_TYPES))
            or "use `category(...)`, `point2d`, `vector(N)`, `action(N)` or `latent`",
        )
        return None

    # --- labels --------------------------------------------------------------

    def label(self, node: LabelNode):  # noqa: ANN201 - a union of the label models
        kind = node.kind.value
        argument = node.argument
        if kind not in LABEL_KINDS:
            self.error(
                f"unknown label kind `{kind}`",
                node.kind.span,
                did_you_mean(kind, list(LABEL_KINDS))
                or 'use `slot(x)`, `ask("...")`, `detect(M)`, `field(KEY)` or `action`',
            )
            return None
        if kind == "action":
            if argument is not None:
                self.error("`action` takes no argument", argument.span, hint="write `~ action`")
                return None
            return ActionLabel()
        usage = {
            "slot": "`slot(NAME)`",
            "ask": '`ask("question")`',
            "detect": "`detect(MODULE)`",
            "field": "`field(KEY)`",
        }[kind]
        if argument is None:
            self.error(f"`{kind}` needs an argument: write {usage}", node.span)
            return None
        if kind == "ask":
            if not node.argument_is_string:
                self.error(f"write {usage}, with the question in quotes", argument.span)
                return None
            return AskLabel(question=argument.value)
        if kind == "field":
            return FieldLabel(key=argument.value)
        if node.argument_is_string:
            self.error(f"write {usage}, with a name, not a string", argument.span)
            return None
        if kind == "slot":
            return SlotLabel(slot=argument.value)
        return DetectLabel(module=argument.value)

    # --- items ---------------------------------------------------------------

    def build(self, document: Document) -> Hierarchy | None:
        seen: dict[str, ItemNode] = {}
        inputs: list[Input] = []
        modules: list[Module] = []
        values: dict[str, object] = {}
        ok = True
        self.source_map.set(document.name.span, "name")
        self.source_map.set(document.span, "hierarchy")

        def single(item: ItemNode) -> bool:
            keyword = item.keyword.value
            if keyword in seen:
                first = seen[keyword].keyword.span
                self.error(
                    f"`{keyword}` is given twice",
                    item.keyword.span,
                    hint=f"the first is on line {first.line}; keep one",
                )
                return False
            seen[keyword] = item
            self.source_map.set(item.span, keyword)
            if item.name is not None:
                self.source_map.set(item.name.span, keyword, "name")
            return True

        for item in document.items:
            keyword = item.keyword.value
            if keyword in SINGLE_ITEMS and not single(item):
                ok = False
                continue
            if keyword == "version":
                values["version"] = item.number
            elif keyword == "parent":
                values["parent"] = item.name.value if item.name else None
            elif keyword == "instruction":
                values["instruction"] = item.text.value if item.text else ""
            elif keyword == "output":
                values["output"] = item.name.value if item.name else None
            elif keyword == "reuse":
                values["reuse"] = self.reuse(item)
            elif keyword == "input":
                built = self.input(item, len(inputs))
                ok = ok and built is not None
                if built is not None:
                    inputs.append(built)
            elif keyword == "module":
                module = self.module(item, len(modules))
                ok = ok and module is not None
                if module is not None:
                    modules.append(module)
        if "instruction" not in values:
            self.error(
                "the hierarchy has no `instruction`",
                document.name.span,
                hint='add `instruction "..."`, the language pattern with `{slot}` names',
            )
            ok = False
        if not ok:
            return None
        return Hierarchy(
            name=document.name.value,
            version=int(values.get("version", 1)),  # type: ignore[call-overload]
            parent=values.get("parent"),  # type: ignore[arg-type]
            instruction=str(values["instruction"]),
            inputs=tuple(inputs),
            modules=tuple(modules),
            output=values.get("output"),  # type: ignore[arg-type]
            reuse=values.get("reuse"),  # type: ignore[arg-type]
        )

    def input(self, item: ItemNode, index: int) -> Input | None:
        assert item.name is not None and item.type is not None
        self.source_map.set(item.span, "input", index)
        self.source_map.set(item.name.span, "input", index, "name")
        self.source_map.set(item.type.span, "input", index, "type")
        if item.doc is not None:
            self.source_map.set(item.doc.span, "input", index, "doc")
        input_type = self.input_type(item.type)
        if input_type is None:
            return None
        doc = item.doc.value if item.doc else None
        return Input(name=item.name.value, type=input_type, doc=doc)

    def module(self, item: ItemNode, index: int) -> Module | None:
        assert item.name is not None and item.type is not None
        key = ("module", index)
        self.source_map.set(item.span, *key)
        self.source_map.set(item.name.span, *key, "name")
        self.source_map.set(item.type.span, *key, "type")
        if item.doc is not None:
            self.source_map.set(item.doc.span, *key, "doc")
        module_type = self.module_type(item.type)
        sources: list[Source] = []
        for position, source in enumerate(item.sources or ()):
            self.source_map.set(source.name.span, *key, "source", position)
            focus: Literal["label"] | None = None
            if source.focus is not None:
                self.source_map.set(source.focus.span, *key, "focus", position)
                if source.focus.value != "label":
                    self.error(
                        f"unknown focus `@{source.focus.value}`",
                        source.focus.span,
                        hint="the only focus is `@label`",
                    )
                    return None
                focus = "label"
            sources.append(Source(name=source.name.value, focus=focus))
        if item.sources_span is not None:
            self.source_map.set(item.sources_span, *key, "sources")
        label = None
        if item.label is not None:
            self.source_map.set(item.label.span, *key, "label")
            if item.label.argument is not None:
                self.source_map.set(item.label.argument.span, *key, "label", "argument")
            label = self.label(item.label)
            if label is None:
                return None
        if module_type is None:
            return None
        doc = item.doc.value if item.doc else None
        return Module(
            name=item.name.value, type=module_type, sources=tuple(sources), label=label, doc=doc
        )

    def reuse(self, item: ItemNode) -> Reuse:
        assert item.name is not None
        rules = []
        for position, rule in enumerate(item.rules):
            self.source_map.set(rule.span, "rule", position)
            if rule.old is not None:
                self.source_map.set(rule.old.span, "rule", position, "old")
            if rule.new is not None:
                self.source_map.set(rule.new.span, "rule", position, "new")
            old = rule.old.value if rule.old is not None else "*"
            new = rule.new.value if rule.new is not None else None
            rules.append(ReuseRule(old=old, new=new, mode=rule.mode.value))  # type: ignore[arg-type]
        return Reuse(parent=item.name.value, rules=tuple(rules))


def build(document: Document) -> Built:
    """Type a syntax tree; report what cannot be typed as E001 diagnostics."""
    builder = _Builder()
    hierarchy = builder.build(document)
    return Built(hierarchy, builder.source_map, builder.problems)
