"""`automa diff`: every op/what pair of the spec, renames, and what is no difference."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import pytest

from automa_dsl import load
from automa_dsl.semantic_diff import OPS, WHATS, diff, find_renames, render
from tests.diff.conftest import BASE, LIBRARY, Result, edit

Record = dict[str, object]


def records(a: str, b: str) -> list[Record]:
    """The `--json` records of diffing two texts (through the library)."""
    return [change.to_json() for change in diff(load(a), load(b))]


def rec(op: str, what: str, name: str, old: object = None, new: object = None) -> Record:
    return {"op": op, "what": what, "name": name, "old": old, "new": new}


# Each case: an edit of BASE and exactly the records it must produce.
CASES: list[tuple[str, str, str, list[Record]]] = [
    (
        "added input",
        "  input EE    : vector(7)  # the hand\n",
        "  input EE    : vector(7)  # the hand\n  input Depth : image(64, patch=16)\n",
        [rec("added", "input", "Depth", None, "image(64, patch=16)")],
    ),
    (
        "removed input",
        "  input Lang  : text(tokens=8)\n",
        "  input Lang  : text(tokens=8)\n  input Spare : vector(3)\n",
        [],  # filled in reverse below
    ),
    (
        "changed input (doc)",
        "  input EE    : vector(7)  # the hand\n",
        '  input EE    : vector(7)  # the hand\n    "End-effector pose."\n',
        [rec("changed", "input", "EE", None, "End-effector pose.")],
    ),
    (
        "added module",
        "  output CTRL\n",
        "  module Aux : vector(2) <- EE ~ field(aux)\n\n  output CTRL\n",
        [rec("added", "module", "Aux", None, "vector(2) <- EE ~ field(aux)")],
    ),
    (
        "changed module (doc)",
        '    "Moves the hand to the object."\n',
        '    "Moves the hand to where the object is."\n',
        [
            rec(
                "changed",
                "module",
                "CTRL",
                "Moves the hand to the object.",
                "Moves the hand to where the object is.",
            )
        ],
    ),
    (
        "changed type (module)",
        "category(red, green) <-",
        "category(red, green, blue) <-",
        [rec("changed", "type", "Object", "category(red, green)", "category(red, green, blue)")],
    ),
    (
        "changed type (input)",
        "input Lang  : text(tokens=8)",
        "input Lang  : text(tokens=16)",
        [rec("changed", "type", "Lang", "text(tokens=8)", "text(tokens=16)")],
    ),
    (
        "added source",
        "<- EE                  ~ field",
        "<- EE, Lang            ~ field",
        [rec("added", "source", "Arm", None, "Lang")],
    ),
    (
        "removed source",
        "<- Object, ObjLoc, Arm ~ action",
        "<- ObjLoc, Arm ~ action",
        [rec("removed", "source", "CTRL", "Object", None)],
    ),
    (
        "changed source (focus)",
        "<- Lang@label          ~ slot(object)",
        "<- Lang                ~ slot(object)",
        [rec("changed", "source", "Object", "Lang@label", "Lang")],
    ),
    (
        "changed label",
        "~ field(robot0_eef_pose)",
        "~ field(robot0_joint_pos)",
        [rec("changed", "label", "Arm", "field(robot0_eef_pose)", "field(robot0_joint_pos)")],
    ),
    (
        "removed label",
        "<- EE                  ~ field(robot0_eef_pose)",
        "<- EE",
        [rec("removed", "label", "Arm", "field(robot0_eef_pose)", None)],
    ),
    (
        "changed output",
        "  output CTRL\n",
        "  module CTRL2 : action(7) <- Arm ~ action\n\n  output CTRL2\n",
        [
            rec("added", "module", "CTRL2", None, "action(7) <- Arm ~ action"),
            rec("changed", "output", "CTRL2", "CTRL", "CTRL2"),
        ],
    ),
    ("changed meta (version)", "version 2", "version 3", [rec("changed", "meta", "version", 2, 3)]),
    (
        "changed meta (instruction)",
        'instruction "pick the {object} block"',
        'instruction "pick up the {object} block"',
        [
            rec(
                "changed",
                "meta",
                "instruction",
                "pick the {object} block",
                "pick up the {object} block",
            )
        ],
    ),
    (
        "changed meta (name)",
        "hierarchy pick {",
        "hierarchy pick2 {",
        [rec("changed", "meta", "hierarchy", "pick", "pick2")],
    ),
    (
        "changed reuse (rule mode)",
        "    Image            freeze\n",
        "    Image            finetune\n",
        [rec("changed", "reuse", "Image", "Image freeze", "Image finetune")],
    ),
    (
        "added reuse rule",
        "    Image            freeze\n",
        "    Image            freeze\n    *                reinit\n",
        [rec("added", "reuse", "*", None, "* reinit")],
    ),
    (
        "removed reuse rule",
        "    RedLoc -> ObjLoc finetune\n",
        "",
        [rec("removed", "reuse", "ObjLoc", "RedLoc -> ObjLoc finetune", None)],
    ),
]


@pytest.mark.parametrize(("title", "old", "new", "expected"), CASES, ids=[c[0] for c in CASES])
def test_each_edit_gives_exactly_its_change(
    title: str, old: str, new: str, expected: list[Record]
) -> None:
    changed = edit(BASE, old, new)
    if title == "removed input":
        # The edit adds the input; diffing the other way round removes it.
        assert records(changed, BASE) == [rec("removed", "input", "Spare", "vector(3)", None)]
        return
    assert records(BASE, changed) == expected


def test_removed_module_and_label_added() -> None:
    without_arm = edit(
        BASE,
        "  module Arm    : vector(7)            <- EE                  ~ field(robot0_eef_pose)\n",
        "",
    )
    without_arm = edit(without_arm, "<- Object, ObjLoc, Arm ~ action", "<- Object, ObjLoc ~ action")
    assert records(BASE, without_arm) == [
        rec("removed", "module", "Arm", "vector(7) <- EE ~ field(robot0_eef_pose)", None),
        rec("removed", "source", "CTRL", "Arm", None),
    ]
    unlabelled = edit(BASE, "<- EE                  ~ field(robot0_eef_pose)", "<- EE")
    assert records(unlabelled, BASE) == [
        rec("added", "label", "Arm", None, "field(robot0_eef_pose)")
    ]


def test_parent_added_removed_changed() -> None:
    orphan = edit(BASE, "  parent lift\n", "")
    orphan = edit(
        orphan,
        "  reuse from lift {\n    RedLoc -> ObjLoc finetune\n    Image            freeze\n  }\n",
        "",
    )
    assert records(orphan, BASE) == [
        rec("added", "meta", "parent", None, "lift"),
        rec("added", "reuse", "from", None, "lift"),
        rec("added", "reuse", "ObjLoc", None, "RedLoc -> ObjLoc finetune"),
        rec("added", "reuse", "Image", None, "Image freeze"),
    ]
    assert records(BASE, orphan)[:2] == [
        rec("removed", "meta", "parent", "lift", None),
        rec("removed", "reuse", "from", "lift", None),
    ]
    moved = edit(edit(BASE, "parent lift", "parent stack"), "reuse from lift", "reuse from stack")
    assert records(BASE, moved) == [
        rec("changed", "meta", "parent", "lift", "stack"),
        rec("changed", "reuse", "from", "lift", "stack"),
    ]


def test_every_op_and_what_of_the_spec_is_produced() -> None:
    seen: set[tuple[object, object]] = set()
    for title, old, new, _expected in CASES:
        changed = edit(BASE, old, new)
        pair = (changed, BASE) if title == "removed input" else (BASE, changed)
        seen |= {(r["op"], r["what"]) for r in records(*pair)}
    renamed = BASE.replace("ObjLoc", "Where")
    seen |= {(r["op"], r["what"]) for r in records(BASE, renamed)}
    assert {what for _, what in seen} == set(WHATS)
    assert {op for op, _ in seen} == set(OPS)


# --- renames ----------------------------------------------------------------------


def test_stack_to_stack_dist_renames_the_localisers() -> None:
    stack, dist = load(LIBRARY / "stack.hier"), load(LIBRARY / "stack_dist.hier")
    assert find_renames(stack, dist) == {"RedLoc": "TopLoc", "GreenLoc": "BotLoc"}
    found = [c.to_json() for c in diff(stack, dist)]
    assert rec("renamed", "module", "TopLoc", "RedLoc", "TopLoc") in found
    assert rec("renamed", "module", "BotLoc", "GreenLoc", "BotLoc") in found
    # A rename is neither a removal nor an addition, and CTRL's sources moved with it.
    assert not any(r["what"] == "module" and r["op"] in ("added", "removed") for r in found)
    assert not any(r["what"] == "source" for r in found)
    assert (
        rec("changed", "type", "Top", "category(red)", "category(red, green, blue, yellow)")
        in found
    )


def test_a_chain_of_renames_is_found_whole() -> None:
    renamed = BASE.replace("Object", "Thing").replace("ObjLoc", "Where")
    renamed = edit(renamed, "hierarchy pick {", "hierarchy pick {")
    found = records(BASE, renamed)
    assert rec("renamed", "module", "Thing", "Object", "Thing") in found
    assert rec("renamed", "module", "Where", "ObjLoc", "Where") in found
    assert all(r["op"] == "renamed" or r["what"] == "reuse" for r in found), found


def test_an_input_can_be_renamed() -> None:
    renamed = BASE.replace("EE", "Hand")
    assert records(BASE, renamed) == [rec("renamed", "input", "Hand", "EE", "Hand")]


def test_a_new_name_with_a_new_signature_is_no_rename() -> None:
    changed = edit(
        BASE,
        "module ObjLoc : point2d              <- Image@label, Object",
        "module Where  : point2d              <- Image, Object",
    )
    changed = edit(changed, "Object, ObjLoc, Arm", "Object, Where, Arm")
    changed = edit(changed, "RedLoc -> ObjLoc", "RedLoc -> Where ")
    found = records(BASE, changed)
    assert (
        rec("removed", "module", "ObjLoc", "point2d <- Image@label, Object ~ detect(Object)")
        in found
    )
    assert (
        rec("added", "module", "Where", None, "point2d <- Image, Object ~ detect(Object)") in found
    )
    assert not any(r["op"] == "renamed" for r in found)


def test_no_rename_when_the_dependants_did_not_move() -> None:
    # ObjLoc goes and an identical Where comes, but CTRL stops reading it.
    changed = edit(BASE, "module ObjLoc", "module Where ")
    changed = edit(changed, "<- Object, ObjLoc, Arm ~ action", "<- Object, Arm ~ action")
    changed = edit(changed, "RedLoc -> ObjLoc", "RedLoc -> Where ")
    found = records(BASE, changed)
    assert not any(r["op"] == "renamed" for r in found)
    assert {(r["op"], r["what"], r["name"]) for r in found} >= {
        ("removed", "module", "ObjLoc"),
        ("added", "module", "Where"),
        ("removed", "source", "CTRL"),
    }


# --- what is no difference ------------------------------------------------------------


def test_order_comments_and_layout_are_no_difference() -> None:
    shuffled = """\
hierarchy pick { # moved everything around
  reuse from lift { Image freeze   RedLoc -> ObjLoc finetune }
  output CTRL
  module CTRL : action(7) <- Arm, ObjLoc, Object ~ action
    "Moves the hand to the object."
  module Arm : vector(7) <- EE ~ field(robot0_eef_pose)
  input EE : vector(7)
  input Lang : text(tokens=8)
  module ObjLoc : point2d <- Object, Image@label ~ detect(Object)
  input Image : image(64, 64, patch=16)
  module Object : category(red, green) <- Lang@label ~ slot(object)
  instruction "pick the {object} block"
  parent lift
  version 2
}
"""
    assert records(BASE, shuffled) == []


@pytest.mark.parametrize("path", sorted(LIBRARY.glob("*.hier")), ids=lambda p: p.stem)
def test_library_hierarchies_equal_themselves_reversed(path: Path) -> None:
    h = load(path)
    reversed_h = h.model_copy(update={"inputs": h.inputs[::-1], "modules": h.modules[::-1]})
    assert diff(h, h) == []
    assert diff(h, reversed_h) == []


def test_class_order_is_a_difference() -> None:
    swapped = edit(BASE, "category(red, green) <-", "category(green, red) <-")
    assert records(BASE, swapped) == [
        rec("changed", "type", "Object", "category(red, green)", "category(green, red)")
    ]


# --- the command --------------------------------------------------------------------


def _write(tmp_path: Path, name: str, text: str) -> str:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return str(path)


def test_cli_exit_status_and_json(cli: Callable[..., Result], tmp_path: Path) -> None:
    a = _write(tmp_path, "a.hier", BASE)
    b = _write(tmp_path, "b.hier", edit(BASE, "version 2", "version 5"))
    reformatted = _write(tmp_path, "c.hier", BASE.replace("# a header comment\n", ""))
    same = cli("diff", a, reformatted)
    assert (same.status, same.out.strip()) == (
        0,
        f"--- {a}  (pick, version 2)\n+++ {reformatted}  (pick, version 2)\nno change in meaning",
    )
    result = cli("diff", "--json", a, b)
    assert result.status == 1
    assert json.loads(result.out) == [rec("changed", "meta", "version", 2, 5)]
    assert json.loads(cli("diff", "--json", a, reformatted).out) == []


def test_cli_plain_text_off_a_terminal(cli: Callable[..., Result], tmp_path: Path) -> None:
    a = _write(tmp_path, "a.hier", BASE)
    b = _write(tmp_path, "b.hier", edit(BASE, "category(red, green) <-", "category(red) <-"))
    result = cli("diff", a, b)
    assert result.status == 1
    assert "\x1b[" not in result.out
    assert "~ Object: type category(red, green) -> category(red)" in result.out
    assert result.out.rstrip().endswith("1 change: 1 changed")


def test_colour_summary() -> None:
    changes = diff(load(BASE), load(edit(BASE, "version 2", "version 3")))
    coloured = render(changes, "a", "b", color=True)
    assert "\x1b[33m~ version 2 -> 3\x1b[0m" in coloured
    assert "\x1b[" not in render(changes, "a", "b", color=False)


def test_cli_errors_exit_2(cli: Callable[..., Result], tmp_path: Path) -> None:
    a = _write(tmp_path, "a.hier", BASE)
    broken = _write(tmp_path, "broken.hier", "hierarchy x {\n  module : \n}\n")
    missing = cli("diff", a, str(tmp_path / "nope.hier"))
    assert missing.status == 2
    assert "no such file" in missing.err and "Traceback" not in missing.err
    parse = cli("diff", a, broken)
    assert parse.status == 2
    assert "broken.hier:2" in parse.err and "not a valid hierarchy" in parse.err
    both_stdin = cli("diff", "-", "-")
    assert both_stdin.status == 2 and "only one side" in both_stdin.err


def test_cli_reads_stdin(
    cli: Callable[..., Result], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import io
    import sys

    a = _write(tmp_path, "a.hier", BASE)
    data = edit(BASE, "version 2", "version 4").encode("utf-8")
    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO(data)))
    result = cli("diff", "--json", a, "-")
    assert result.status == 1
    assert json.loads(result.out) == [rec("changed", "meta", "version", 2, 4)]
