"""Three-way merge by meaning, on texts: what merges cleanly, what conflicts, what is kept."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import pytest

from automa_dsl import analyse_text, load
from automa_dsl.merge import merge_texts, with_markers
from automa_dsl.semantic_diff import diff
from tests.diff.conftest import BASE, LIBRARY, Result, edit

AUX = "  module Aux    : vector(2)            <- EE                  ~ field(aux)\n"


def _valid(text: str) -> None:
    analysis = analyse_text(text)
    assert analysis.ok, analysis.diagnostics


def test_different_modules_added_next_to_each_other_merge_cleanly() -> None:
    anchor = "  module CTRL "
    ours = edit(
        BASE,
        anchor,
        "  # ours: the gripper\n  module Grip : vector(1) <- EE ~ field(grip)\n" + anchor,
    )
    theirs = edit(
        BASE, anchor, "  module Wrist : vector(3) <- EE ~ field(wrist)  # theirs\n" + anchor
    )
    # git's line merge conflicts here (both insert at one place); by meaning there is none.
    result = merge_texts(BASE, ours, theirs)
    assert result.clean and result.method == "meaning"
    _valid(result.text)
    merged = load(result.text)
    assert [m.name for m in merged.modules] == ["Object", "ObjLoc", "Arm", "Grip", "Wrist", "CTRL"]
    # Comments of both sides stay with their modules; the rest of ours' comments stay too.
    assert "  # ours: the gripper\n  module Grip " in result.text
    assert "field(wrist)  # theirs" in result.text
    assert "# a header comment" in result.text and "# the hand" in result.text
    assert '"Moves the hand to the object."' in result.text


def test_a_clean_text_merge_is_kept_as_written() -> None:
    ours = edit(BASE, "version 2", "version 3")
    theirs = edit(BASE, "~ field(robot0_eef_pose)", "~ field(robot0_joint_pos)")
    result = merge_texts(BASE, ours, theirs)
    assert result.clean and result.method == "text"
    assert result.text == edit(ours, "~ field(robot0_eef_pose)", "~ field(robot0_joint_pos)")


def test_sources_merge_as_a_set() -> None:
    ours = edit(BASE, "<- EE                  ~ field", "<- EE, Lang            ~ field")
    theirs = edit(BASE, "<- EE                  ~ field", "<- Image, EE           ~ field")
    result = merge_texts(BASE, ours, theirs)
    assert result.clean
    arm = load(result.text).module("Arm")
    assert arm is not None
    assert sorted(arm.source_names) == ["EE", "Image", "Lang"]


def test_a_rename_on_one_side_and_an_edit_on_the_other_both_land() -> None:
    ours = BASE.replace("ObjLoc", "Where")
    theirs = edit(BASE, "<- Image@label, Object ~ detect", "<- Image@label, Object, EE ~ detect")
    theirs = edit(
        theirs, "  module CTRL ", "  module Aux : vector(2) <- ObjLoc ~ field(aux)\n  module CTRL "
    )
    result = merge_texts(BASE, ours, theirs)
    assert result.clean, result.conflicts
    merged = load(result.text)
    where = merged.module("Where")
    aux = merged.module("Aux")
    assert where is not None and aux is not None and merged.module("ObjLoc") is None
    assert where.source_names == ("Image", "Object", "EE")
    # Theirs' new module followed the rename it never saw.
    assert aux.source_names == ("Where",)


def test_same_change_on_both_sides_is_no_conflict() -> None:
    both = edit(BASE, "version 2", "version 3")
    result = merge_texts(BASE, both, both)
    assert result.clean and load(result.text).version == 3


def test_same_module_changed_two_ways_conflicts_with_markers() -> None:
    ours = edit(BASE, "category(red, green) <-", "category(red, green, blue) <-")
    theirs = edit(BASE, "category(red, green) <-", "category(red, green, yellow) <-")
    theirs = edit(theirs, "version 2", "version 3")  # a clean change alongside
    result = merge_texts(BASE, ours, theirs)
    assert not result.clean
    assert result.conflicts == [
        "module `Object`: type changed both ways "
        "(ours category(red, green, blue), theirs category(red, green, yellow))"
    ]
    lines = result.text.splitlines()
    start, middle, end = (
        lines.index("<<<<<<< ours"),
        lines.index("======="),
        lines.index(">>>>>>> theirs"),
    )
    assert start < middle < end
    assert [line.split()[:4] for line in lines[start + 1 : middle]] == [
        ["module", "Object", ":", "category(red,"]
    ]
    assert "category(red, green, blue)" in lines[start + 1]
    assert "category(red, green, yellow)" in lines[middle + 1]
    assert end == middle + 2
    # Only the conflicting line is marked; the clean change is merged outside the markers.
    assert "  version 3" in lines[:start]
    assert result.text.count("<<<<<<<") == 1
    # Resolving the markers either way gives a valid hierarchy.
    for keep in ("ours", "theirs"):
        resolved = [
            line
            for index, line in enumerate(lines)
            if not (start <= index <= end)
            or (keep == "ours" and start < index < middle)
            or (keep == "theirs" and middle < index < end)
        ]
        _valid("\n".join(resolved) + "\n")


def test_removed_on_one_side_and_changed_on_the_other_conflicts() -> None:
    ours = edit(
        BASE,
        "  module Arm    : vector(7)            <- EE                  ~ field(robot0_eef_pose)\n",
        "",
    )
    ours = edit(ours, "<- Object, ObjLoc, Arm ~ action", "<- Object, ObjLoc ~ action")
    theirs = edit(BASE, "~ field(robot0_eef_pose)", "~ field(robot0_joint_pos)")
    result = merge_texts(BASE, ours, theirs)
    assert result.conflicts == ["`Arm`: ours removed it, the other side changed it"]
    assert "<<<<<<< ours\n=======\n  module Arm" in result.text


def test_removed_on_one_side_and_used_on_the_other_conflicts() -> None:
    ours = edit(
        BASE,
        "  module Arm    : vector(7)            <- EE                  ~ field(robot0_eef_pose)\n",
        "",
    )
    ours = edit(ours, "<- Object, ObjLoc, Arm ~ action", "<- Object, ObjLoc ~ action")
    theirs = edit(BASE, "  module CTRL ", AUX.replace("<- EE    ", "<- Arm   ") + "  module CTRL ")
    result = merge_texts(BASE, ours, theirs)
    assert result.conflicts == ["`Arm`: ours removed it, the other side uses it"]


def test_both_adding_one_name_differently_conflicts() -> None:
    ours = edit(BASE, "  module CTRL ", AUX + "  module CTRL ")
    theirs = edit(BASE, "  module CTRL ", AUX.replace("vector(2)", "vector(4)") + "  module CTRL ")
    result = merge_texts(BASE, ours, theirs)
    assert len(result.conflicts) == 1 and "added by both sides" in result.conflicts[0]
    both_same = merge_texts(BASE, ours, ours)
    assert both_same.clean


def test_meta_changed_two_ways_conflicts() -> None:
    result = merge_texts(
        BASE, edit(BASE, "version 2", "version 3"), edit(BASE, "version 2", "version 4")
    )
    assert result.conflicts == ["`version` changed both ways"]
    assert "<<<<<<< ours\n  version 3\n=======\n  version 4\n>>>>>>> theirs\n" in result.text


def test_a_merge_that_would_break_the_hierarchy_is_a_conflict() -> None:
    # Each side alone is fine; together they make a cycle (Object <- Arm <- Object).
    ours = edit(
        BASE, "<- Lang@label          ~ slot(object)", "<- Lang@label, Arm     ~ slot(object)"
    )
    theirs = edit(BASE, "<- EE                  ~ field", "<- EE, Object          ~ field")
    result = merge_texts(BASE, ours, theirs)
    assert not result.clean
    assert result.conflicts[0].startswith("the merged hierarchy is invalid: E301")
    assert "<<<<<<< ours" in result.text


def test_files_added_on_both_branches_merge_against_an_empty_base() -> None:
    result = merge_texts("", BASE, edit(BASE, "  module CTRL ", AUX + "  module CTRL "))
    assert result.clean
    assert load(result.text).module("Aux") is not None


def test_with_markers_ignores_alignment() -> None:
    ours = "a  b\nsame\nx\n"
    theirs = "a b\nsame\ny\n"
    assert with_markers(ours, theirs) == "a  b\nsame\n<<<<<<< ours\nx\n=======\ny\n>>>>>>> theirs\n"


def test_merged_meaning_holds_both_sides_changes() -> None:
    ours = edit(BASE, "version 2", "version 3")
    ours = edit(ours, "  module CTRL ", AUX + "  module CTRL ")
    theirs = edit(BASE, "Image            freeze", "Image            reinit")
    theirs = edit(theirs, "category(red, green) <-", "category(red, green, blue) <-")
    merged = load(merge_texts(BASE, ours, theirs).text)
    base = load(BASE)
    expected = {c for c in diff(base, load(ours))} | {c for c in diff(base, load(theirs))}
    assert set(diff(base, merged)) == expected


GROWTH = [("lift", "stack"), ("stack", "stack_dist"), ("sort", "sort_dist"), ("h1", "h3")]


@pytest.mark.parametrize(("base_name", "other_name"), GROWTH)
def test_a_change_on_one_side_only_is_taken_whole(base_name: str, other_name: str) -> None:
    base = (LIBRARY / f"{base_name}.hier").read_text()
    other = (LIBRARY / f"{other_name}.hier").read_text()
    for ours, theirs in ((other, base), (base, other), (other, other)):
        result = merge_texts(base, ours, theirs)
        assert result.clean, result.conflicts
        assert diff(load(result.text), load(other)) == []


def test_the_command_writes_ours_and_reports(cli: Callable[..., Result], tmp_path: Path) -> None:
    paths = {}
    texts = {
        "base": BASE,
        "ours": edit(BASE, "version 2", "version 3"),
        "theirs": edit(BASE, "version 2", "version 4"),
    }
    for name, text in texts.items():
        paths[name] = tmp_path / name
        paths[name].write_text(text)
    args = [str(paths[n]) for n in ("base", "ours", "theirs")]
    conflict = cli("merge", *args, "p.hier")
    assert conflict.status == 1
    assert conflict.err == "automa merge: conflict in p.hier: `version` changed both ways\n"
    assert "<<<<<<< ours\n  version 3\n=======\n  version 4\n" in paths["ours"].read_text()

    paths["ours"].write_text(edit(BASE, "  module CTRL ", AUX + "  module CTRL "))
    printed = cli("merge", "--stdout", *args)
    assert printed.status == 0
    assert load(printed.out).module("Aux") is not None and load(printed.out).version == 4
    assert "<<<" not in printed.out
    assert paths["ours"].read_text() == edit(BASE, "  module CTRL ", AUX + "  module CTRL ")

    report = cli("merge", "--json", *args)
    assert report.status == 0
    # The edits are far apart, so git's line merge is clean and means the same: kept as is.
    assert json.loads(report.out) == {
        "path": str(paths["ours"]),
        "clean": True,
        "method": "text",
        "conflicts": [],
    }
    assert load(paths["ours"].read_text()).version == 4


def test_a_version_that_does_not_parse_is_merged_line_by_line(
    cli: Callable[..., Result], tmp_path: Path
) -> None:
    broken = edit(BASE, "version 2", "version two")
    files = {"base": BASE, "ours": broken, "theirs": edit(BASE, "# the hand", "# the hand!")}
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    result = cli("merge", *(str(tmp_path / n) for n in ("base", "ours", "theirs")))
    assert result.status == 0
    assert "ours is not a hierarchy" in result.err and "merged line by line" in result.err
    merged = (tmp_path / "ours").read_text()
    assert "version two" in merged and "# the hand!" in merged
    missing = cli("merge", str(tmp_path / "nope"), str(tmp_path / "ours"), str(tmp_path / "theirs"))
    assert missing.status == 2 and "BASE" in missing.err and "no such file" in missing.err


def test_a_comment_edited_on_one_side_survives_a_merge_by_meaning() -> None:
    anchor = "  module CTRL "
    ours = edit(BASE, anchor, "  module Grip : vector(1) <- EE ~ field(grip)\n" + anchor)
    theirs = edit(BASE, anchor, "  module Wrist : vector(3) <- EE ~ field(wrist)\n" + anchor)
    theirs = edit(theirs, "# the hand", "# the end-effector")
    theirs = edit(theirs, "# a header comment", "# a better header comment")
    result = merge_texts(BASE, ours, theirs)
    assert result.clean and result.method == "meaning"
    assert "# the end-effector" in result.text and "# the hand" not in result.text
    assert result.text.startswith("# a better header comment\nhierarchy pick {")


def test_one_comment_edited_two_ways_is_a_conflict() -> None:
    anchor = "  module CTRL "
    ours = edit(BASE, anchor, "  module Grip : vector(1) <- EE ~ field(grip)\n" + anchor)
    ours = edit(ours, "# the hand", "# our hand")
    theirs = edit(BASE, anchor, "  module Wrist : vector(3) <- EE ~ field(wrist)\n" + anchor)
    theirs = edit(theirs, "# the hand", "# their hand")
    result = merge_texts(BASE, ours, theirs)
    assert result.conflicts == ["the comments of `EE` changed both ways"]
    block = result.text[result.text.index("<<<<<<< ours") : result.text.index(">>>>>>> theirs")]
    assert "# our hand" in block and "# their hand" in block
    assert "module Grip" in result.text and "module Wrist" in result.text
    assert "module Grip" not in block and "module Wrist" not in block
