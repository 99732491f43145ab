"""Fixtures shared by the language-server tests: a running server and expected ranges."""

from __future__ import annotations

from typing import Any

from automa_dsl.diagnostics import Diagnostic

from .client import offset_at, position_of


def offset_of(text: str, line: int, column: int) -> int:
    """The offset of the parser's (line, column), both from 1 and counted at `\\n` only."""
    lines = text.split("\n")
    if line > len(lines):
        return len(text)
    start = sum(len(part) + 1 for part in lines[: line - 1])
    return start + max(0, min(column - 1, len(lines[line - 1])))


def expected_range(text: str, diagnostic: Diagnostic) -> dict[str, Any]:
    """The LSP range of one of our diagnostics, worked out independently of the server."""
    span = diagnostic.span
    assert span is not None
    start = offset_of(text, span.line, span.column)
    end = max(start, offset_of(text, span.end_line, span.end_column))
    return {"start": position_of(text, start), "end": position_of(text, end)}


def expected(text: str, found: list[Diagnostic]) -> list[tuple[str, int, dict[str, Any]]]:
    """(code, LSP severity, range) for each diagnostic."""
    return [(d.code, 2 if d.severity == "warning" else 1, expected_range(text, d)) for d in found]


def published(diagnostics: list[dict[str, Any]]) -> list[tuple[str, int, dict[str, Any]]]:
    """(code, severity, range) of what the server published."""
    return [(d["code"], d["severity"], d["range"]) for d in diagnostics]


def apply(text: str, edits: list[dict[str, Any]]) -> str:
    """Apply LSP text edits (non-overlapping, UTF-16 positions) to `text`."""

    spans = sorted(
        (
            (offset_at(text, e["range"]["start"]), offset_at(text, e["range"]["end"]), e["newText"])
            for e in edits
        ),
        reverse=True,
    )
    for start, end, new in spans:
        text = text[:start] + new + text[end:]
    return text
