"""The broken corpus: each file names its diagnostics in a first-line `# expect:` comment."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from automa_dsl import HierError, load
from automa_dsl.diagnostics import render
from automa_dsl.loader import analyse_bytes

from .support import CORPUS

_EXPECTED = re.compile(r"([EW]\d{3})@(\d+):(\d+)")
FILES = sorted(CORPUS.glob("*.hier"))


def expected(path: Path) -> set[tuple[str, int, int]]:
    """The (code, line, column) triples the file's first line declares."""
    first = path.read_bytes().split(b"\n", 1)[0].decode("utf-8-sig")
    assert first.startswith("# expect:"), f"{path.name} has no `# expect:` line"
    return {(code, int(line), int(column)) for code, line, column in _EXPECTED.findall(first)}


def test_the_corpus_is_large_enough() -> None:
    assert len(FILES) >= 40
    # Every diagnostic code of the language appears somewhere in the corpus.
    codes = {code for path in FILES for code, _, _ in expected(path)}
    rules = "E001 E101 E102 E103 E201 E202 E203 E204 E205 E301 E302 E303 E401 E402 W101 W102"
    assert set(rules.split()) <= codes


@pytest.mark.parametrize("path", FILES, ids=[path.stem for path in FILES])
def test_broken_file_gets_exactly_its_diagnostics(path: Path) -> None:
    data = path.read_bytes()
    analysis = analyse_bytes(data, path.name)
    found = {(d.code, d.line, d.column) for d in analysis.diagnostics}
    assert found == expected(path)
    for diagnostic in analysis.diagnostics:
        assert diagnostic.file == path.name
        assert render(diagnostic, analysis.text).startswith(f"{path.name}:{diagnostic.line}:")
    errors = [d for d in analysis.diagnostics if d.severity == "error"]
    if errors:
        with pytest.raises(HierError) as raised:
            load(data)
        assert {(d.code, d.line, d.column) for d in raised.value.errors} == {
            (d.code, d.line, d.column) for d in errors
        }
    else:
        assert load(data).name
