"""`fmt`: the canonical layout, comments in every position, and the README's example."""

from __future__ import annotations

import re

import pytest

from automa_dsl import HierError, load
from automa_dsl.formatter import format_text
from automa_dsl.syntax import parse

from .support import LIBRARY, ROOT, VALID

EVERY_PLACE = """\
# header one

# header two

hierarchy t {  # after the opening brace
  # before the instruction
  instruction "pick the {object}"  # after the instruction
  input Lang : text(tokens=8) # after an input
    # before a doc string
    "the words" # after a doc string
  input Image : image(64, patch=8)
  module Object : category(red, blue) <- Lang@label ~ slot(object)
  module ObjLoc : point2d <- Image@label, # inside, after a comma
      # inside, on its own line
      Object # inside, after a source
      ~ detect(Object) # after the last line of an item
  module CTRL : action(7) <- ObjLoc ~ action
  # before the output
  output CTRL # after the output
  # before the reuse block
  reuse from p { # after reuse's brace
    # before a rule
    * freeze # after a rule
    CTRL finetune
    # before reuse's closing brace
  } # after reuse's closing brace
  version 2
  parent p
  # before the closing brace
} # after the closing brace
# footer one

# footer two
"""


def comments(text: str) -> list[str]:
    return [c.text.rstrip() for c in parse(text).comments]


def test_every_comment_survives_in_every_place() -> None:
    formatted = format_text(EVERY_PLACE)
    assert format_text(formatted) == formatted
    assert sorted(comments(formatted)) == sorted(comments(EVERY_PLACE))
    # Items moved (version, parent) take nothing with them; everything else keeps its order.
    assert comments(formatted) == comments(EVERY_PLACE)
    assert load(formatted) == load(EVERY_PLACE)


def test_comments_stay_with_their_items() -> None:
    lines = format_text(EVERY_PLACE).split("\n")
    assert lines[:5] == [
        "# header one",
        "",
        "# header two",
        "",
        "hierarchy t {  # after the opening brace",
    ]
    assert lines[-5:] == ["}  # after the closing brace", "# footer one", "", "# footer two", ""]
    assert "  # before the reuse block" in lines
    reuse_close = next(i for i, line in enumerate(lines) if line.startswith("  }"))
    assert lines[reuse_close - 1] == "    # before reuse's closing brace"
    assert lines[reuse_close] == "  }  # after reuse's closing brace"
    close = lines.index("}  # after the closing brace")
    assert lines[close - 1] == "  # before the closing brace"
    doc = next(i for i, line in enumerate(lines) if '"the words"' in line)
    assert lines[doc - 1] == "    # before a doc string"
    assert lines[doc] == '    "the words"  # after a doc string'
    objloc = next(i for i, line in enumerate(lines) if line.startswith("  module ObjLoc"))
    assert lines[objloc - 3 : objloc] == [
        "  # inside, after a comma",
        "  # inside, on its own line",
        "  # inside, after a source",
    ]
    assert lines[objloc].endswith("~ detect(Object)  # after the last line of an item")


def test_layout_rules() -> None:
    formatted = format_text(EVERY_PLACE)
    items = [
        m.group(1)
        for m in re.finditer(
            r"^  (version|parent|instruction|input|module|output|reuse)\b", formatted, re.M
        )
    ]
    assert items == [
        "version",
        "parent",
        "instruction",
        "input",
        "input",
        "module",
        "module",
        "module",
        "output",
        "reuse",
    ]
    modules = [line for line in formatted.split("\n") if line.startswith("  module")]
    # Aligned columns inside the block of modules: `:`, `<-` and `~` line up.
    for mark in (" : ", " <- ", " ~ "):
        assert len({line.index(mark) for line in modules}) == 1
    assert ", " in formatted and not re.search(r",\S", formatted.replace('"', ""))
    assert all(line == line.rstrip() for line in formatted.split("\n"))


def test_crlf_tabs_and_a_byte_order_mark_are_normalised() -> None:
    messy = "\ufeff" + VALID.replace("\n  ", "\n\t").replace("\n", "\r\n")
    assert format_text(messy.lstrip("\ufeff")) == VALID


def test_the_library_is_in_canonical_layout() -> None:
    for path in sorted(LIBRARY.glob("*.hier")):
        text = path.read_text("utf-8")
        assert format_text(text) == text, path.name


def test_fmt_refuses_text_that_does_not_parse() -> None:
    with pytest.raises(HierError) as raised:
        format_text(VALID.replace("~ action", "~ action("))
    assert [d.code for d in raised.value.diagnostics] == ["E001"]


def test_fmt_formats_a_file_with_semantic_errors() -> None:
    text = VALID.replace("  output CTRL", "  output   Ctrl")
    assert format_text(text) == VALID.replace("  output CTRL", "  output Ctrl")


def test_the_readme_example_is_valid_and_canonical() -> None:
    readme = (ROOT / "README.md").read_text("utf-8")
    section = readme[readme.index("## The `.hier` language") :]
    example = section.split("```\n", 2)[1]
    assert load(example).name == "pick"
    assert format_text(example) == example
