"""Shared source text and helpers for the front-end tests."""

from __future__ import annotations

from pathlib import Path

from automa_dsl.diagnostics import Diagnostic
from automa_dsl.loader import Analysis, analyse_text

ROOT = Path(__file__).resolve().parents[2]
LIBRARY = ROOT / "hierarchies"
CORPUS = ROOT / "tests" / "corpus" / "broken"

# A small valid hierarchy in canonical layout; the tests break one line of it at a time.
VALID = """\
# Pick the named block.
hierarchy pick {
  version 1
  instruction "pick the {object}"

  input Lang  : text(tokens=8)
  input Image : image(64, patch=8)
  input EE    : vector(7)

  module Object : category(red, blue) <- Lang@label          ~ slot(object)
  module ObjLoc : point2d             <- Image@label, Object ~ detect(Object)
  module Arm    : vector(7)           <- EE                  ~ field(eef)
  module CTRL   : action(7)           <- ObjLoc, Arm         ~ action

  output CTRL
}
"""


def edit(text: str, old: str, new: str) -> str:
    """`text` with the one occurrence of `old` replaced by `new`."""
    assert text.count(old) == 1, f"`{old}` must occur once"
    return text.replace(old, new)


def place(text: str, line_part: str, word: str, occurrence: int = 1) -> tuple[int, int]:
    """Line and column (from 1) of the n-th `word` on the one line that holds `line_part`."""
    lines = [i for i, line in enumerate(text.split("\n")) if line_part in line]
    assert len(lines) == 1, f"`{line_part}` must be on one line, found {len(lines)}"
    line = text.split("\n")[lines[0]]
    column = -1
    for _ in range(occurrence):
        column = line.index(word, column + 1)
    return lines[0] + 1, column + 1


def diagnostics(text: str) -> list[Diagnostic]:
    """Every diagnostic of a source text."""
    return analyse_text(text, "test.hier").diagnostics


def only(text: str, code: str) -> Diagnostic:
    """The single error (or, for a W-code, warning) of `text`, which must have `code`."""
    severity = "warning" if code.startswith("W") else "error"
    found = [d for d in diagnostics(text) if d.severity == severity]
    assert [d.code for d in found] == [code], [(d.code, d.line, d.column, d.message) for d in found]
    return found[0]


def analysis(text: str) -> Analysis:
    """The analysis of a source text."""
    return analyse_text(text, "test.hier")
