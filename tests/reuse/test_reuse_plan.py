"""Reuse plans from two hierarchies: rules first, then the language's defaults, then shapes."""

from __future__ import annotations

import json

import pytest

from automa_dsl import load
from automa_dsl.cli import main
from compiler.reuse import ReuseError

from .support import LIBRARY, library, plan_between, table

LAYERS = [
    ("layer", "1", "finetune", "layers.1", None),
    ("layer", "2", "finetune", "layers.2", None),
    ("layer", "3", "finetune", "layers.3", None),
]


def test_lift_to_stack_row_by_row() -> None:
    plan = plan_between(library("stack"), library("lift"))
    assert (plan.child, plan.parent) == ("stack", "lift")
    assert plan.child_hash == library("stack").hash
    assert table(plan) == [
        ("input", "Lang", "finetune", "inputs.Lang", None),
        ("input", "Image", "freeze", "inputs.Image", "Image freeze"),
        ("input", "EE", "finetune", "inputs.EE", None),
        ("module", "Task", "new", None, None),
        ("head", "Task", "new", None, None),
        ("module", "Top", "finetune", "modules.Object", "Object -> Top finetune"),
        ("head", "Top", "finetune", "heads.Object", "Object -> Top finetune"),
        ("module", "Bottom", "new", None, None),
        ("head", "Bottom", "new", None, None),
        ("module", "RedLoc", "finetune", "modules.RedLoc", None),
        ("head", "RedLoc", "finetune", "heads.RedLoc", None),
        ("module", "GreenLoc", "new", None, None),
        ("head", "GreenLoc", "new", None, None),
        ("module", "Arm", "finetune", "modules.Arm", None),
        ("head", "Arm", "finetune", "heads.Arm", None),
        ("module", "CTRL", "finetune", "modules.CTRL", None),
        ("head", "CTRL", "finetune", "heads.CTRL", None),
        *LAYERS,
    ]
    # Every lift unit feeds some stack row: lift's Object lives on as Top.
    assert plan.dropped == () and plan.unused == ()
    assert plan.counts() == {"freeze": 1, "finetune": 13, "reinit": 0, "new": 6}


def test_lift_to_stack_reads_conditioning_maps_through_the_rename() -> None:
    plan = plan_between(library("stack"), library("lift"))
    red = {p.name: p.source for p in plan.row("modules.RedLoc").parameters}
    # RedLoc read Object in lift; it reads Top, which starts from Object, in stack.
    assert red["modules.RedLoc.condition.Top.weight"] == "modules.RedLoc.condition.Object.weight"
    assert red["modules.RedLoc.slot"] == "modules.RedLoc.slot"
    ctrl = plan.row("modules.CTRL")
    sources = {p.name: p.source for p in ctrl.parameters}
    assert sources["modules.CTRL.condition.RedLoc.weight"] == "modules.CTRL.condition.RedLoc.weight"
    # New sources of CTRL have no counterpart: they start fresh and are trained.
    assert sources["modules.CTRL.condition.Task.weight"] is None
    assert sources["modules.CTRL.condition.GreenLoc.weight"] is None
    assert {p.name for p in ctrl.fresh} == {
        "modules.CTRL.condition.Task.weight",
        "modules.CTRL.condition.GreenLoc.weight",
    }
    assert "sources +Task, +GreenLoc" in ctrl.reason
    top = plan.row("heads.Top")
    assert all(p.source == p.name.replace("heads.Top", "heads.Object") for p in top.parameters)
    assert plan.frozen_parameters() == [p.name for p in plan.row("inputs.Image").parameters]


def test_stack_to_stack_dist_row_by_row() -> None:
    plan = plan_between(library("stack_dist"), library("stack"))
    assert table(plan) == [
        ("input", "Lang", "finetune", "inputs.Lang", None),
        ("input", "Image", "freeze", "inputs.Image", "Image freeze"),
        ("input", "EE", "finetune", "inputs.EE", None),
        ("module", "Task", "finetune", "modules.Task", None),
        ("head", "Task", "finetune", "heads.Task", None),
        ("module", "Top", "finetune", "modules.Top", None),
        ("head", "Top", "reinit", "heads.Top", None),
        ("module", "Bottom", "finetune", "modules.Bottom", None),
        ("head", "Bottom", "reinit", "heads.Bottom", None),
        ("module", "TopLoc", "finetune", "modules.RedLoc", "RedLoc -> TopLoc finetune"),
        ("head", "TopLoc", "finetune", "heads.RedLoc", "RedLoc -> TopLoc finetune"),
        ("module", "BotLoc", "finetune", "modules.GreenLoc", "GreenLoc -> BotLoc finetune"),
        ("head", "BotLoc", "finetune", "heads.GreenLoc", "GreenLoc -> BotLoc finetune"),
        ("module", "Arm", "finetune", "modules.Arm", None),
        ("head", "Arm", "finetune", "heads.Arm", None),
        ("module", "CTRL", "finetune", "modules.CTRL", None),
        ("head", "CTRL", "finetune", "heads.CTRL", None),
        *LAYERS,
    ]
    # One class became four: the head's last layer no longer fits, and the reason says so.
    top = plan.row("heads.Top")
    assert "category(red) -> category(red, green, blue, yellow)" in top.reason
    assert "`mlp.2.weight` is (4, 16) here and (1, 16) in the parent" in top.reason
    assert top.loaded == () and len(top.fresh) == len(top.parameters)
    assert "heads.Top.mlp.2.weight" in plan.unused
    ctrl = {p.name: p.source for p in plan.row("modules.CTRL").parameters}
    assert ctrl["modules.CTRL.condition.TopLoc.weight"] == "modules.CTRL.condition.RedLoc.weight"
    assert ctrl["modules.CTRL.condition.BotLoc.weight"] == "modules.CTRL.condition.GreenLoc.weight"
    assert plan.dropped == ()


def _variant(base: str, old: str, new: str, count: int = 1) -> str:
    text = (LIBRARY / f"{base}.hier").read_text()
    assert text.count(old) >= count, old
    return text.replace(old, new, count)


def test_a_wider_end_effector_is_reinit_with_the_reason() -> None:
    # The same policy on another robot: a longer end-effector vector (Fig. 7).
    franka = load(
        _variant("lift", "hierarchy lift {", "hierarchy lift_franka {\n  parent lift").replace(
            "input EE    : vector(7)", "input EE    : vector(8)"
        )
    )
    plan = plan_between(franka, library("lift"))
    ee = plan.row("inputs.EE")
    assert (ee.mode, ee.source) == ("reinit", "inputs.EE")
    assert "type vector(7) -> vector(8)" in ee.reason
    assert "`mlp.0.weight` is (16, 8) here and (16, 7) in the parent" in ee.reason
    assert ee.loaded == ()
    assert plan.row("modules.Arm").mode == "finetune"
    assert plan.row("inputs.Image").mode == "finetune"


def test_star_rule_is_the_default_for_everything_no_rule_names() -> None:
    child = load(_variant("stack", "    Image         freeze", "    Image reinit\n    * freeze"))
    plan = plan_between(child, library("lift"))
    modes = {row.unit: row.mode for row in plan.rows}
    assert modes["inputs.Image"] == "reinit"  # its own rule wins over `*`
    assert modes["modules.Top"] == "finetune"  # `Object -> Top finetune`
    assert modes["inputs.Lang"] == modes["inputs.EE"] == "freeze"
    assert modes["modules.RedLoc"] == modes["heads.CTRL"] == "freeze"
    assert modes["layers.1"] == modes["layers.3"] == "freeze"
    assert modes["modules.GreenLoc"] == modes["modules.Task"] == "new"  # nothing to freeze
    assert plan.row("layers.2").rule == "* freeze"
    image = plan.row("inputs.Image")
    assert image.source == "inputs.Image" and image.loaded == ()
    assert "inputs.Image.patch.weight" in plan.unused
    # A frozen row keeps training what has no counterpart.
    assert plan.row("modules.CTRL").mode == "freeze"
    frozen = set(plan.frozen_parameters())
    assert "modules.CTRL.slot" in frozen
    assert "modules.CTRL.condition.GreenLoc.weight" not in frozen


STACK_RED = """\
hierarchy stack_red {
  parent stack
  instruction "{task} the {top} block on the {bottom} block"

  input Lang  : text(tokens=16)
  input Image : image(128, patch=16)
  input EE    : vector(7)

  module Task   : category(stack) <- Lang              ~ slot(task)
  module Top    : category(red)   <- Lang@label        ~ slot(top)
  module RedLoc : point2d         <- Image@label, Top  ~ detect(Top)
  module Arm    : vector(7)       <- EE                ~ field(robot0_eef_pose)
  module CTRL   : action(7)       <- Task, RedLoc, Arm ~ action

  output CTRL
}
"""


def test_parent_only_items_are_dropped() -> None:
    # stack without the bottom block: Bottom, GreenLoc and their heads are the parent's only.
    child = load(STACK_RED)
    plan = plan_between(child, library("stack"))
    dropped = {d.unit: d.reason for d in plan.dropped}
    assert set(dropped) == {"modules.Bottom", "heads.Bottom", "modules.GreenLoc", "heads.GreenLoc"}
    assert dropped["modules.GreenLoc"] == "only the parent has `GreenLoc`"
    assert "modules.CTRL.condition.GreenLoc.weight" in plan.unused
    assert "sources -GreenLoc" in plan.row("modules.CTRL").reason
    assert all(row.mode == "finetune" for row in plan.rows)


def test_rule_naming_what_the_parent_lacks_is_an_error_with_a_hint() -> None:
    child = load(_variant("stack", "Object -> Top finetune", "Objekt -> Top finetune"))
    with pytest.raises(ReuseError) as caught:
        plan_between(child, library("lift"))
    assert caught.value.rule == 0
    assert "names `Objekt`, which the parent `lift` does not define" in str(caught.value)
    assert "did you mean `Object`?" in str(caught.value)


def test_rule_from_an_input_to_a_module_is_an_error() -> None:
    child = load(_variant("stack", "Object -> Top finetune", "EE -> Top finetune"))
    with pytest.raises(ReuseError, match="starts the module `Top` from the input `EE`"):
        plan_between(child, library("lift"))


def test_another_parent_than_the_declared_one_is_refused() -> None:
    with pytest.raises(ReuseError, match="grows from `stack`, but the parent given is `lift`"):
        plan_between(library("stack_dist"), library("lift"))


def test_plan_json_round_trips_and_is_deterministic() -> None:
    from compiler.reuse import ReusePlan

    plan = plan_between(library("stack_dist"), library("stack"))
    text = plan.to_json()
    assert ReusePlan.model_validate(json.loads(text)) == plan
    assert plan_between(library("stack_dist"), library("stack")).to_json() == text


# --- the command ----------------------------------------------------------------------


def test_cli_finds_the_parent_next_to_the_child(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["reuse", str(LIBRARY / "stack_dist.hier"), "--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    assert (payload["child"], payload["parent"]) == ("stack_dist", "stack")
    modes = {row["unit"]: row["mode"] for row in payload["rows"]}
    assert modes["heads.Top"] == "reinit" and modes["inputs.Image"] == "freeze"
    assert payload["summary"]["freeze"] == 1 and payload["checkpoint"] is None


def test_cli_table_names_rules_sources_and_drops(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["reuse", str(LIBRARY / "stack.hier"), "--parent", str(LIBRARY / "lift.hier")]) == 0
    out = capsys.readouterr().out
    assert out.startswith("stack (") and " from lift (" in out.splitlines()[0]
    top = next(line for line in out.splitlines() if line.split()[:2] == ["module", "Top"])
    assert "finetune" in top and "modules.Object" in top and "`Object -> Top finetune`" in top
    assert "dropped from lift: nothing" in out
    assert "1 freeze, 13 finetune, 0 reinit, 6 new" in out


def test_cli_places_a_bad_rule_in_the_file(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "lift.hier").write_text((LIBRARY / "lift.hier").read_text())
    child = tmp_path / "stack.hier"
    child.write_text(_variant("stack", "Object -> Top finetune", "Objekt -> Top finetune"))
    assert main(["reuse", str(child)]) == 2
    err = capsys.readouterr().err.strip()
    line = next(n for n, text in enumerate(child.read_text().splitlines(), 1) if "Objekt" in text)
    assert err.startswith(f"automa reuse: error: {child}:{line}:5: reuse rule `Objekt -> Top")
    assert "\n" not in err


def test_cli_without_a_parent_says_how_to_name_one(
    tmp_path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["reuse", str(LIBRARY / "lift.hier")]) == 2
    assert "names no parent; pass --parent PARENT.hier or --from PARENT.ckpt" in (
        capsys.readouterr().err
    )
    lonely = tmp_path / "stack.hier"
    lonely.write_text((LIBRARY / "stack.hier").read_text())
    assert main(["reuse", str(lonely)]) == 2
    assert f"but `{tmp_path / 'lift.hier'}` does not exist" in capsys.readouterr().err


def test_cli_invalid_child_prints_diagnostics(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.hier"
    bad.write_text("hierarchy bad {\n  output CTRL\n}\n")
    assert main(["reuse", str(bad), "--parent", str(LIBRARY / "lift.hier")]) == 1
    assert "error[" in capsys.readouterr().err


def test_commands_import_no_framework_until_they_run() -> None:
    import subprocess
    import sys

    code = (
        "import sys, automa_dsl.commands.reuse, automa_dsl.commands.train; "
        "print(sorted(m for m in ('torch', 'safetensors') if m in sys.modules))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "[]"
