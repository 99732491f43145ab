"""Hypothesis strategies: random valid hierarchies, and random layouts of them with comments."""

from __future__ import annotations

import random

from hypothesis import strategies as st

from automa_dsl.formatter import format_label, format_type, quote
from automa_dsl.model import (
    KEYWORDS,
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

_FIRST = "abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ_"
identifiers = st.builds(
    str.__add__, st.sampled_from(_FIRST), st.text(alphabet=_FIRST + "0123456789", max_size=7)
).filter(lambda name: name not in KEYWORDS)
# One-line text: anything printable or not, except line breaks and lone surrogates.
one_line = st.text(
    alphabet=st.characters(blacklist_characters="\n\r", blacklist_categories=("Cs",)),
    max_size=24,
)
sizes = st.integers(min_value=1, max_value=64)


@st.composite
def input_types(draw: st.DrawFn) -> TextType | ImageType | VectorType:
    kind = draw(st.sampled_from(["text", "image", "vector"]))
    if kind == "text":
        return TextType(tokens=draw(sizes))
    if kind == "vector":
        return VectorType(size=draw(sizes))
    patch = draw(st.integers(min_value=1, max_value=16))
    rows = draw(st.integers(min_value=1, max_value=8))
    columns = draw(st.one_of(st.just(rows), st.integers(min_value=1, max_value=8)))
    return ImageType(height=patch * rows, width=patch * columns, patch=patch)


@st.composite
def hierarchies(draw: st.DrawFn) -> Hierarchy:
    """A hierarchy that `automa check` accepts (warnings allowed)."""
    count_inputs = draw(st.integers(min_value=1, max_value=3))
    count_modules = draw(st.integers(min_value=1, max_value=6))
    names = draw(
        st.lists(
            identifiers,
            min_size=count_inputs + count_modules,
            max_size=count_inputs + count_modules,
            unique=True,
        )
    )
    input_names, module_names = names[:count_inputs], names[count_inputs:]
    inputs = [
        Input(name=name, type=draw(input_types()), doc=draw(st.none() | one_line))
        for name in input_names
    ]
    input_kinds = {item.name: item.type.kind for item in inputs}
    slots: list[str] = []
    modules: list[Module] = []
    for position, name in enumerate(module_names):
        is_output = position == count_modules - 1
        if is_output:
            kind = "action"
        else:
            kind = draw(st.sampled_from(["category", "point2d", "vector", "action", "latent"]))
        module_type = _module_type(draw, kind)
        label = _label(draw, kind, modules, slots)
        pool = input_names + module_names[:position]
        chosen = draw(st.lists(st.sampled_from(pool), min_size=1, max_size=3, unique=True))
        sources = []
        for source in chosen:
            # A focus only where the checker allows one (rule E204).
            focus_fits = label is not None and (
                (input_kinds.get(source) == "image" and kind == "point2d")
                or (input_kinds.get(source) == "text" and kind == "category")
            )
            focus = "label" if focus_fits and draw(st.booleans()) else None
            sources.append(Source(name=source, focus=focus))
        modules.append(
            Module(
                name=name,
                type=module_type,
                sources=tuple(sources),
                label=label,
                doc=draw(st.none() | one_line),
            )
        )
    words = draw(st.lists(st.text(alphabet="abcdefgh", min_size=1, max_size=6), max_size=3))
    instruction = " ".join(words + [f"{{{slot}}}" for slot in slots])
    if draw(st.booleans()):
        instruction = draw(one_line) + " " + instruction
    parent = draw(st.none() | identifiers)
    reuse = None
    if parent is not None and draw(st.booleans()):
        reuse = Reuse(parent=parent, rules=tuple(_rules(draw, names)))
    return Hierarchy(
        name=draw(identifiers),
        version=draw(st.integers(min_value=0, max_value=20)),
        parent=parent,
        instruction=instruction,
        inputs=tuple(inputs),
        modules=tuple(modules),
        output=module_names[-1],
        reuse=reuse,
    )


def _module_type(
    draw: st.DrawFn, kind: str
) -> CategoryType | Point2dType | VectorType | ActionType | LatentType:
    if kind == "category":
        classes = draw(st.lists(identifiers, min_size=1, max_size=4, unique=True))
        return CategoryType(classes=tuple(classes))
    if kind == "point2d":
        return Point2dType()
    if kind == "vector":
        return VectorType(size=draw(sizes))
    if kind == "action":
        return ActionType(size=draw(sizes), horizon=draw(st.integers(min_value=1, max_value=8)))
    return LatentType()


def _label(
    draw: st.DrawFn, kind: str, modules: list[Module], slots: list[str]
) -> SlotLabel | AskLabel | DetectLabel | FieldLabel | ActionLabel | None:
    if kind == "latent" or draw(st.integers(min_value=0, max_value=4)) == 0:
        return None
    if kind == "action":
        return ActionLabel()
    field = FieldLabel(key=draw(st.one_of(identifiers, one_line)))
    if kind == "vector":
        return field
    if kind == "point2d":
        categories = [m.name for m in modules if isinstance(m.type, CategoryType)]
        if categories and draw(st.booleans()):
            return DetectLabel(module=draw(st.sampled_from(categories)))
        return field
    choice = draw(st.sampled_from(["slot", "ask", "field"]))
    if choice == "slot":
        slot = draw(identifiers)
        slots.append(slot)
        return SlotLabel(slot=slot)
    if choice == "ask":
        return AskLabel(question=draw(one_line))
    return field


def _rules(draw: st.DrawFn, names: list[str]) -> list[ReuseRule]:
    rules: list[ReuseRule] = []
    targets = draw(st.lists(st.sampled_from(names), max_size=3, unique=True))
    modes = st.sampled_from(["freeze", "finetune", "reinit"])
    for target in targets:
        # Each child name starts from one parent name (rule E402).
        if draw(st.booleans()):
            rules.append(ReuseRule(old=draw(identifiers), new=target, mode=draw(modes)))
        else:
            rules.append(ReuseRule(old=target, mode=draw(modes)))
    if draw(st.booleans()):
        rules.append(ReuseRule(old="*", mode=draw(modes)))
    return rules


# --- random layouts ------------------------------------------------------------------


class Layout:
    """Writes a hierarchy as valid `.hier` text in a random layout, with random comments.

    With `keep_order`, items come in the canonical order, so that `fmt` keeps every
    comment in its place in the sequence; otherwise the items are shuffled.
    """

    def __init__(self, rng: random.Random, comments: bool, keep_order: bool) -> None:
        self.rng = rng
        self.comments = comments
        self.keep_order = keep_order
        self.written: list[str] = []
        self.parts: list[str] = []

    def comment(self) -> str:
        text = "#" + "".join(
            self.rng.choice(" abc#{}()<-~\"'\\\t~é→") for _ in range(self.rng.randint(0, 12))
        )
        self.written.append(text.rstrip())
        return text

    def space(self) -> None:
        """A break between two tokens of one item: spaces, or a new line, maybe a comment."""
        roll = self.rng.random()
        if roll < 0.75:
            self.parts.append(self.rng.choice([" ", "  ", "\t"]))
            return
        self.newline()
        self.parts.append(self.rng.choice(["    ", "\t", "      "]))

    def newline(self) -> None:
        if self.comments and self.rng.random() < 0.4:
            self.parts.append(self.rng.choice([" ", "  "]) + self.comment())
        self.parts.append("\n")
        while self.comments and self.rng.random() < 0.2:
            self.parts.append(self.rng.choice(["", "  ", "    "]) + self.comment() + "\n")
        if self.rng.random() < 0.2:
            self.parts.append("\n")

    def item(self, tokens: list[str]) -> None:
        """An item that starts a line; its tokens are split by random spaces and line breaks."""
        self.parts.append(self.rng.choice(["  ", "", "    ", "\t"]))
        for position, token in enumerate(tokens):
            if position:
                self.space()
            self.parts.append(token)
        self.newline()

    def number(self, value: int) -> str:
        return ("0" * self.rng.randint(1, 2) if self.rng.random() < 0.1 else "") + str(value)

    def write(self, h: Hierarchy) -> str:
        if self.comments:
            for _ in range(self.rng.randint(0, 2)):
                self.parts.append(self.comment() + "\n")
        self.item(["hierarchy", h.name, "{"])
        items: list[list[str]] = []
        if h.version != 1 or self.rng.random() < 0.5:
            items.append(["version", self.number(h.version)])
        if h.parent is not None:
            items.append(["parent", h.parent])
        items.append(["instruction", quote(h.instruction)])
        body: list[list[str]] = []
        for item in h.inputs:
            tokens = ["input", item.name, ":", format_type(item.type)]
            body.append(tokens + ([quote(item.doc)] if item.doc is not None else []))
        for module in h.modules:
            tokens = ["module", module.name, ":", format_type(module.type)]
            tokens.append("<-")
            for position, source in enumerate(module.sources):
                if position:
                    tokens[-1] += ","
                tokens.append(source.name + ("@label" if source.focus else ""))
            if module.label is not None:
                tokens += ["~", format_label(module.label)]
            if module.doc is not None:
                tokens.append(quote(module.doc))
            body.append(tokens)
        tail: list[list[str]] = [["output", h.output or ""]]
        if not self.keep_order:
            self.rng.shuffle(items)
            # Inputs and modules may interleave; each keeps its own relative order.
            body = _interleave(self.rng, body)
        for tokens in items + body + tail:
            self.item(tokens)
        if h.reuse is not None:
            self.item(["reuse", "from", h.reuse.parent, "{"])
            for rule in h.reuse.rules:
                if rule.new is not None:
                    self.item([rule.old, "->", rule.new, rule.mode])
                else:
                    self.item([rule.old, rule.mode])
            self.item(["}"])
        self.item(["}"])
        if self.comments:
            for _ in range(self.rng.randint(0, 2)):
                self.parts.append(self.comment() + "\n")
        return "".join(self.parts)


def _interleave(rng: random.Random, body: list[list[str]]) -> list[list[str]]:
    inputs = [tokens for tokens in body if tokens[0] == "input"]
    modules = [tokens for tokens in body if tokens[0] != "input"]
    merged: list[list[str]] = []
    while inputs or modules:
        source = inputs if inputs and (not modules or rng.random() < 0.5) else modules
        merged.append(source.pop(0))
    return merged
