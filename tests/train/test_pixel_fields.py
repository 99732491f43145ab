"""A point2d module labelled `field(...)` (the hand's pixel) is trained in pixels."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from automa_dsl.loader import load
from automa_robot.policy_data import RobotSource, pixel_field_keys
from compiler.batch import make_batch
from compiler.lower import lower

HAND = """\
hierarchy lift_hand {
  version 1
  instruction "lift the {object} block"

  input Lang  : text(tokens=16)
  input Image : image(128, patch=16)
  input EE    : vector(7)

  module Object  : category(red) <- Lang@label          ~ slot(object)
  module RedLoc  : point2d       <- Image@label, Object ~ detect(Object)
  module HandLoc : point2d       <- Image@label         ~ field(eef_uv)
  module Arm     : vector(7)     <- EE                  ~ field(robot0_eef_pose)
  module CTRL    : action(7)     <- RedLoc, HandLoc, Arm ~ action

  output CTRL
}
"""


def test_point_field_labels_stay_in_pixels_scaled_with_the_image(
    lift_data: Path, tmp_path: Path
) -> None:
    path = tmp_path / "lift_hand.hier"
    path.write_text(HAND)
    hierarchy = load(path)
    plan = lower(hierarchy)
    assert pixel_field_keys(plan) == {"eef_uv"}
    source = RobotSource(lift_data, hierarchy, plan, val_fraction=0.0)

    with h5py.File(lift_data, "r") as handle:
        first = sorted(handle["data"])[0]
        raw = np.asarray(handle["data"][first]["labels"]["eef_uv"][:], dtype=np.float64)
    # The dataset is 64 px and the input 128 px: pixel centres map c -> (c + .5) 2 - .5.
    expected = (raw + 0.5) * 2.0 - 0.5
    demos = source.training()
    np.testing.assert_allclose(demos.fields["eef_uv"][: len(raw)], expected, atol=1e-4)
    # Never z-scored: no stats are kept for it, while the pose field still has its own.
    assert "field/eef_uv" not in source.stats
    assert "field/robot0_eef_pose" in source.stats

    batch = make_batch(plan, demos, list(range(8)))
    label = batch.labels["HandLoc"].numpy()
    np.testing.assert_allclose(label, expected[:8], atol=1e-4)
    assert ((label >= -0.5) & (label <= 127.5)).all()
