"""The template backend reproduces the library's hierarchy for each of the paper's tasks."""

from __future__ import annotations

import importlib.util
import json

import pytest

from automa_dsl import Hierarchy, load
from automa_dsl.design import TemplateMiss, decompose
from automa_dsl.model import CategoryType, FieldLabel, VectorType

from .conftest import LIBRARY, STACK

# One instruction per paper task (Table I), several for tabletop's three motions.
PAPER_TASKS = [
    ("lift the red block", "lift"),
    ("stack the red block on the green block", "stack"),
    ("stack the blue block on the yellow block, with 3 distractor blocks", "stack_dist"),
    ("put the milk in its bin", "sort"),
    ("put the cereal in its bin with distractors", "sort_dist"),
    ("pick the fanta", "tabletop"),
    ("push the coke", "tabletop"),
    ("Rotate the water.", "tabletop"),
]


def without_history(hierarchy: Hierarchy) -> Hierarchy:
    """The hierarchy minus what no instruction can tell: parent, reuse, version, doc strings."""
    return hierarchy.model_copy(
        update={
            "parent": None,
            "reuse": None,
            "version": 1,
            "inputs": tuple(i.model_copy(update={"doc": None}) for i in hierarchy.inputs),
            "modules": tuple(m.model_copy(update={"doc": None}) for m in hierarchy.modules),
        }
    )


@pytest.mark.parametrize(("instruction", "task"), PAPER_TASKS)
def test_template_matches_the_library(instruction: str, task: str) -> None:
    designed = decompose(instruction, load(STACK))
    expected = without_history(load(LIBRARY / f"{task}.hier"))
    assert designed == expected
    assert designed.hash == expected.hash


@pytest.mark.parametrize(("instruction", "task"), PAPER_TASKS[:3])
def test_template_cli_writes_a_file_that_checks_and_is_formatted(
    run_cli, tmp_path, instruction: str, task: str
) -> None:
    out = tmp_path / f"{task}.hier"
    status, _, err = run_cli("design", instruction, "--example", STACK, "-o", str(out))
    assert status == 0, err
    assert load(out).hash == without_history(load(LIBRARY / f"{task}.hier")).hash
    assert run_cli("check", str(out))[0] == 0
    assert run_cli("fmt", "--check", str(out))[0] == 0


@pytest.mark.parametrize(("instruction", "task"), PAPER_TASKS)
def test_automa_diff_finds_only_what_an_instruction_cannot_tell(
    run_cli, tmp_path, instruction: str, task: str
) -> None:
    if importlib.util.find_spec("automa_dsl.commands.diff") is None:
        pytest.skip("`automa diff` is not part of this build")
    library = LIBRARY / f"{task}.hier"
    out = tmp_path / f"{task}.hier"
    assert run_cli("design", instruction, "--example", STACK, "-o", str(out))[0] == 0
    status, report, err = run_cli("diff", str(library), str(out), "--json")
    assert status in (0, 1), err
    docs = {m.name: m.doc for m in load(library).modules if m.doc}
    for change in json.loads(report):
        history = change["what"] == "reuse" or (
            change["what"] == "meta" and change["name"] in ("version", "parent")
        )
        doc = change["what"] == "module" and change["old"] == docs.get(change["name"])
        assert history or (doc and change["new"] is None), change
    # Without history or doc strings to drop, the meaning is the same: exit 0.
    if not docs and load(library).parent is None and load(library).version == 1:
        assert status == 0


def test_h1_ablation_is_stack_with_distractors_under_another_name() -> None:
    designed = decompose("stack the red block on the blue block among distractors", load(STACK))
    h1 = without_history(load(LIBRARY / "h1.hier"))
    assert designed.model_copy(update={"name": "h1"}) == h1


def test_setup_comes_from_the_reference() -> None:
    # h2 has no end-effector input, so neither has the designed hierarchy.
    designed = decompose("stack the red block on the green block", load(LIBRARY / "h2.hier"))
    assert [i.name for i in designed.inputs] == ["Lang", "Image"]
    assert designed.module("Arm") is None
    control = designed.module("CTRL")
    assert control is not None
    assert control.source_names == ("Task", "RedLoc", "GreenLoc")


def test_setup_sizes_follow_a_different_reference(tmp_path) -> None:
    reference = tmp_path / "ur5.hier"
    reference.write_text(
        (LIBRARY / "lift.hier")
        .read_text()
        .replace("vector(7)", "vector(8)")
        .replace("action(7)", "action(8, horizon=4)")
        .replace("robot0_eef_pose", "eef_pose8")
    )
    designed = decompose("put the bread in its bin", load(reference))
    arm = designed.module("Arm")
    assert arm is not None and arm.type == VectorType(size=8)
    assert arm.label == FieldLabel(key="eef_pose8")
    assert "action(8, horizon=4)" in designed.canonical_text()


def test_fixed_blocks_get_named_localisers_and_new_colours_are_kept() -> None:
    designed = decompose("stack the cyan block on the magenta block", load(STACK))
    assert [m.name for m in designed.modules if m.name.endswith("Loc")] == ["CyanLoc", "MagentaLoc"]
    crowded = decompose("stack the cyan block on the red block, with distractors", load(STACK))
    top = crowded.module("Top")
    assert top is not None
    assert top.type == CategoryType(classes=("red", "green", "blue", "yellow", "cyan"))


@pytest.mark.parametrize(
    "instruction",
    ["fold the towel", "stack the red block on the red block", "lift the 3d block", ""],
)
def test_template_says_plainly_when_it_cannot(instruction: str) -> None:
    with pytest.raises(TemplateMiss) as caught:
        decompose(instruction, load(STACK))
    message = str(caught.value)
    assert "\n" not in message
    assert "--backend openai" in message or "two different objects" in message


def test_template_miss_is_a_one_line_cli_error(run_cli) -> None:
    status, out, err = run_cli("design", "fold the towel", "--example", STACK)
    assert status == 2
    assert out == ""
    assert 'cannot decompose "fold the towel"' in err
    assert "Traceback" not in err
