"""Diagnostics: structured error records and their rustc-style rendering."""

from __future__ import annotations

import difflib
import json
import unicodedata
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Literal, NamedTuple

Severity = Literal["error", "warning"]


class Span(NamedTuple):
    """A region of source text; lines and columns count from 1, columns in characters."""

    # A named tuple: a parse makes one per token, and a tuple is the cheapest to make.
    line: int
    column: int
    end_line: int
    end_column: int

    @classmethod
    def point(cls, line: int, column: int, width: int = 1) -> Span:
        """A span of `width` characters on one line."""
        return cls(line, column, line, column + max(width, 1))


@dataclass(frozen=True)
class Diagnostic:
    """One problem found in a file: what, where, and how to fix it."""

    code: str
    message: str
    span: Span | None = None
    hint: str | None = None
    severity: Severity = "error"
    file: str | None = None

    @property
    def line(self) -> int:
        """Line of the problem (1 when the place is unknown)."""
        return self.span.line if self.span else 1

    @property
    def column(self) -> int:
        """Column of the problem (1 when the place is unknown)."""
        return self.span.column if self.span else 1

    def with_file(self, file: str | None) -> Diagnostic:
        """The same diagnostic, naming `file`."""
        return Diagnostic(self.code, self.message, self.span, self.hint, self.severity, file)

    def to_json(self) -> dict[str, object]:
        """The record of `automa check --json`."""
        return {
            "code": self.code,
            "severity": self.severity,
            "message": self.message,
            "file": self.file,
            "line": self.line,
            "column": self.column,
            "hint": self.hint,
        }


class HierError(Exception):
    """Raised when a hierarchy cannot be loaded; carries every diagnostic found."""

    def __init__(self, diagnostics: Sequence[Diagnostic], source: str | None = None) -> None:
        self.diagnostics = list(diagnostics)
        self.source = source
        super().__init__(self.summary())

    @property
    def errors(self) -> list[Diagnostic]:
        """Only the diagnostics that fail the check."""
        return [d for d in self.diagnostics if d.severity == "error"]

    def summary(self) -> str:
        """One line per error: `file:line:col: error[CODE]: message`."""
        return "\n".join(format_headline(d) for d in self.errors) or "invalid hierarchy"

    def __str__(self) -> str:
        return self.summary()


def format_headline(diagnostic: Diagnostic) -> str:
    """The first line of a rendered diagnostic."""
    where = f"{diagnostic.file or '<text>'}:{diagnostic.line}:{diagnostic.column}"
    return f"{where}: {diagnostic.severity}[{diagnostic.code}]: {diagnostic.message}"


def render(diagnostic: Diagnostic, source: str | None, color: bool = False) -> str:
    """Render like rustc: headline, the source line, a caret under the place, a hint."""

    def paint(text: str, code: str) -> str:
        return f"\x1b[{code}m{text}\x1b[0m" if color else text

    head_color = "1;31" if diagnostic.severity == "error" else "1;33"
    where = f"{diagnostic.file or '<text>'}:{diagnostic.line}:{diagnostic.column}"
    lines = [
        f"{paint(where, '1')}: {paint(f'{diagnostic.severity}[{diagnostic.code}]', head_color)}: "
        f"{diagnostic.message}"
    ]
    # Lines end at "\n" only, as the parser counts them (not at form feeds or U+2028).
    source_lines = source.split("\n") if source is not None else []
    if diagnostic.span and 0 < diagnostic.line <= len(source_lines):
        text = _shown(source_lines[diagnostic.line - 1].rstrip("\r"))
        number = str(diagnostic.line)
        gutter = " " * len(number)
        start = min(diagnostic.column - 1, len(text))
        if diagnostic.span.end_line == diagnostic.line:
            width = max(diagnostic.span.end_column - diagnostic.column, 1)
        else:
            width = max(len(text) - start, 1)
        width = max(min(width, len(text) - start), 1)
        lines.append(f"{gutter} |")
        lines.append(f"{number} | {text}")
        lines.append(f"{gutter} | {_padding(text[:start])}{paint('^' * width, head_color)}")
    if diagnostic.hint:
        lines.append(f"  = hint: {diagnostic.hint}")
    return "\n".join(lines)


def _shown(text: str) -> str:
    # Control characters could move a terminal's cursor; each becomes one visible mark.
    if text.isprintable():
        return text
    return "".join(ch if ch.isprintable() or ch == "\t" else "\ufffd" for ch in text)


def _padding(before: str) -> str:
    # Tabs keep their width and wide (East Asian) characters take two cells, so that the
    # caret lines up under the place in a terminal.
    return "".join(
        "\t" if ch == "\t" else "  " if unicodedata.east_asian_width(ch) in "WF" else " "
        for ch in before
    )


def render_all(diagnostics: Iterable[Diagnostic], source: str | None, color: bool = False) -> str:
    """Render several diagnostics, separated by blank lines."""
    return "\n\n".join(render(d, source, color) for d in diagnostics)


def to_json(diagnostics: Iterable[Diagnostic]) -> str:
    """The JSON list printed by `automa check --json`."""
    return json.dumps([d.to_json() for d in diagnostics], indent=2)


def did_you_mean(name: str, candidates: Sequence[str]) -> str | None:
    """A close-name suggestion, or None when nothing is close."""
    matches = difflib.get_close_matches(name, list(candidates), n=1, cutoff=0.6)
    if not matches:
        lowered = {c.lower(): c for c in candidates}
        if name.lower() in lowered:
            matches = [lowered[name.lower()]]
    return f"did you mean `{matches[0]}`?" if matches else None


def sort_key(diagnostic: Diagnostic) -> tuple[int, int, str]:
    """Order diagnostics by place, then code."""
    return (diagnostic.line, diagnostic.column, diagnostic.code)


__all__ = [
    "Diagnostic",
    "HierError",
    "Severity",
    "Span",
    "did_you_mean",
    "format_headline",
    "render",
    "render_all",
    "sort_key",
    "to_json",
]
