"""Places in a document: the parser's (line, column) from 1, offsets, and LSP positions.

The parser counts lines at `\\n` only and columns in characters (code points). LSP counts
lines from 0, breaks them at `\\r\\n`, `\\r` and `\\n`, and counts columns in the code units
of the negotiated encoding: UTF-16 unless the client asked for UTF-8 or UTF-32. Every
conversion goes through the character offset into the text, so both ways of counting
agree on any text, tabs, wide characters, surrogate pairs and lone `\\r` included.
"""

from __future__ import annotations

import bisect
import re

from automa_dsl.diagnostics import Span

UTF8 = "utf-8"
UTF16 = "utf-16"
UTF32 = "utf-32"

_LSP_BREAK = re.compile(r"\r\n|\r|\n")


def code_units(text: str, encoding: str = UTF16) -> int:
    """How many code units of `encoding` spell `text`."""
    if text.isascii() or encoding == UTF32:
        return len(text)
    if encoding == UTF8:
        return len(text.encode("utf-8", errors="surrogatepass"))
    return len(text.encode("utf-16-le", errors="surrogatepass")) // 2


def _units_of(char: str, encoding: str) -> int:
    point = ord(char)
    if encoding == UTF32 or point < 0x80:
        return 1
    if encoding == UTF8:
        return 2 if point < 0x800 else 3 if point < 0x10000 else 4
    return 2 if point > 0xFFFF else 1


class LineIndex:
    """Line starts of one text, for both ways of counting lines."""

    def __init__(self, text: str, encoding: str = UTF16) -> None:
        self.text = text
        self.encoding = encoding
        self._newline_starts = [0] + [m.end() for m in re.finditer("\n", text)]
        self._starts = [0]
        self._ends: list[int] = []  # where each LSP line's content ends (before its break)
        for found in _LSP_BREAK.finditer(text):
            self._ends.append(found.start())
            self._starts.append(found.end())
        self._ends.append(len(text))

    @property
    def line_count(self) -> int:
        """Lines as LSP counts them (a text ending in a break has an empty last line)."""
        return len(self._starts)

    # --- the parser's places -------------------------------------------------

    def offset_of_point(self, line: int, column: int) -> int:
        """The offset of the parser's (line, column), both from 1; clamped to the line."""
        if line < 1:
            return 0
        if line > len(self._newline_starts):
            return len(self.text)
        start = self._newline_starts[line - 1]
        end = self._newline_starts[line] - 1 if line < len(self._newline_starts) else len(self.text)
        return max(start, min(start + column - 1, end))

    def span_offsets(self, span: Span) -> tuple[int, int]:
        """The offsets [start, end) of a span."""
        start = self.offset_of_point(span.line, span.column)
        end = self.offset_of_point(span.end_line, span.end_column)
        return start, max(start, end)

    def point_of_offset(self, offset: int) -> tuple[int, int]:
        """The parser's (line, column), both from 1, of an offset."""
        offset = max(0, min(offset, len(self.text)))
        index = bisect.bisect_right(self._newline_starts, offset) - 1
        return index + 1, offset - self._newline_starts[index] + 1

    # --- LSP positions ---------------------------------------------------------

    def position(self, offset: int) -> tuple[int, int]:
        """The LSP (line, character) of an offset, both from 0."""
        offset = max(0, min(offset, len(self.text)))
        line = bisect.bisect_right(self._starts, offset) - 1
        # An offset inside a `\r\n` break belongs to the end of its line.
        offset = min(offset, self._ends[line])
        start = self._starts[line]
        return line, code_units(self.text[start:offset], self.encoding)

    def offset(self, line: int, character: int) -> int:
        """The offset of an LSP (line, character); out-of-range values are clamped."""
        if line < 0:
            return 0
        if line >= len(self._starts):
            return len(self.text)
        start, end = self._starts[line], self._ends[line]
        if character <= 0:
            return start
        content = self.text[start:end]
        if content.isascii() or self.encoding == UTF32:
            return start + min(character, len(content))
        units = 0
        for index, char in enumerate(content):
            units += _units_of(char, self.encoding)
            if units > character:
                # A position inside one character (half a surrogate pair) means its start.
                return start + index
            if units == character:
                return start + index + 1
        return end

    def span_range(self, span: Span) -> tuple[tuple[int, int], tuple[int, int]]:
        """The LSP start and end positions of a parser span."""
        start, end = self.span_offsets(span)
        return self.position(start), self.position(end)


def apply_edit(text: str, start: int, end: int, new_text: str) -> str:
    """`text` with the characters [start, end) replaced by `new_text`."""
    if end < start:
        start, end = end, start
    return text[:start] + new_text + text[end:]
