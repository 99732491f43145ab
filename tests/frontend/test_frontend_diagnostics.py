"""One test per diagnostic code of the language's section 4: code, line, column and hint."""

from __future__ import annotations

from automa_dsl import HierError, load
from automa_dsl.diagnostics import render
from automa_dsl.loader import analyse_bytes
from automa_dsl.syntax import MAX_SOURCE_BYTES

from .support import VALID, analysis, diagnostics, edit, only, place


def test_the_base_text_is_valid_and_canonical() -> None:
    result = analysis(VALID)
    assert result.ok and result.diagnostics == []
    from automa_dsl.formatter import format_text

    assert format_text(VALID) == VALID


# --- E001 syntax errors ------------------------------------------------------------


def test_e001_missing_comma_between_sources() -> None:
    text = edit(VALID, "<- ObjLoc, Arm ", "<- ObjLoc Arm ")
    found = only(text, "E001")
    assert (found.line, found.column) == place(text, "module CTRL", "Arm")
    assert "found `Arm`" in found.message
    assert found.hint == "separate sources with `,`"


def test_e001_unclosed_parenthesis_points_where_the_paren_belongs() -> None:
    text = edit(VALID, "~ detect(Object)", "~ detect(Object")
    found = only(text, "E001")
    line, column = place(text, "module ObjLoc", "detect(Object")
    # Just after `Object`, not at the next line's `module`.
    assert (found.line, found.column) == (line, column + len("detect(Object"))
    assert found.message == "expected `)`, found `module` on line 12"


def test_e001_misspelt_item_keyword_suggests_the_keyword() -> None:
    text = edit(VALID, "  module Arm ", "  modul Arm ")
    found = only(text, "E001")
    assert (found.line, found.column) == place(text, "modul Arm", "modul")
    assert found.hint == "did you mean `module`?"


def test_e001_misspelt_hierarchy_keyword() -> None:
    text = edit(VALID, "hierarchy pick {", "hierachy pick {")
    found = only(text, "E001")
    assert (found.line, found.column) == (2, 1)
    assert found.hint == "did you mean `hierarchy`?"


def test_e001_unterminated_string() -> None:
    text = edit(VALID, '"pick the {object}"', '"pick the {object}')
    found = only(text, "E001")
    assert (found.line, found.column) == place(text, "instruction", '"')
    assert found.message == "unterminated string"
    assert "same line" in (found.hint or "")


def test_e001_unknown_escape_in_a_string() -> None:
    text = edit(VALID, '"pick the {object}"', '"pick the \\q {object}"')
    found = only(text, "E001")
    assert (found.line, found.column) == place(text, "instruction", "\\q")
    assert "`\\q`" in found.message


def test_e001_unknown_type_suggests_a_close_name() -> None:
    text = edit(VALID, ": category(red, blue)", ": categroy(red, blue)")
    found = only(text, "E001")
    assert (found.line, found.column) == place(text, "module Object", "categroy")
    assert found.hint == "did you mean `category`?"


def test_e001_a_number_too_large_is_an_error_not_a_crash() -> None:
    text = edit(VALID, "vector(7)  ", "vector(" + "9" * 5000 + ")  ")
    found = only(text, "E001")
    assert (found.line, found.column) == place(text, "module Arm", "9")
    assert "too large" in found.message


def test_e001_invalid_utf8_names_the_byte_and_its_place() -> None:
    data = VALID.encode("utf-8").replace(b"pick the", b"pick \xff the")
    [found] = analyse_bytes(data, "x.hier").diagnostics
    line, column = place(VALID, "instruction", "pick the")
    assert (found.code, found.line, found.column) == ("E001", line, column + len("pick "))
    assert "0xff" in found.message


def test_e001_a_file_over_the_size_limit_gets_one_clear_error() -> None:
    text = VALID + "#" * MAX_SOURCE_BYTES
    found = only(text, "E001")
    assert (found.line, found.column) == (1, 1)
    assert "limit" in found.message


def test_e001_reports_each_broken_item_and_no_cascade() -> None:
    text = edit(VALID, ": category(red, blue)", ": category(red blue)")
    text = edit(text, "~ detect(Object)", "~ detect(Object")
    text = edit(text, "  output CTRL", "  output CTRL CTRL")
    line, column = place(text, "module ObjLoc", "detect(Object")
    found = [(d.code, d.line, d.column) for d in diagnostics(text)]
    assert found == [
        ("E001", *place(text, "module Object", "blue")),
        ("E001", line, column + len("detect(Object")),
        ("E001", *place(text, "output", "CTRL", occurrence=2)),
    ]


def test_e001_missing_brace_after_the_name_points_after_the_name() -> None:
    text = edit(VALID, "hierarchy pick {", "hierarchy pick")
    found = only(text, "E001")
    line, column = place(text, "hierarchy pick", "pick")
    assert (found.line, found.column) == (line, column + len("pick"))
    assert found.message == "expected `{`, found `version` on line 3"


def test_e001_missing_closing_brace() -> None:
    text = VALID.replace("\n}\n", "\n")
    found = only(text, "E001")
    assert (found.line, found.column) == place(text, "output CTRL", "CTRL")[:1] + (14,)
    assert found.hint == "close the hierarchy block with `}`"


def test_e001_text_after_the_block() -> None:
    text = VALID + "}\n"
    found = only(text, "E001")
    assert (found.line, found.column) == (17, 1)
    assert found.hint == "the hierarchy's block ended on line 16; move this inside it or remove it"


# --- names ---------------------------------------------------------------------------


def test_e101_a_name_defined_twice() -> None:
    text = edit(
        VALID, "  input EE    : vector(7)", "  input EE    : vector(7)\n  input Lang : vector(3)"
    )
    found = only(text, "E101")
    assert (found.line, found.column) == place(text, "input Lang : vector(3)", "Lang")
    assert found.hint == "the first definition is on line 6; rename one of them"


def test_e101_a_module_may_not_reuse_an_input_name() -> None:
    text = edit(VALID, "module Arm    : vector(7)", "module EE     : vector(7)")
    text = edit(text, "<- ObjLoc, Arm ", "<- ObjLoc, EE  ")
    codes = [(d.code, d.line, d.column) for d in diagnostics(text)]
    assert ("E101", *place(text, "module EE", "EE")) in codes
    # The second definition adds no edges, so no false cycle (EE <- EE) is reported.
    assert all(code != "E301" for code, _, _ in codes)


def test_e102_undefined_source_suggests_a_close_name() -> None:
    text = edit(VALID, "<- Image@label, Object ", "<- Image@label, Objet  ")
    found = only(text, "E102")
    assert (found.line, found.column) == place(text, "module ObjLoc", "Objet")
    assert found.hint == "did you mean `Object`?"


def test_e102_undefined_output() -> None:
    text = edit(VALID, "  output CTRL", "  output Ctrl")
    found = only(text, "E102")
    assert (found.line, found.column) == place(text, "output Ctrl", "Ctrl")
    assert found.hint == "did you mean `CTRL`?"


def test_e102_undefined_label_argument() -> None:
    text = edit(VALID, "~ detect(Object)", "~ detect(Objects)")
    found = only(text, "E102")
    assert (found.line, found.column) == place(text, "module ObjLoc", "Objects")
    assert found.hint == "did you mean `Object`?"


def test_e102_undefined_reuse_name() -> None:
    text = edit(VALID, "  version 1\n", "  version 1\n  parent lift\n")
    text = edit(
        text,
        "  output CTRL\n",
        "  output CTRL\n\n  reuse from lift {\n    RedLoc -> ObjLc finetune\n  }\n",
    )
    found = only(text, "E102")
    assert (found.line, found.column) == place(text, "RedLoc ->", "ObjLc")
    assert found.hint == "did you mean `ObjLoc`?"


def test_e103_keyword_as_a_name() -> None:
    text = edit(VALID, "  input EE    : vector(7)", "  input output : vector(7)")
    text = edit(text, "<- EE ", "<- Lang ")
    found = only(text, "E103")
    assert (found.line, found.column) == place(text, "input output", "output")
    assert found.hint == "rename it, e.g. `Output`"


def test_e103_keyword_as_a_source_keeps_checking_the_rest() -> None:
    text = edit(VALID, "<- EE ", "<- input ")
    found = [(d.code, d.line, d.column) for d in diagnostics(text)]
    assert found[0] == ("E103", *place(text, "module Arm", "input"))


# --- labels, focus, types ---------------------------------------------------------------


def test_e201_label_kind_not_allowed_for_the_type() -> None:
    text = edit(VALID, "~ field(eef)", "~ slot(object)")
    found = only(text, "E201")
    assert (found.line, found.column) == place(text, "module Arm", "~")
    assert found.hint == "use `field` for a vector"


def test_e201_a_latent_module_has_no_label() -> None:
    text = edit(VALID, ": vector(7)           <- EE", ": latent              <- EE")
    found = only(text, "E201")
    assert (found.line, found.column) == place(text, "module Arm", "~")
    assert found.hint == "a `latent` module has no head; drop the label"


def test_e202_slot_not_in_the_instruction() -> None:
    text = edit(VALID, "~ slot(object)", "~ slot(objet)")
    found = only(text, "E202")
    assert (found.line, found.column) == place(text, "module Object", "objet")
    assert found.hint == "did you mean `object`?"


def test_e203_detect_names_a_module_that_is_not_a_category() -> None:
    text = edit(VALID, "~ detect(Object)", "~ detect(Arm)   ")
    found = only(text, "E203")
    assert (found.line, found.column) == place(text, "module ObjLoc", "Arm")
    assert found.hint == "the category modules are `Object`"


def test_e204_image_focus_on_a_module_that_is_not_point2d() -> None:
    text = edit(VALID, "<- Lang@label ", "<- Image@label")
    found = only(text, "E204")
    line, column = place(text, "module Object", "Image@label")
    assert (found.line, found.column) == (line, column + len("Image@"))
    assert found.hint == "drop `@label`, or make `Object` a `point2d` module"


def test_e204_focus_on_a_vector_input() -> None:
    text = edit(VALID, "<- EE    ", "<- EE@label")
    found = only(text, "E204")
    line, column = place(text, "module Arm", "EE@label")
    assert (found.line, found.column) == (line, column + len("EE@"))
    assert found.hint == "drop `@label`"


def test_e205_patch_that_does_not_divide_the_image() -> None:
    text = edit(VALID, "image(64, patch=8)", "image(64, patch=7)")
    found = only(text, "E205")
    assert (found.line, found.column) == place(text, "input Image", "image")
    assert found.hint == "use a patch that divides both, e.g. `patch=8`"


def test_e205_repeated_and_empty_categories_and_zero_width() -> None:
    text = edit(VALID, "category(red, blue)", "category(red, red) ")
    found = only(text, "E205")
    assert (found.line, found.column) == place(text, "module Object", "category")
    assert "`red` is listed twice" in found.message
    text = edit(VALID, "category(red, blue)", "category()         ")
    assert only(text, "E205").hint == "list the classes, e.g. `category(red, green)`"
    text = edit(VALID, "input EE    : vector(7)", "input EE    : vector(0)")
    found = only(text, "E205")
    assert (found.line, found.column) == place(text, "input EE", "vector")


# --- graph ---------------------------------------------------------------------------


def test_e301_cycle_points_at_the_source_that_closes_it() -> None:
    text = edit(VALID, "<- Lang@label ", "<- Lang@label, CTRL")
    found = only(text, "E301")
    assert (found.line, found.column) == place(text, "module Object", "CTRL")
    assert found.message == "the sources form a cycle: `Object` -> `ObjLoc` -> `CTRL` -> `Object`"


def test_e301_a_module_that_attends_to_itself() -> None:
    text = edit(VALID, "<- EE  ", "<- Arm ")
    codes = [(d.code, d.line, d.column) for d in diagnostics(text)]
    assert codes[0] == ("E301", *place(text, "module Arm", "Arm", occurrence=2))


def test_e302_output_that_is_not_an_action() -> None:
    text = edit(VALID, "  output CTRL", "  output Arm")
    found = [d for d in diagnostics(text) if d.severity == "error"]
    assert [(d.code, d.line, d.column) for d in found] == [
        ("E302", *place(text, "output Arm", "Arm"))
    ]
    assert found[0].hint == "output `CTRL` instead"


def test_e302_no_output() -> None:
    text = edit(VALID, "\n  output CTRL\n", "\n")
    found = [d for d in diagnostics(text) if d.severity == "error"]
    assert [(d.code, d.line, d.column) for d in found] == [("E302", 2, 11)]
    assert found[0].hint == "add `output CTRL`"


def test_e303_module_without_sources() -> None:
    text = edit(VALID, "<- EE                  ~ field(eef)", "~ field(eef)")
    found = [d for d in diagnostics(text) if d.severity == "error"]
    assert [(d.code, d.line, d.column) for d in found] == [
        ("E303", *place(text, "module Arm", "Arm"))
    ]


# --- reuse ---------------------------------------------------------------------------

REUSE = """
  reuse from lift {
    RedLoc -> ObjLoc finetune
    Image            freeze
  }
"""


def test_e401_reuse_from_a_hierarchy_that_is_not_the_parent() -> None:
    text = edit(VALID, "  version 1\n", "  version 1\n  parent stack\n")
    text = edit(text, "  output CTRL\n", "  output CTRL\n" + REUSE)
    found = only(text, "E401")
    assert (found.line, found.column) == place(text, "reuse from", "lift")
    assert found.hint == "write `reuse from stack`"


def test_e401_reuse_without_a_parent() -> None:
    text = edit(VALID, "  output CTRL\n", "  output CTRL\n" + REUSE)
    found = only(text, "E401")
    assert found.hint == "add `parent lift`"


def test_e402_two_old_names_map_to_one_new_name() -> None:
    text = edit(VALID, "  version 1\n", "  version 1\n  parent lift\n")
    rules = REUSE.replace("Image            freeze", "GreenLoc -> ObjLoc freeze")
    text = edit(text, "  output CTRL\n", "  output CTRL\n" + rules)
    found = only(text, "E402")
    assert (found.line, found.column) == place(text, "GreenLoc ->", "ObjLoc")
    assert "`RedLoc` and `GreenLoc`" in found.message


def test_e402_does_not_depend_on_the_order_of_the_rules() -> None:
    text = edit(VALID, "  version 1\n", "  version 1\n  parent lift\n")
    rules = REUSE.replace("Image            freeze", "ObjLoc freeze").replace(
        "RedLoc -> ObjLoc finetune", "Arm finetune"
    )
    rules = rules.replace("Arm finetune", "RedLoc -> ObjLoc finetune\n    Arm finetune")
    text = edit(text, "  output CTRL\n", "  output CTRL\n" + rules)
    found = only(text, "E402")
    assert (found.line, found.column) == place(text, "ObjLoc freeze", "ObjLoc")


# --- warnings --------------------------------------------------------------------------


def test_w101_an_input_nobody_attends_to_is_a_warning() -> None:
    text = edit(
        VALID, "  input EE    : vector(7)", "  input EE    : vector(7)\n  input Depth : vector(3)"
    )
    result = analysis(text)
    assert result.ok
    [found] = result.diagnostics
    assert (found.code, found.severity) == ("W101", "warning")
    assert (found.line, found.column) == place(text, "input Depth", "Depth")
    assert load(text).name == "pick"


def test_w102_a_module_that_feeds_nothing_is_a_warning() -> None:
    text = edit(VALID, "<- ObjLoc, Arm ", "<- ObjLoc      ")
    result = analysis(text)
    assert result.ok
    [found] = result.diagnostics
    assert (found.code, found.severity) == ("W102", "warning")
    assert (found.line, found.column) == place(text, "module Arm", "Arm")


# --- the raised error and its rendering ---------------------------------------------------


def test_load_raises_one_exception_type_with_every_error() -> None:
    text = edit(VALID, "~ slot(object)", "~ slot(objet)")
    text = edit(text, "  output CTRL", "  output Ctrl")
    try:
        load(text)
    except HierError as error:
        assert [d.code for d in error.errors] == ["E202", "E102"]
        line, column = place(text, "module Object", "objet")
        assert str(error).split("\n")[0].startswith(f"<text>:{line}:{column}: error[E202]: ")
    else:  # pragma: no cover - the text is invalid
        raise AssertionError("load accepted an invalid hierarchy")


def test_render_shows_the_line_a_caret_and_the_hint() -> None:
    text = edit(VALID, "<- Image@label, Object ", "<- Image@label, Objet  ")
    found = only(text, "E102")
    shown = render(found, text).split("\n")
    line, column = place(text, "module ObjLoc", "Objet")
    assert shown[0] == f"test.hier:{line}:{column}: error[E102]: source `Objet` is not defined"
    assert shown[2] == f"{line} | " + text.split("\n")[line - 1]
    assert shown[3] == " " * len(str(line)) + " | " + " " * (column - 1) + "^^^^^"
    assert shown[4] == "  = hint: did you mean `Object`?"


def test_render_makes_control_characters_harmless() -> None:
    text = edit(VALID, '"pick the {object}"', '"pick \x1b[2J the {object}"')
    text = edit(text, "  output CTRL", "  output Ctrl")
    found = only(text, "E102")
    assert "\x1b" not in render(found, "\x1b[2J" + text)
