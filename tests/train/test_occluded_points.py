"""`data.occluded_points` adds the frames where a localiser's object is hidden but in frame."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from automa_dsl.loader import load
from automa_robot.dataset import demo_names
from automa_robot.policy_data import read_demos
from automa_robot.projection import in_frame
from compiler.lower import lower
from tests.train.conftest import ROOT


@pytest.fixture(scope="module")
def stack_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One 64-px Stack demo: the cube in the hand hides the bottom one while it is placed."""
    from automa_robot.collect import CollectConfig, collect

    out = tmp_path_factory.mktemp("stack-data") / "stack.hdf5"
    collect(CollectConfig(task="stack", out=out, demos=1, image_size=64, seed=3, workers=1))
    return out


def test_occluded_frames_are_labelled_only_when_asked(stack_data: Path) -> None:
    hierarchy = load(ROOT / "hierarchies" / "stack.hier")
    plan = lower(hierarchy)
    seen, _, _ = read_demos(stack_data, hierarchy, plan)
    every, _, _ = read_demos(stack_data, hierarchy, plan, occluded_points=True)
    with h5py.File(stack_data, "r") as handle:
        size = int(handle["data"].attrs["image_size"])
        names = demo_names(handle)
        group = handle["data"][names[0]]
        objects = json.loads(group.attrs["object_names"])
        visible = group["labels/object_visible"][:]
        uv = group["labels/object_uv"][:]
    hidden = in_frame(uv, size, size) & ~visible
    assert hidden.any(), "the cube in the hand hides the other one in some frames"
    for k, colour in enumerate(objects):
        labelled_seen = np.array([colour in o for o in seen[0].objects])
        labelled_every = np.array([colour in o for o in every[0].objects])
        assert np.array_equal(labelled_seen, visible[:, k])
        assert np.array_equal(labelled_every, in_frame(uv[:, k], size, size))
        # The added labels are the simulator's projection, scaled to the 128-px input.
        for step in np.flatnonzero(labelled_every & ~labelled_seen):
            expected = (uv[step, k] + 0.5) * (128 / size) - 0.5
            assert np.allclose(every[0].objects[step][colour], expected, atol=1e-4)


def test_occluded_points_must_be_a_bool() -> None:
    from automa_robot.policy_train import config_from_dict
    from compiler.config import ConfigError

    assert config_from_dict({"data": {"occluded_points": True}}).data.occluded_points
    with pytest.raises(ConfigError, match="occluded_points must be true or false"):
        config_from_dict({"data": {"occluded_points": "yes"}})
