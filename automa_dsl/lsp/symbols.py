"""Where each input and module name is defined and read, found in the syntax tree.

The builder's source map is keyed by the index of each *built* item, so it cannot be
trusted while an item fails to build; the syntax tree always can. Occurrences are kept
as character offsets into the text, [start, end).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Literal

from automa_dsl.lsp.positions import LineIndex
from automa_dsl.model import IDENTIFIER_PATTERN, KEYWORDS
from automa_dsl.syntax import Document, ItemNode, Word

Role = Literal["definition", "source", "output", "detect", "reuse"]
_IDENTIFIER = re.compile(IDENTIFIER_PATTERN)


@dataclass(frozen=True)
class Occurrence:
    """One place where a name is written."""

    name: str
    start: int
    end: int
    role: Role
    # For a `NAME MODE` reuse rule: the name is the parent's as well as the child's.
    shared_reuse_name: bool = False


@dataclass(frozen=True)
class Definition:
    """An input or module: its name's place and its syntax node."""

    name: str
    kind: Literal["input", "module"]
    item: ItemNode
    occurrence: Occurrence


@dataclass
class SymbolIndex:
    """Every input and module name of a document, where it is defined and where it is read."""

    definitions: dict[str, Definition] = field(default_factory=dict)
    occurrences: list[Occurrence] = field(default_factory=list)

    def at(self, offset: int) -> Occurrence | None:
        """The name written at `offset` (touching its start or its end counts)."""
        for occurrence in self.occurrences:
            if occurrence.start <= offset <= occurrence.end:
                return occurrence
        return None

    def references(self, name: str, include_definition: bool = True) -> list[Occurrence]:
        """Every place `name` is written, in text order."""
        return [
            o
            for o in self.occurrences
            if o.name == name and (include_definition or o.role != "definition")
        ]

    def readers(self, name: str) -> list[str]:
        """The modules that list `name` among their sources, in file order."""
        found: list[str] = []
        for definition in self.definitions.values():
            sources = definition.item.sources or ()
            if any(source.name.value == name for source in sources):
                found.append(definition.name)
        return found


def build_index(document: Document, lines: LineIndex) -> SymbolIndex:
    """Collect the definitions and uses of names in a syntax tree."""
    index = SymbolIndex()

    def add(word: Word, role: Role, shared: bool = False) -> Occurrence:
        start, end = lines.span_offsets(word.span)
        occurrence = Occurrence(word.value, start, end, role, shared)
        index.occurrences.append(occurrence)
        return occurrence

    for item in document.items:
        keyword = item.keyword.value
        if keyword in ("input", "module") and item.name is not None:
            occurrence = add(item.name, "definition")
            # A name defined twice is E101; the first definition is the one that counts.
            index.definitions.setdefault(
                item.name.value,
                Definition(item.name.value, keyword, item, occurrence),  # type: ignore[arg-type]
            )
            for source in item.sources or ():
                add(source.name, "source")
            label = item.label
            if (
                label is not None
                and label.kind.value == "detect"
                and label.argument is not None
                and not label.argument_is_string
            ):
                add(label.argument, "detect")
        elif keyword == "output" and item.name is not None:
            add(item.name, "output")
        elif keyword == "reuse":
            for rule in item.rules:
                if rule.new is not None:
                    add(rule.new, "reuse")
                elif rule.old is not None:
                    add(rule.old, "reuse", shared=True)
    index.occurrences.sort(key=lambda o: o.start)
    return index


@dataclass(frozen=True)
class Edit:
    """Replace the characters [start, end) with `text`."""

    start: int
    end: int
    text: str


class RenameError(ValueError):
    """A rename that would break the file: said in one line for the editor."""


def check_new_name(new_name: str, index: SymbolIndex, old_name: str) -> None:
    """Refuse a new name that is a keyword, not an identifier, or already taken."""
    if new_name in KEYWORDS:
        raise RenameError(f"`{new_name}` is a keyword and cannot be a name")
    if not _IDENTIFIER.match(new_name):
        raise RenameError(
            f"`{new_name}` is not a valid name: letters, digits and `_`, not starting with a digit"
        )
    if new_name != old_name and new_name in index.definitions:
        raise RenameError(f"`{new_name}` is already defined")


def rename_edits(index: SymbolIndex, old_name: str, new_name: str) -> list[Edit]:
    """The edits that rename an input or module everywhere it is written.

    A `NAME MODE` reuse rule names the parent's item and the child's at once; after a
    rename it becomes `NAME -> NEW MODE`, so that the child still starts from the parent's.
    """
    check_new_name(new_name, index, old_name)
    edits = []
    for occurrence in index.references(old_name):
        text = new_name
        if occurrence.shared_reuse_name and new_name != old_name:
            text = f"{old_name} -> {new_name}"
        edits.append(Edit(occurrence.start, occurrence.end, text))
    return edits
