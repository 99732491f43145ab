"""The pieces of the language server that need no server: positions, names, grammar, manifest."""

from __future__ import annotations

import json
import random
import re
from pathlib import Path

import pytest

from automa_dsl import analyse_text
from automa_dsl.builder import INPUT_TYPES, LABEL_KINDS, MODULE_TYPES
from automa_dsl.diagnostics import Span
from automa_dsl.lsp.completion import (
    LABEL_FORMS,
    TYPE_FORMS,
    blank_strings_and_comments,
    complete,
    declarations,
)
from automa_dsl.lsp.positions import UTF8, UTF16, UTF32, LineIndex, code_units
from automa_dsl.lsp.symbols import RenameError, build_index, rename_edits
from automa_dsl.model import KEYWORDS

from .client import LIBRARY, ROOT, offset_at, position_of

EDITORS = ROOT / "editors"


# --- positions ---------------------------------------------------------------------------


def test_code_units_per_encoding() -> None:
    assert [code_units("aé🦾", e) for e in (UTF8, UTF16, UTF32)] == [1 + 2 + 4, 1 + 1 + 2, 3]


def test_positions_agree_with_an_independent_count() -> None:
    rng = random.Random(7)
    alphabet = ["a", " ", "\t", "é", "🦾", "名", "\n", "\r\n", "\r", '"', "#"]
    for _ in range(200):
        text = "".join(rng.choice(alphabet) for _ in range(rng.randint(0, 40)))
        lines = LineIndex(text, UTF16)
        for offset in range(len(text) + 1):
            expected = position_of(text, offset)
            assert lines.position(offset) == (expected["line"], expected["character"])
            if text[offset - 1 : offset + 1] != "\r\n":
                assert lines.offset(*lines.position(offset)) == offset
                assert offset_at(text, expected) == offset


def test_parser_points_map_to_lsp_positions() -> None:
    text = 'a\r\n  é🦾 x\rb "c"\n'
    lines = LineIndex(text)
    # The parser breaks lines at `\n` only: `b` is on its line 2, LSP's line 2.
    start, end = lines.span_offsets(Span(2, 8, 2, 9))
    assert text[start:end] == "b"
    assert lines.position(start) == (2, 0)
    # `x` is on the parser's line 2 at column 6 (characters); LSP column 6 (the emoji is 2 units).
    assert lines.span_range(Span(2, 6, 2, 7)) == ((1, 6), (1, 7))


def test_out_of_range_positions_are_clamped() -> None:
    lines = LineIndex("ab\n🦾c")
    assert lines.offset(-1, 5) == 0
    assert lines.offset(0, 99) == 2
    assert lines.offset(1, 1) == 3  # inside the surrogate pair: the character's start
    assert lines.offset(9, 0) == len("ab\n🦾c")
    assert lines.offset_of_point(1, 99) == 2
    assert lines.offset_of_point(99, 1) == len("ab\n🦾c")


# --- names -------------------------------------------------------------------------------


def test_every_library_file_indexes_each_name_it_reads() -> None:
    for path in sorted(LIBRARY.glob("*.hier")):
        text = path.read_text()
        analysis = analyse_text(text)
        assert analysis.document is not None and analysis.hierarchy is not None
        index = build_index(analysis.document, LineIndex(text))
        h = analysis.hierarchy
        assert set(index.definitions) == set(h.names)
        for occurrence in index.occurrences:
            assert text[occurrence.start : occurrence.end] == occurrence.name
        reads = sum(len(m.sources) for m in h.modules) + 1  # and the output
        reads += sum(1 for m in h.modules if m.label is not None and m.label.kind == "detect")
        reads += len([r for r in (h.reuse.rules if h.reuse else ()) if r.old != "*"])
        assert len(index.occurrences) == len(h.names) + reads, path.name


@pytest.mark.parametrize("name", sorted(KEYWORDS) + ["1st", "a-b", "é", "", "a b"])
def test_rename_refuses(name: str) -> None:
    text = (LIBRARY / "lift.hier").read_text()
    analysis = analyse_text(text)
    assert analysis.document is not None
    index = build_index(analysis.document, LineIndex(text))
    with pytest.raises(RenameError):
        rename_edits(index, "Arm", name)


def test_declarations_of_a_text_that_does_not_parse() -> None:
    text = "hierarchy x {\n  input Lang : text(\n  module A : point2d <- Lang, B@label ~\n"
    assert analyse_text(text).document is None
    found = declarations(text)
    assert [(d.name, d.kind, d.type, d.line, d.sources) for d in found] == [
        ("Lang", "input", "text", 1, ()),
        ("A", "module", "point2d", 2, ("Lang", "B")),
    ]


def test_strings_and_comments_are_not_code() -> None:
    assert blank_strings_and_comments('a "b # \\" <-" c # d') == ('a "         " c ', True)
    assert blank_strings_and_comments('x "open') == ('x "    ', True)
    assert blank_strings_and_comments("x <- y") == ("x <- y", False)


def test_completion_over_several_lines_of_one_item() -> None:
    text = (LIBRARY / "lift.hier").read_text()
    text = text.replace(
        "  output CTRL", "  module Spot : point2d\n    <- Image@label,\n    \n  output CTRL"
    )
    offset = text.index("<- Image@label,\n    ") + len("<- Image@label,\n    ")
    found = [c.label for c in complete(text, offset)]
    assert "Image" not in found and "Lang" in found and "Spot" not in found


def test_the_tables_name_every_type_and_label_kind() -> None:
    assert tuple(TYPE_FORMS["input"]) == INPUT_TYPES
    assert tuple(TYPE_FORMS["module"]) == MODULE_TYPES
    assert tuple(LABEL_FORMS) == LABEL_KINDS


def test_parent_names_come_from_the_folder(tmp_path: Path) -> None:
    for name in ("lift", "stack", "stack_dist"):
        (tmp_path / f"{name}.hier").write_text((LIBRARY / f"{name}.hier").read_text())
    text = (LIBRARY / "stack_dist.hier").read_text()
    offset = text.index("parent ") + len("parent ")
    assert [c.label for c in complete(text, offset, tmp_path, "stack_dist")] == ["lift", "stack"]
    offset = text.index("reuse from ") + len("reuse from ")
    assert [c.label for c in complete(text, offset, tmp_path, "stack_dist")] == ["stack", "lift"]


# --- the TextMate grammar and the VS Code extension -------------------------------------


def _patterns(node: object) -> list[str]:
    found: list[str] = []
    if isinstance(node, dict):
        for key, value in node.items():
            if key in ("match", "begin", "end") and isinstance(value, str):
                found.append(value)
            else:
                found.extend(_patterns(value))
    elif isinstance(node, list):
        for value in node:
            found.extend(_patterns(value))
    return found


def _scopes(grammar: dict, line: str) -> tuple[dict[str, str], set[int]]:
    """A plain TextMate-style pass over one line: the first pattern that matches earliest wins.
    Returns the scope of each matched piece of text (captures included), and the columns
    that some pattern matched."""
    repository = grammar["repository"]

    def flat(patterns: list[dict]) -> list[dict]:
        out = []
        for pattern in patterns:
            if "include" in pattern:
                out.extend(flat([repository[pattern["include"][1:]]]))
            elif "patterns" in pattern and "match" not in pattern and "begin" not in pattern:
                out.extend(flat(pattern["patterns"]))
            else:
                out.append(pattern)
        return out

    patterns = flat(grammar["patterns"])
    scopes: dict[str, str] = {}
    covered: set[int] = set()
    position = 0
    while position < len(line):
        best = None
        for pattern in patterns:
            regex = re.compile(pattern.get("match") or pattern["begin"])
            found = regex.search(line, position)
            if (
                found
                and found.end() > found.start()
                and (best is None or found.start() < best[1].start())
            ):
                best = (pattern, found)
        if best is None:
            break
        pattern, found = best
        end = found.end()
        if "begin" in pattern:
            closing = re.compile(pattern["end"]).search(line, found.end())
            end = closing.end() if closing else len(line)
            scopes[line[found.start() : end]] = pattern["name"]
        else:
            if "name" in pattern:
                scopes[found.group()] = pattern["name"]
            for group, capture in pattern.get("captures", {}).items():
                if found.group(int(group)):
                    scopes[found.group(int(group))] = capture["name"]
        covered.update(range(found.start(), end))
        position = end
    return scopes, covered


def test_the_grammar_is_valid_and_highlights_a_module_line() -> None:
    grammar = json.loads((EDITORS / "hier.tmLanguage.json").read_text())
    assert grammar["scopeName"] == "source.hier"
    for pattern in _patterns(grammar):
        re.compile(pattern)  # the Oniguruma subset it uses is also Python's
    for include in re.findall(r'"include": "#([^"]+)"', json.dumps(grammar)):
        assert include in grammar["repository"]
    scopes, _ = _scopes(
        grammar,
        '  module TopLoc : point2d <- Image@label, Top ~ detect(Top)  # "where" it is',
    )
    assert scopes["module"].startswith("keyword.declaration")
    assert scopes["TopLoc"].startswith("entity.name.function")
    assert scopes["point2d"] == "support.type.hier"
    assert scopes["<-"] == "keyword.operator.sources.hier"
    assert scopes["label"] == "storage.modifier.focus.hier"
    assert scopes["detect"] == "support.function.label.hier"
    assert scopes['# "where" it is'].startswith("comment.line")
    scopes, _ = _scopes(grammar, '  instruction "pick the {object} # not a comment"')
    assert scopes['"pick the {object} # not a comment"'] == "string.quoted.double.hier"
    scopes, _ = _scopes(grammar, "    RedLoc -> TopLoc finetune")
    assert scopes["finetune"] == "constant.language.mode.hier"
    assert scopes["->"] == "keyword.operator.rename.hier"


def test_every_library_line_is_highlighted_without_gaps_in_code() -> None:
    grammar = json.loads((EDITORS / "hier.tmLanguage.json").read_text())
    for path in sorted(LIBRARY.glob("*.hier")):
        for line in path.read_text().splitlines():
            _, covered = _scopes(grammar, line)
            gaps = [i for i, char in enumerate(line) if not char.isspace() and i not in covered]
            assert not gaps, (path.name, line)


def test_the_vscode_extension_starts_automa_lsp() -> None:
    folder = EDITORS / "vscode"
    manifest = json.loads((folder / "package.json").read_text())
    (language,) = manifest["contributes"]["languages"]
    assert language["id"] == "hier" and language["extensions"] == [".hier"]
    assert (folder / language["configuration"]).is_file()
    json.loads((folder / language["configuration"]).read_text())
    (grammar,) = manifest["contributes"]["grammars"]
    assert (folder / grammar["path"]).resolve() == (EDITORS / "hier.tmLanguage.json").resolve()
    assert grammar["scopeName"] == "source.hier"
    settings = manifest["contributes"]["configuration"]["properties"]
    assert settings["automa.server.command"]["default"] == "automa"
    assert settings["automa.server.args"]["default"] == ["lsp", "--stdio"]
    main = (folder / manifest["main"]).read_text()
    assert "vscode-languageclient/node" in main and "automa.server" in main
    assert "vscode-languageclient" in manifest["dependencies"]
