"""A vector `field(...)` may leave steps unlabelled with NaN: they teach its module nothing."""

from __future__ import annotations

import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from automa_dsl.loader import load
from automa_robot.policy_data import RobotSource
from compiler.batch import make_batch
from compiler.losses import head_loss
from compiler.lower import lower
from tests.train.conftest import train_tiny

REACH = """\
hierarchy lift_reach {
  version 1
  instruction "lift the {object} block"

  input Lang  : text(tokens=16)
  input Image : image(128, patch=16)
  input EE    : vector(7)

  module Object : category(red)          <- Lang@label          ~ slot(object)
  module RedLoc : point2d                <- Image@label, Object ~ detect(Object)
  module Reach  : vector(3)              <- Image, RedLoc, EE   ~ field(reach)
  module CTRL   : action(7)              <- RedLoc, Reach, EE   ~ action

  output CTRL
}
"""


def _with_reach(source: Path, out: Path, gap: slice | None) -> list[np.ndarray]:
    """Copy ``source`` with `labels/reach` (the hand's position) set to NaN over ``gap``."""
    shutil.copyfile(source, out)
    written = []
    with h5py.File(out, "r+") as handle:
        for name in sorted(handle["data"]):
            demo = handle["data"][name]
            reach = demo["labels/eef_pos"][:].astype(np.float32)
            reach[gap if gap is not None else slice(None)] = np.nan
            demo.create_dataset("labels/reach", data=reach)
            written.append(reach)
    return written


def test_nan_steps_are_absent_and_left_out_of_the_stats(lift_data: Path, tmp_path: Path) -> None:
    data = tmp_path / "lift_reach.hdf5"
    written = _with_reach(lift_data, data, slice(0, 5))
    path = tmp_path / "lift_reach.hier"
    path.write_text(REACH)
    hierarchy = load(path)
    plan = lower(hierarchy)
    source = RobotSource(data, hierarchy, plan, val_fraction=0.0)
    finite = np.concatenate([w[5:] for w in written])
    np.testing.assert_allclose(source.stats["field/reach"].mean, finite.mean(axis=0), rtol=1e-5)
    np.testing.assert_allclose(source.stats["field/reach"].std, finite.std(axis=0), rtol=1e-4)

    demos = source.training()
    rows = list(range(len(written[0])))
    batch = make_batch(plan, demos, rows)
    present = batch.present["Reach"].numpy()
    assert not present[:5].any() and present[5:].all()
    assert torch.isfinite(batch.labels["Reach"]).all()

    # The loss is over the labelled steps only: what the unlabelled ones predict is free.
    head = next(h for h in plan.heads if h.module == "Reach")
    prediction = torch.zeros_like(batch.labels["Reach"])
    loss = head_loss(head, prediction, batch.labels["Reach"], batch.present["Reach"])
    moved = prediction.clone()
    moved[:5] = 100.0
    assert torch.isfinite(loss)
    assert torch.equal(loss, head_loss(head, moved, batch.labels["Reach"], batch.present["Reach"]))

    out = tmp_path / "run"
    assert train_tiny(path, data, out, "--steps", "2", "--batch-size", "4") == 0
    assert (out / "latest.ckpt").is_file()


def test_a_field_with_no_labelled_step_is_one_line(
    lift_data: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    data = tmp_path / "lift_reach.hdf5"
    _with_reach(lift_data, data, None)
    path = tmp_path / "lift_reach.hier"
    path.write_text(REACH)
    out = tmp_path / "run"
    assert train_tiny(path, data, out, "--steps", "2", "--batch-size", "4") == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "field(reach) has no step without a NaN" in err
    assert not (out / "latest.ckpt").exists()
