"""Training from a parent: frozen weights stay the parent's bit for bit, fine-tuned ones move."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from automa_dsl import load
from automa_dsl.cli import main
from compiler import lower
from compiler.checkpoint import read_checkpoint
from compiler.config import TrainConfig
from compiler.model import build_model
from compiler.run import RunOptions, start_model, train_run
from compiler.sources import SyntheticSource
from compiler.training import Trainer

from .support import LIBRARY

TINY_TRAIN = TrainConfig(steps=6, batch_size=8, learning_rate=1e-3, threads=1)


def stack_freezing_the_image(folder: Path) -> Path:
    """synthetic_stack with the library's `Image freeze` in place of its own Image rule."""
    text = (LIBRARY / "synthetic_stack.hier").read_text()
    rule = next(line for line in text.splitlines() if line.strip().startswith("Image "))
    path = folder / "synthetic_stack.hier"
    path.write_text(text.replace(rule, "    Image freeze"))
    return path


@pytest.fixture(scope="module")
def lift_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A synthetic_lift checkpoint trained for a few steps through the CLI."""
    out = tmp_path_factory.mktemp("runs") / "lift"
    argv = [
        "train", str(LIBRARY / "synthetic_lift.hier"), "--synthetic", "lift",
        "--train-size", "32", "--held-out", "8", "--steps", "6", "--batch-size", "8",
        "--width", "16", "--heads", "2", "--text-encoder", "learned", "--threads", "1",
        "--out", str(out), "--quiet",
    ]  # fmt: skip
    assert main(argv) == 0
    return out / "latest.ckpt"


def test_cli_growth_keeps_frozen_weights_bit_for_bit_and_moves_finetuned_ones(
    lift_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    capsys.readouterr()
    out = tmp_path / "stack"
    argv = [
        "train", str(stack_freezing_the_image(tmp_path)), "--synthetic", "stack",
        "--train-size", "32", "--held-out", "8", "--steps", "8", "--batch-size", "8",
        "--threads", "1", "--init-from", str(lift_run), "--out", str(out), "--quiet", "--json",
    ]  # fmt: skip
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    parent = read_checkpoint(lift_run)
    child = read_checkpoint(out / "latest.ckpt")
    assert child.meta.step == 8 and child.model_config == parent.model_config
    reuse = child.meta.reuse
    assert reuse is not None and reuse["parent_hash"] == parent.meta.hierarchy.hash
    frozen = summary["frozen"]
    assert frozen and all(name.startswith("inputs.Image.") for name in frozen)
    for name in frozen:
        assert torch.equal(child.tensors[name], parent.tensors[name]), name
    # Fine-tuned: started from the parent (checked below) and trained away from it.
    moved = {
        "modules.RedLoc.slot": "modules.RedLoc.slot",
        "modules.Top.slot": "modules.Object.slot",
        "modules.RedLoc.condition.Top.weight": "modules.RedLoc.condition.Object.weight",
        "layers.2.query.weight": "layers.2.query.weight",
        "heads.RedLoc.mlp.0.weight": "heads.RedLoc.mlp.0.weight",
    }
    for mine, theirs in moved.items():
        assert not torch.equal(child.tensors[mine], parent.tensors[theirs]), mine
    assert (out / "log.jsonl").read_text().count('"step"') >= 8
    assert json.loads((out / "run.json").read_text())["reuse"]["freeze"] == 1


def test_start_model_copies_freezes_and_keeps_fresh_ones_fresh(
    lift_run: Path, tmp_path: Path
) -> None:
    parent = read_checkpoint(lift_run)
    stack = load(stack_freezing_the_image(tmp_path))
    started = start_model(stack, init_from=lift_run)
    model, plan = started.model, started.reuse
    assert plan is not None
    own = dict(model.named_parameters())
    fresh = dict(build_model(lower(stack), parent.model_config).named_parameters())
    for row in plan.rows:
        for parameter in row.parameters:
            value = own[parameter.name]
            if row.loads and parameter.source is not None:
                assert torch.equal(value, parent.tensors[parameter.source]), parameter.name
                assert value.requires_grad == (row.mode != "freeze"), parameter.name
            else:  # reinit, new, or no counterpart: the child's own initialisation
                assert torch.equal(value, fresh[parameter.name]), parameter.name
                assert value.requires_grad, parameter.name
    assert plan.row("heads.CTRL").mode == "reinit"  # action(2) -> action(4)
    assert started.applied["frozen"] == len(plan.frozen_parameters())

    # Frozen tensors are not in the optimiser and get no gradient.
    trainer = Trainer(model, TINY_TRAIN)
    optimised = {id(p) for group in trainer.optimizer.param_groups for p in group["params"]}
    frozen = {own[name] for name in plan.frozen_parameters()}
    assert frozen and not any(id(p) in optimised for p in frozen)
    source = SyntheticSource("stack", 8, 4)
    from compiler.batch import make_batch

    trainer.step(make_batch(model.plan, source.training(), list(range(8))))
    assert all(p.grad is None for p in frozen)
    assert own["modules.GreenLoc.slot"].grad is not None


STAR_FROZEN = """\
hierarchy synthetic_stack_frozen {
  parent synthetic_lift
  instruction "stack the {top} square on the {bottom} square"

  input Lang  : text(tokens=12)
  input Image : image(64, patch=8)

  module Top      : category(red)   <- Lang@label          ~ slot(top)
  module Bottom   : category(green) <- Lang@label          ~ slot(bottom)
  module RedLoc   : point2d         <- Image@label, Top    ~ detect(Top)
  module GreenLoc : point2d         <- Image@label, Bottom ~ detect(Bottom)
  module CTRL     : action(4)       <- RedLoc, GreenLoc    ~ action

  output CTRL

  reuse from synthetic_lift {
    Object -> Top freeze
    *             freeze
  }
}
"""


def test_star_freeze_trains_only_what_is_new(lift_run: Path) -> None:
    # Everything with a counterpart is frozen; GreenLoc, Bottom and CTRL's map of the
    # GreenLoc slot are new and are the only tensors that may change.
    child = load(STAR_FROZEN)
    parent = read_checkpoint(lift_run)
    source = SyntheticSource("stack", 16, 4)
    result = train_run(
        child,
        source,
        RunOptions(train=TINY_TRAIN, init_from=lift_run, progress=False),
    )
    assert result.reuse is not None
    loaded = result.reuse.loaded_parameters()
    assert set(result.reuse.frozen_parameters()) == set(loaded)
    after = result.model.state_dict()
    for mine, theirs in loaded.items():
        assert torch.equal(after[mine], parent.tensors[theirs]), mine
    trained = set(after) - set(loaded)
    assert "modules.CTRL.condition.GreenLoc.weight" in trained
    assert "modules.GreenLoc.slot" in trained and "modules.RedLoc.slot" not in trained
    fresh = build_model(lower(child), parent.model_config).state_dict()
    assert not torch.equal(after["modules.GreenLoc.slot"], fresh["modules.GreenLoc.slot"])


def test_cli_refuses_a_parent_that_is_not_the_checkpoints(
    lift_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = [
        "train", str(LIBRARY / "synthetic_stack.hier"), "--synthetic", "stack", "--steps", "1",
        "--init-from", str(lift_run), "--parent", str(LIBRARY / "synthetic.hier"),
        "--out", str(tmp_path / "run"), "--quiet",
    ]  # fmt: skip
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "holds `synthetic_lift`" in err and "but the parent given is `synthetic`" in err


def test_cli_reuse_from_checkpoint_checks_real_tensors(
    lift_run: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["reuse", str(LIBRARY / "synthetic_stack.hier"), "--from", str(lift_run)]) == 0
    out = capsys.readouterr().out
    assert f"checked against the tensors of {lift_run}" in out.splitlines()[0]
    ctrl = next(line for line in out.splitlines() if line.split()[:2] == ["head", "CTRL"])
    assert "reinit" in ctrl and "`mlp.2.weight` is (4, 16) here and (2, 16) in the parent" in ctrl
    assert "parent tensors not loaded: heads.CTRL (6)" in out


def test_cli_data_that_does_not_fit_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = [
        "train", str(LIBRARY / "synthetic_stack.hier"), "--synthetic", "lift", "--steps", "1",
        "--width", "16", "--heads", "2", "--text-encoder", "learned",
        "--train-size", "8", "--out", str(tmp_path / "run"), "--quiet",
    ]  # fmt: skip
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("automa train: error: ") and err.count("\n") == 1


@pytest.mark.parametrize(
    ("flags", "expected"),
    [
        (["--synthetic", "pick", "--squares", "9"], "squares=9 needs between 1 and 6"),
        (["--synthetic", "pick", "--train-size", "0"], "need at least one sample"),
        (["--synthetic", "lift", "--squares", "2"], "--squares applies to the `pick` task only"),
        (["--synthetic", "pick", "--width", "30", "--heads", "4"], "use width=32"),
        (["--synthetic", "pick", "--lr", "5"], "learning_rate must be in (0, 1)"),
    ],
)
def test_cli_bad_flags_are_one_line_before_anything_is_written(
    flags: list[str], expected: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    argv = ["train", str(LIBRARY / "synthetic.hier"), *flags, "--steps", "1", "--out", str(out)]
    assert main([*argv, "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("automa train: error: ") and expected in err and err.count("\n") == 1
    assert not out.exists()
