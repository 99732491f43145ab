"""A category module labelled `field(...)` reads the recorded class indices as they are."""

from __future__ import annotations

import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from automa_dsl.loader import load
from automa_robot.policy_data import RobotSource, category_field_keys
from compiler.batch import make_batch
from compiler.lower import lower
from tests.train.conftest import first_lift_step, train_tiny

CLOSING = """\
hierarchy lift_closing {
  version 1
  instruction "lift the {object} block"

  input Lang  : text(tokens=16)
  input Image : image(128, patch=16)
  input EE    : vector(7)

  module Object  : category(red)          <- Lang@label          ~ slot(object)
  module RedLoc  : point2d                <- Image@label, Object ~ detect(Object)
  module Closing : category(open, closed) <- EE                  ~ field(closing)
  module CTRL    : action(7)              <- RedLoc, Closing, EE ~ action

  output CTRL
}
"""


def _with_closing(source: Path, out: Path, shift: int = 0) -> list[np.ndarray]:
    """Copy ``source`` with `labels/closing` (1 where the demo's gripper closes) + ``shift``."""
    shutil.copyfile(source, out)
    written = []
    with h5py.File(out, "r+") as handle:
        for name in sorted(handle["data"]):
            demo = handle["data"][name]
            closing = (demo["actions"][:, 6] > 0).astype(np.int64) + shift
            demo.create_dataset("labels/closing", data=closing)
            written.append(closing)
    return written


def test_class_indices_are_not_z_scored(lift_data: Path, tmp_path: Path) -> None:
    data = tmp_path / "lift_closing.hdf5"
    written = _with_closing(lift_data, data)
    assert {0, 1} <= set(np.concatenate(written).tolist())
    path = tmp_path / "lift_closing.hier"
    path.write_text(CLOSING)
    hierarchy = load(path)
    plan = lower(hierarchy)
    assert category_field_keys(plan) == {"closing"}
    source = RobotSource(data, hierarchy, plan, val_fraction=0.0)
    demos = source.training()
    np.testing.assert_array_equal(demos.fields["closing"][: len(written[0]), 0], written[0])

    rows = list(range(len(written[0])))
    batch = make_batch(plan, demos, rows)
    np.testing.assert_array_equal(batch.labels["Closing"].numpy(), written[0])
    assert batch.present["Closing"].all()

    out = tmp_path / "run"
    assert train_tiny(path, data, out, "--steps", "2", "--batch-size", "4") == 0
    assert (out / "latest.ckpt").is_file()

    # In closed loop each category module's reading is there to trace.
    _, extras = first_lift_step(out / "latest.ckpt")
    assert extras["categories"]["Object"] == "red"
    assert extras["categories"]["Closing"] in ("open", "closed")
    assert set(extras["categories"]) == {"Object", "Closing"}


def test_an_index_outside_the_classes_is_one_line(
    lift_data: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    data = tmp_path / "lift_closing.hdf5"
    _with_closing(lift_data, data, shift=1)  # 1 and 2: there is no third class
    path = tmp_path / "lift_closing.hier"
    path.write_text(CLOSING)
    out = tmp_path / "run"
    assert train_tiny(path, data, out, "--steps", "2", "--batch-size", "4") == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "`Closing` got the value 2" in err and "(open, closed)" in err
    assert not (out / "latest.ckpt").exists()
