"""Reading `.hier` sources: path or text in, a typed and checked hierarchy (or diagnostics) out."""

from __future__ import annotations

import gc
import os
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from automa_dsl.builder import SourceMap, build
from automa_dsl.checker import check
from automa_dsl.diagnostics import Diagnostic, HierError, Span
from automa_dsl.model import Hierarchy
from automa_dsl.syntax import MAX_SOURCE_BYTES, Comment, Document, parse


class UnreadableSource(HierError):
    """The file could not be read at all (missing, a folder, no permission): exit status 2."""


@dataclass
class Analysis:
    """Everything known about one source text after parsing, typing and checking."""

    text: str
    file: str | None
    hierarchy: Hierarchy | None
    diagnostics: list[Diagnostic]
    source_map: SourceMap = field(default_factory=SourceMap)
    comments: list[Comment] = field(default_factory=list)
    document: Document | None = None

    @property
    def errors(self) -> list[Diagnostic]:
        """The diagnostics that make the file invalid."""
        return [d for d in self.diagnostics if d.severity == "error"]

    @property
    def ok(self) -> bool:
        """True when the file is a valid hierarchy (warnings allowed)."""
        return self.hierarchy is not None and not self.errors


def decode_source(data: bytes, file: str | None = None) -> tuple[str | None, list[Diagnostic]]:
    """Decode UTF-8 bytes; a bad byte becomes an E001 at its line and column."""
    try:
        # A byte-order mark is invisible in editors; columns count from after it.
        return data.decode("utf-8-sig"), []
    except UnicodeDecodeError as error:
        before = data[: error.start]
        line = before.count(b"\n") + 1
        line_start = before.rfind(b"\n") + 1
        column = len(before[line_start:].decode("utf-8", errors="replace")) + 1
        diagnostic = Diagnostic(
            "E001",
            f"the file is not valid UTF-8 (byte 0x{data[error.start]:02x})",
            Span.point(line, column),
            hint="save the file as UTF-8",
            file=file,
        )
        return None, [diagnostic]


def read_source(path: str | os.PathLike[str]) -> bytes:
    """Read a file's bytes, or raise UnreadableSource with a one-line reason."""
    name = os.fspath(path)
    try:
        size = os.path.getsize(name)
        if size > 4 * MAX_SOURCE_BYTES:
            # Do not read gigabytes only to refuse them; the parser gives the same message.
            with open(name, "rb") as handle:
                return handle.read(MAX_SOURCE_BYTES + 1)
        with open(name, "rb") as handle:
            return handle.read()
    except IsADirectoryError:
        reason, hint = "is a folder", "name a `.hier` file, or the folder alone to check all in it"
    except FileNotFoundError:
        reason, hint = "no such file", "check the path (a broken link also ends here)"
    except PermissionError:
        reason, hint = "permission denied", "make the file readable"
    except OSError as error:
        reason, hint = error.strerror or str(error), None
    raise UnreadableSource(
        [Diagnostic("E000", f"cannot read `{name}`: {reason}", None, hint=hint, file=name)]
    )


@contextmanager
def paused_gc() -> Iterator[None]:
    """Pause the cyclic garbage collector while a text is parsed, typed and checked.

    Parsing makes tens of thousands of small objects and no reference cycles; without the
    pause, collections scan them again and again (about an eighth of the time on a large
    file). The collector runs again, as before, when the block ends.
    """
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()


def analyse_text(text: str, file: str | None = None) -> Analysis:
    """Parse, type and check a source text; collect every diagnostic instead of raising."""
    with paused_gc():
        return _analyse_text(text, file)


def _analyse_text(text: str, file: str | None) -> Analysis:
    parsed = parse(text)
    if parsed.document is None:
        return Analysis(
            text, file, None, _named(parsed.diagnostics, file), comments=parsed.comments
        )
    built = build(parsed.document)
    diagnostics = parsed.diagnostics + built.diagnostics
    if built.hierarchy is not None and not diagnostics:
        diagnostics = check(built.hierarchy, built.source_map)
    elif built.hierarchy is not None:
        # Keyword-as-name recovery leaves a typed tree: check it, without repeating E103s.
        seen = {(d.code, d.line, d.column) for d in diagnostics}
        diagnostics += [
            d
            for d in check(built.hierarchy, built.source_map)
            if (d.code, d.line, d.column) not in seen
        ]
    return Analysis(
        text,
        file,
        built.hierarchy,
        _named(diagnostics, file),
        built.source_map,
        parsed.comments,
        parsed.document,
    )


def analyse_bytes(data: bytes, file: str | None = None) -> Analysis:
    """Like analyse_text, for raw bytes that may not be UTF-8."""
    text, problems = decode_source(data, file)
    if text is None:
        return Analysis(data.decode("utf-8", errors="replace"), file, None, problems)
    return analyse_text(text, file)


def analyse_path(path: str | os.PathLike[str]) -> Analysis:
    """Read and analyse one file; raise UnreadableSource if it cannot be read."""
    return analyse_bytes(read_source(path), os.fspath(path))


def _named(diagnostics: list[Diagnostic], file: str | None) -> list[Diagnostic]:
    return [d.with_file(file) for d in diagnostics]


def _looks_like_path(value: str) -> bool:
    return "\n" not in value and "{" not in value and len(value) < 4096


def load(path_or_text: str | bytes | os.PathLike[str]) -> Hierarchy:
    """Load a hierarchy from a path or from `.hier` text; raise HierError with all diagnostics."""
    if isinstance(path_or_text, bytes):
        analysis = analyse_bytes(path_or_text)
    elif isinstance(path_or_text, os.PathLike) or (
        isinstance(path_or_text, str) and _looks_like_path(path_or_text)
    ):
        analysis = analyse_path(Path(path_or_text))
    else:
        analysis = analyse_text(path_or_text)
    if not analysis.ok:
        raise HierError(analysis.diagnostics, analysis.text)
    assert analysis.hierarchy is not None
    return analysis.hierarchy
