"""The language server over stdio: every feature, asserted on real JSON-RPC answers."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from automa_dsl import analyse_text
from automa_dsl.formatter import format_text

from .client import LIBRARY, Client, ServerError, find, position_of, uri_of
from .conftest import CAPABILITIES
from .support import apply, expected, published

STACK_DIST = (LIBRARY / "stack_dist.hier").read_text()
URI = uri_of(LIBRARY / "stack_dist.hier")

BROKEN = STACK_DIST.replace("<- Image@label, Top ", "<- Image@label, Topp ").replace(
    "~ detect(Bottom)", "~ detect(Arm)"
)
# A second input on the line of the first, after a doc string with characters outside ASCII
# (one of them two UTF-16 units long), so that columns after it differ in every encoding.
NON_ASCII = STACK_DIST.replace(
    "  input EE    : vector(7)\n",
    '  input EE    : vector(7) "Hand pose, in métres 🦾"'
    " module Extra : point2d <- Imag ~ field(x)\n",
)


def uri(name: str) -> str:
    return f"file:///tmp/automa-lsp-tests/{name}.hier"


def labels(result: dict) -> list[str]:
    return [item["label"] for item in result["items"]]


# --- diagnostics -------------------------------------------------------------------


def test_a_library_file_has_no_diagnostics(server: Client) -> None:
    assert server.open(URI, STACK_DIST) == []


def test_diagnostics_match_the_check(server: Client) -> None:
    found = server.open(uri("broken"), BROKEN)
    check = analyse_text(BROKEN).diagnostics
    # `Top` is read by nothing now: a warning comes with the two errors.
    assert [(d["code"], d["severity"]) for d in found] == [("W102", 2), ("E102", 1), ("E203", 1)]
    assert published(found) == expected(BROKEN, check)
    for diagnostic, ours in zip(found, check, strict=True):
        assert diagnostic["source"] == "automa"
        assert diagnostic["message"] == f"{ours.message}\nhint: {ours.hint}"
        assert diagnostic["data"] == {"hint": ours.hint}
    assert found[1]["message"].endswith("hint: did you mean `Top`?")


def test_warnings_are_warnings(server: Client) -> None:
    text = STACK_DIST.replace("  input EE ", "  input Depth : vector(3)\n  input EE ")
    found = server.open(uri("warning"), text)
    assert [(d["code"], d["severity"]) for d in found] == [("W101", 2)]
    assert found[0]["range"] == {"start": find(text, "Depth"), "end": find(text, "Depth", 1, 5)}


def test_columns_are_utf16_on_lines_outside_ascii(server: Client) -> None:
    found = server.open(uri("non-ascii"), NON_ASCII)
    assert published(found) == expected(NON_ASCII, analyse_text(NON_ASCII).diagnostics)
    e102 = next(d for d in found if d["code"] == "E102")
    line = NON_ASCII.split("\n")[e102["range"]["start"]["line"]]
    # In characters `Imag` starts one column earlier than in UTF-16 code units (the emoji).
    assert e102["range"]["start"]["character"] == line.index("Imag") + 1
    assert e102["range"]["end"]["character"] - e102["range"]["start"]["character"] == 4


def test_syntax_errors_are_reported_per_item(server: Client) -> None:
    text = STACK_DIST.replace("~ slot(top)", "~ slot(top").replace("<- EE ", "<- EE,, ")
    found = server.open(uri("syntax"), text)
    assert [d["code"] for d in found] == ["E001", "E001"]
    assert published(found) == expected(text, analyse_text(text).diagnostics)


def test_incremental_changes_update_the_diagnostics(server: Client) -> None:
    name = uri("incremental")
    text = STACK_DIST
    assert server.open(name, text) == []
    start = find(text, "Top ", 1)  # the definition: `module Top    :`
    end = find(text, "Top ", 1, 3)
    edit = {"range": {"start": start, "end": end}, "text": "Upper"}
    found = server.change(name, 2, [edit])
    renamed = text.replace("module Top    :", "module Upper    :")
    assert found is not None and published(found) == expected(
        renamed, analyse_text(renamed).diagnostics
    )
    # The source `Top` and `detect(Top)` are undefined now, and `Upper` feeds nothing.
    assert [d["code"] for d in found] == ["W102", "E102", "E102"]
    undo = {"range": {"start": start, "end": find(text, "Top ", 1, 5)}, "text": "Top"}
    assert server.change(name, 3, [undo]) == []
    # Several changes in one notification apply one after the other; a full text replaces all.
    two = [
        {
            "range": {"start": {"line": 0, "character": 0}, "end": {"line": 0, "character": 0}},
            "text": "# a\n",
        },
        {
            "range": {"start": {"line": 0, "character": 0}, "end": {"line": 1, "character": 0}},
            "text": "",
        },
    ]
    assert server.change(name, 4, two) == []
    assert server.change(name, 5, [{"text": BROKEN}]) != []


def test_a_closed_document_is_cleared(server: Client) -> None:
    name = uri("closed")
    assert server.open(name, BROKEN) != []
    server.notify("textDocument/didClose", {"textDocument": {"uri": name}})
    assert server.wait_diagnostics(name, None) == []
    assert server.at("textDocument/hover", name, 0, 0) is None


# --- completion ----------------------------------------------------------------------


def complete_at(
    server: Client, name: str, text: str, needle: str, shift: int | None = None
) -> list[str]:
    server.open(name, text)
    position = find(text, needle, 1, len(needle) if shift is None else shift)
    return labels(server.at("textDocument/completion", name, **position))


def test_completion_of_sources(server: Client) -> None:
    # After `<-`: every input and module but the module itself and those that read it.
    assert complete_at(
        server, uri("c1"), STACK_DIST, "module TopLoc : point2d                            <- "
    ) == [
        "Lang",
        "Image",
        "EE",
        "Task",
        "Top",
        "Bottom",
        "BotLoc",
        "Arm",
    ]
    # After a comma: not what is listed already.
    found = complete_at(server, uri("c2"), STACK_DIST, "<- Task, ")
    assert "Task" not in found and "CTRL" not in found and "TopLoc" in found


def test_completion_on_a_half_typed_line(server: Client) -> None:
    text = STACK_DIST.replace("  output CTRL", "  module Grip : vector(1) <- EE, \n  output CTRL")
    assert analyse_text(text).document is None  # it does not parse
    found = complete_at(server, uri("c3"), text, "<- EE, ")
    assert found[:2] == ["Lang", "Image"] and "EE" not in found and "Grip" not in found
    text = STACK_DIST.replace("  output CTRL", "  module Grip : \n  output CTRL")
    assert complete_at(server, uri("c4"), text, "module Grip : ") == [
        "category",
        "point2d",
        "vector",
        "action",
        "latent",
    ]
    text = STACK_DIST.replace("  output CTRL", "  input Depth : \n  output CTRL")
    assert complete_at(server, uri("c5"), text, "input Depth : ") == ["text", "image", "vector"]


def test_completion_of_labels_and_detect(server: Client) -> None:
    text = STACK_DIST.replace(
        "  output CTRL", "  module Spot : point2d <- Image@label ~ \n  output CTRL"
    )
    assert complete_at(server, uri("c6"), text, "<- Image@label ~ ") == ["detect", "field"]
    text = STACK_DIST.replace(
        "  output CTRL", "  module Spot : point2d <- Image@label ~ detect(\n  output CTRL"
    )
    assert complete_at(server, uri("c7"), text, "~ detect(") == ["Task", "Top", "Bottom"]
    text = STACK_DIST.replace(
        "  output CTRL", "  module Col : category(a) <- Lang@label ~ slot(\n  output CTRL"
    )
    assert complete_at(server, uri("c8"), text, "~ slot(") == ["task", "top", "bottom"]


def test_completion_of_keywords_at_item_starts(server: Client) -> None:
    text = STACK_DIST.replace("  output CTRL", "  \n  output CTRL")
    found = complete_at(server, uri("c9"), text, "\n  \n", 3)
    # `version`, `parent`, `instruction`, `output` and `reuse` are given once, and are here.
    assert found == ["input", "module"]
    text = STACK_DIST.replace("  output CTRL\n", "  ou\n")
    assert complete_at(server, uri("c10"), text, "  ou") == ["input", "module", "output"]


def test_completion_inside_a_comment_or_string_is_empty(server: Client) -> None:
    assert complete_at(server, uri("c11"), STACK_DIST, "# per-colour ") == []
    assert complete_at(server, uri("c12"), STACK_DIST, '"Turns ') == []


def test_completion_in_reuse_rules_and_output(server: Client) -> None:
    assert complete_at(server, uri("c13"), STACK_DIST, "GreenLoc -> BotLoc ") == [
        "freeze",
        "finetune",
        "reinit",
    ]
    assert complete_at(server, uri("c14"), STACK_DIST, "output ") == ["CTRL"]


# --- hover -------------------------------------------------------------------------------


def hover_text(server: Client, name: str, text: str, needle: str, occurrence: int = 1) -> str:
    server.open(name, text)
    result = server.at("textDocument/hover", name, **find(text, needle, occurrence, 1))
    assert result is not None and result["contents"]["kind"] == "markdown"
    return result["contents"]["value"]


def test_hover_on_a_module(server: Client) -> None:
    value = hover_text(server, URI, STACK_DIST, "CTRL", 2)  # on `output CTRL`
    assert "module CTRL : action(7)" in value
    assert "**layer** 3" in value
    assert "`Task`, `TopLoc`, `BotLoc`, `Arm`" in value
    assert "**label** `action`" in value
    assert "Turns where the blocks are and where the hand is into the next motion." in value
    value = hover_text(server, URI, STACK_DIST, "TopLoc", 2)  # as a source of CTRL
    assert "module TopLoc : point2d" in value and "**layer** 2" in value
    assert "`Image@label`, `Top`" in value and "`detect(Top)`" in value
    assert "**read by** `CTRL`" in value


def test_hover_on_an_input(server: Client) -> None:
    value = hover_text(server, URI, STACK_DIST, "Image")
    assert "input Image : image(128, patch=16)" in value
    assert "**tokens** 64 (8 × 8 patches of 16 px)" in value
    assert "**tokens** 16" in hover_text(server, URI, STACK_DIST, "Lang@label")


def test_hover_in_a_file_with_errors(server: Client) -> None:
    # BROKEN does not check: the layer comes from the tree, the rest as written.
    value = hover_text(server, uri("broken"), BROKEN, "BotLoc")
    assert "module BotLoc : point2d" in value and "**layer** 2" in value


def test_hover_on_a_label_kind_and_nothing(server: Client) -> None:
    assert "`detect(MODULE)`" in hover_text(server, URI, STACK_DIST, "detect")
    server.open(URI, STACK_DIST)
    assert server.at("textDocument/hover", URI, **find(STACK_DIST, "# per-colour", 1, 4)) is None


# --- definition and references ---------------------------------------------------------


def at(text: str, needle: str, occurrence: int = 1) -> dict:
    start = find(text, needle, occurrence)
    end = position_of(text, 0)  # placeholder
    end = dict(start)
    end["character"] += len(needle)
    return {"start": start, "end": end}


def test_definition_from_every_kind_of_reference(server: Client) -> None:
    server.open(URI, STACK_DIST)
    definition_of_top = at(STACK_DIST, "Top ", 1)
    definition_of_top["end"]["character"] -= 1
    for needle in ("Image@label, Top ", "detect(Top)"):
        shift = needle.index("Top") + 1
        result = server.at("textDocument/definition", URI, **find(STACK_DIST, needle, 1, shift))
        assert result == {"uri": URI, "range": definition_of_top}, needle
    ctrl = server.at("textDocument/definition", URI, **find(STACK_DIST, "output CTRL", 1, 8))
    assert ctrl["range"]["start"] == find(STACK_DIST, "CTRL")
    rule = server.at("textDocument/definition", URI, **find(STACK_DIST, "-> BotLoc", 1, 4))
    assert rule["range"]["start"] == find(STACK_DIST, "BotLoc")
    name_rule = server.at("textDocument/definition", URI, **find(STACK_DIST, "Image   ", 1, 1))
    assert name_rule["range"]["start"] == find(STACK_DIST, "Image")
    assert server.at("textDocument/definition", URI, **find(STACK_DIST, "version", 1, 2)) is None


def test_references(server: Client) -> None:
    server.open(URI, STACK_DIST)
    position = find(STACK_DIST, "TopLoc", 2, 2)
    found = server.at(
        "textDocument/references", URI, **position, context={"includeDeclaration": True}
    )
    starts = [r["range"]["start"] for r in found]
    assert starts == [find(STACK_DIST, "TopLoc", n) for n in (1, 2, 3)]
    found = server.at(
        "textDocument/references", URI, **position, context={"includeDeclaration": False}
    )
    assert len(found) == 2
    image = server.at(
        "textDocument/references",
        URI,
        **find(STACK_DIST, "Image"),
        context={"includeDeclaration": True},
    )
    assert len(image) == 4  # the input, two sources and the `Image freeze` rule


def test_definition_in_the_parent_file(server: Client, tmp_path: Path) -> None:
    for name in ("stack", "stack_dist"):
        shutil.copy(LIBRARY / f"{name}.hier", tmp_path / f"{name}.hier")
    child = uri_of(tmp_path / "stack_dist.hier")
    parent_text = (LIBRARY / "stack.hier").read_text()
    server.open(child, STACK_DIST)
    result = server.at("textDocument/definition", child, **find(STACK_DIST, "parent stack", 1, 8))
    assert result["uri"] == uri_of(tmp_path / "stack.hier")
    assert result["range"]["start"] == find(parent_text, "stack {")
    result = server.at("textDocument/definition", child, **find(STACK_DIST, "RedLoc", 1, 1))
    assert result["range"]["start"] == find(parent_text, "RedLoc")


# --- rename ------------------------------------------------------------------------------


def test_prepare_rename(server: Client) -> None:
    server.open(URI, STACK_DIST)
    result = server.at("textDocument/prepareRename", URI, **find(STACK_DIST, "TopLoc", 2, 3))
    assert result == {"range": at(STACK_DIST, "TopLoc", 2), "placeholder": "TopLoc"}
    for needle in ("module", "point2d", "stack {", "finetune"):
        assert (
            server.at("textDocument/prepareRename", URI, **find(STACK_DIST, needle, 1, 1)) is None
        )


def test_rename_a_module_across_the_file(server: Client) -> None:
    server.open(URI, STACK_DIST)
    result = server.at(
        "textDocument/rename", URI, **find(STACK_DIST, "TopLoc", 2, 1), newName="TopSpot"
    )
    edits = result["changes"][URI]
    assert len(edits) == 3
    renamed = apply(STACK_DIST, edits)
    assert "TopLoc" not in renamed and "RedLoc   -> TopSpot finetune" in renamed
    assert analyse_text(renamed).ok


def test_rename_keeps_a_name_rule_pointing_at_the_parent(server: Client) -> None:
    server.open(URI, STACK_DIST)
    result = server.at("textDocument/rename", URI, **find(STACK_DIST, "Image"), newName="Camera")
    renamed = apply(STACK_DIST, result["changes"][URI])
    assert "Image -> Camera" in renamed and "<- Camera@label, Top" in renamed
    analysis = analyse_text(renamed)
    assert analysis.ok and analysis.hierarchy is not None
    rule = analysis.hierarchy.reuse.rules[-1]  # type: ignore[union-attr]
    assert (rule.old, rule.new, rule.mode) == ("Image", "Camera", "freeze")


@pytest.mark.parametrize(
    ("new_name", "reason"),
    [
        ("module", "keyword"),
        ("2fast", "not a valid name"),
        ("Top-Loc", "not a valid name"),
        ("Arm", "already defined"),
        ("", "not a valid name"),
    ],
)
def test_rename_refuses_bad_names(server: Client, new_name: str, reason: str) -> None:
    server.open(URI, STACK_DIST)
    with pytest.raises(ServerError) as error:
        server.at("textDocument/rename", URI, **find(STACK_DIST, "TopLoc", 1, 1), newName=new_name)
    assert reason in str(error.value.message)


# --- formatting ----------------------------------------------------------------------


def formatting(server: Client, name: str) -> list:
    return server.request(
        "textDocument/formatting",
        {"textDocument": {"uri": name}, "options": {"tabSize": 2, "insertSpaces": True}},
    )


def test_formatting_is_one_whole_document_edit(server: Client) -> None:
    messy = STACK_DIST.replace(
        "  module Task   : category(stack)   ", "module Task:category(stack)"
    ).replace("<- Task, TopLoc, BotLoc, Arm", "<- Task,TopLoc,  BotLoc,Arm")
    name = uri("messy")
    server.open(name, messy)
    edits = formatting(server, name)
    assert len(edits) == 1
    assert edits[0]["range"]["start"] == {"line": 0, "character": 0}
    assert edits[0]["range"]["end"] == position_of(messy, len(messy))
    assert edits[0]["newText"] == format_text(messy) == STACK_DIST


def test_no_formatting_edit_when_formatted_or_broken(server: Client) -> None:
    server.open(URI, STACK_DIST)
    assert formatting(server, URI) == []
    name = uri("syntax-broken")
    server.open(name, STACK_DIST.replace("~ slot(top)", "~ slot(top"))
    assert formatting(server, name) == []


# --- more ---------------------------------------------------------------------------


def test_document_symbols_and_quick_fixes(server: Client) -> None:
    server.open(URI, STACK_DIST)
    found = server.request("textDocument/documentSymbol", {"textDocument": {"uri": URI}})
    assert [s["name"] for s in found][:4] == ["Lang", "Image", "EE", "Task"]
    diagnostics = server.open(uri("broken"), BROKEN)
    actions = server.request(
        "textDocument/codeAction",
        {
            "textDocument": {"uri": uri("broken")},
            "range": diagnostics[0]["range"],
            "context": {"diagnostics": diagnostics},
        },
    )
    assert [a["title"] for a in actions] == ["Change to `Top`"]  # E203 and W102 have none
    assert apply(BROKEN, actions[0]["edit"]["changes"][uri("broken")]).count("Topp") == 0


def test_requests_on_nothing_are_answered(server: Client) -> None:
    assert server.at("textDocument/hover", uri("never-opened"), 0, 0) is None
    server.open(uri("empty"), "")
    for method in ("textDocument/hover", "textDocument/definition", "textDocument/prepareRename"):
        assert server.at(method, uri("empty"), 10**6, 10**6) is None
    assert labels(server.at("textDocument/completion", uri("empty"), 0, 0)) == ["hierarchy"]


def test_utf8_positions_when_the_client_asks(tmp_path: Path) -> None:
    client = Client()
    try:
        result = client.initialize(
            {"general": {"positionEncodings": ["utf-8", "utf-16"]}, **CAPABILITIES}
        )
        assert result["capabilities"]["positionEncoding"] == "utf-8"
        found = client.open(uri("utf8"), NON_ASCII)
        e102 = next(d for d in found if d["code"] == "E102")
        line = NON_ASCII.split("\n")[e102["range"]["start"]["line"]]
        column = len(line[: line.index("Imag")].encode("utf-8"))
        assert e102["range"]["start"]["character"] == column
        assert client.shutdown() == 0
    finally:
        client.kill()


def test_exit_without_shutdown_is_status_1() -> None:
    client = Client()
    try:
        client.initialize()
        client.notify("exit", None)
        assert client.process.wait(20) == 1
    finally:
        client.kill()
