"""Hover text: what an input or module is, and what a type, label kind or keyword means."""

from __future__ import annotations

import re

from automa_dsl.formatter import format_label, format_type
from automa_dsl.lsp.completion import (
    KEYWORD_DOCS,
    LABEL_FORMS,
    TYPE_FORMS,
    blank_strings_and_comments,
)
from automa_dsl.lsp.positions import LineIndex
from automa_dsl.lsp.symbols import Definition, SymbolIndex
from automa_dsl.model import Hierarchy, ImageType, TextType, VectorType
from automa_dsl.syntax import ItemNode, TypeNode

_WORD = re.compile(r"[A-Za-z0-9_]+")


def written(lines: LineIndex, node_span: tuple[int, int]) -> str:
    """The text of [start, end), with runs of white space as one space."""
    return " ".join(lines.text[node_span[0] : node_span[1]].split())


def tree_layers(index: SymbolIndex) -> dict[str, int | None]:
    """Layers from the syntax tree, for a file that does not check: inputs are 0, a module is
    one more than its deepest defined source, and a module on a cycle has none."""
    layers: dict[str, int | None] = {}
    visiting: set[str] = set()

    def layer(name: str) -> int | None:
        if name in layers:
            return layers[name]
        definition = index.definitions[name]
        if definition.kind == "input":
            layers[name] = 0
            return 0
        if name in visiting:
            return None
        visiting.add(name)
        below: list[int | None] = [
            layer(source.name.value)
            for source in definition.item.sources or ()
            if source.name.value in index.definitions
        ]
        visiting.discard(name)
        result = None if None in below else 1 + max((b for b in below if b is not None), default=0)
        layers[name] = result
        return result

    for name in index.definitions:
        layer(name)
    return layers


def _tokens_of(node: TypeNode) -> int | None:
    """Token count of an input type as written (when the file does not type-check)."""
    args = node.args or ()
    positional = [a.value for a in args if a.key is None and isinstance(a.value, int)]
    keywords = {a.key.value: int(a.value) for a in args if a.key is not None}
    try:
        if node.name.value == "text" and "tokens" in keywords:
            return TextType(tokens=keywords["tokens"]).token_count
        if node.name.value == "image" and "patch" in keywords and len(positional) in (1, 2):
            height, width = positional[0], positional[-1]
            return ImageType(height=height, width=width, patch=keywords["patch"]).token_count
        if node.name.value == "vector":
            return VectorType(size=positional[0] if positional else 1).token_count
    except ValueError:
        return None
    return None


def describe(
    definition: Definition,
    index: SymbolIndex,
    lines: LineIndex,
    hierarchy: Hierarchy | None,
    layers: dict[str, int] | dict[str, int | None],
) -> str:
    """Markdown for an input or module: its signature, layer, sources, label, doc string."""
    item: ItemNode = definition.item
    name = definition.name
    assert item.type is not None
    type_text = written(lines, lines.span_offsets(item.type.span))
    readers = index.readers(name)
    parts: list[str] = []
    if definition.kind == "input":
        model_input = hierarchy.input(name) if hierarchy is not None else None
        tokens: int | None
        if model_input is not None:
            type_text = format_type(model_input.type)
            tokens = model_input.type.token_count
        else:
            tokens = _tokens_of(item.type)
        parts.append(f"```hier\ninput {name} : {type_text}\n```")
        facts = [f"**tokens** {tokens if tokens is not None else 'unknown'}"]
        if model_input is not None and isinstance(model_input.type, ImageType):
            rows, columns = model_input.type.grid
            facts[0] += f" ({rows} × {columns} patches of {model_input.type.patch} px)"
        facts.append("**layer** 0")
    else:
        model = hierarchy.module(name) if hierarchy is not None else None
        label_text = None
        if item.label is not None:
            label_text = written(lines, lines.span_offsets(item.label.span)).lstrip("~ ")
        if model is not None:
            type_text = format_type(model.type)
            label_text = format_label(model.label) if model.label is not None else None
        parts.append(f"```hier\nmodule {name} : {type_text}\n```")
        layer = layers.get(name)
        facts = [f"**layer** {layer if layer is not None else 'unknown (on a cycle)'}"]
        sources = [
            source.name.value + (f"@{source.focus.value}" if source.focus else "")
            for source in item.sources or ()
        ]
        facts.append("**sources** " + (", ".join(f"`{s}`" for s in sources) if sources else "none"))
        if label_text is not None:
            kind = item.label.kind.value if item.label is not None else ""
            form = LABEL_FORMS.get(kind)
            facts.append(f"**label** `{label_text}`" + (f": {form.meaning}" if form else ""))
        else:
            facts.append("**label** none (unsupervised)")
    if readers:
        facts.append("**read by** " + ", ".join(f"`{r}`" for r in readers))
    elif definition.kind == "module" and hierarchy is not None and hierarchy.output == name:
        facts.append("**the output**: its head is the robot action")
    parts.append("\n".join(f"- {fact}" for fact in facts))
    if item.doc is not None:
        parts.append(item.doc.value)
    return "\n\n".join(parts)


def describe_word(text: str, offset: int) -> tuple[str, tuple[int, int]] | None:
    """Markdown for a type, label kind or keyword at `offset`, with its [start, end)."""
    line_start = text.rfind("\n", 0, offset) + 1
    line_end = text.find("\n", offset)
    line = text[line_start : line_end if line_end >= 0 else len(text)]
    code, _ = blank_strings_and_comments(line)
    column = offset - line_start
    for match in _WORD.finditer(code):
        if match.start() <= column <= match.end():
            break
    else:
        return None
    word = match.group()
    before = code[: match.start()].rstrip()
    place = (line_start + match.start(), line_start + match.end())
    item = re.match(r"\s*(input|module)\b", code)
    if before.endswith(":") and item and word in TYPE_FORMS[item.group(1)]:
        form = TYPE_FORMS[item.group(1)][word]
        return f"`{form.usage}`: {item.group(1)} type, {form.meaning}", place
    if before.endswith("~") and word in LABEL_FORMS:
        form = LABEL_FORMS[word]
        return f"`{form.usage}`: label, {form.meaning}", place
    if word in KEYWORD_DOCS and (before == "" or word in ("from", "freeze", "finetune", "reinit")):
        return f"`{word}`: {KEYWORD_DOCS[word]}", place
    return None
