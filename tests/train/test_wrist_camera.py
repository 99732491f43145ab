"""A second camera as an image input: bound by name, trained on, and rendered at run time."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from automa_dsl.loader import load
from automa_robot.policy_data import PolicyDataError, RobotSource
from compiler.lower import lower
from tests.train.conftest import TINY, automa

WRIST = "robot0_eye_in_hand"
LIFT_WRIST = f"""\
hierarchy lift {{
  version 1
  instruction "lift the {{object}} block"

  input Lang  : text(tokens=16)
  input Image : image(128, patch=16)
  input {WRIST} : image(64, patch=16)
  input EE    : vector(7)

  module Object : category(red) <- Lang@label          ~ slot(object)
  module RedLoc : point2d       <- Image@label, Object ~ detect(Object)
  module Arm    : vector(7)     <- EE                  ~ field(robot0_eef_pose)
  module CTRL   : action(7)     <- RedLoc, Arm, {WRIST} ~ action

  output CTRL
}}
"""


LIFT_WRIST_LOCALISER = LIFT_WRIST.replace(
    "  module Arm ",
    f"  module WristLoc : point2d <- {WRIST}@label, Object ~ detect(Object)\n  module Arm ",
).replace(f"<- RedLoc, Arm, {WRIST} ~ action", "<- RedLoc, WristLoc, Arm ~ action")


@pytest.fixture(scope="module")
def wrist_data(lift_data: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    from automa_robot.cameras import add_camera

    out = tmp_path_factory.mktemp("wrist") / "lift-wrist.hdf5"
    add_camera(lift_data, WRIST, out)
    return out


@pytest.fixture(scope="module")
def hierarchy_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("hier") / "lift_wrist.hier"
    path.write_text(LIFT_WRIST)
    return path


def test_an_input_named_after_a_camera_reads_that_camera(
    wrist_data: Path, hierarchy_file: Path
) -> None:
    hierarchy = load(hierarchy_file)
    source = RobotSource(wrist_data, hierarchy, lower(hierarchy), val_fraction=0.0)
    inputs = source.bindings.inputs
    assert inputs["Image"] == "agentview_image" and inputs[WRIST] == f"{WRIST}_image"
    # The front camera is resized to the input; the wrist one is read at its own 64 px.
    assert source.bindings.resize == {"Image": (128, 128)}
    demos = source.training()
    assert tuple(demos.observations[WRIST].shape[1:]) == (3, 64, 64)
    assert (demos.observations[WRIST] != demos.observations["Image"][..., ::2, ::2]).any()


def test_two_image_inputs_on_one_camera_are_refused(lift_data: Path, hierarchy_file: Path) -> None:
    hierarchy = load(hierarchy_file)
    with pytest.raises(PolicyDataError, match=f"`Image`, `{WRIST}` would all read"):
        RobotSource(lift_data, hierarchy, lower(hierarchy), val_fraction=0.0)


def test_eval_renders_the_camera_the_policy_reads(
    wrist_data: Path, hierarchy_file: Path, tmp_path: Path
) -> None:
    out = tmp_path / "run"
    status = automa(
        "train",
        str(hierarchy_file),
        "--data",
        str(wrist_data),
        "--out",
        str(out),
        "--quiet",
        *TINY,
        "--steps",
        "2",
        "--batch-size",
        "4",
    )
    assert status == 0
    log = tmp_path / "eval.jsonl"
    status = automa(
        "eval",
        str(out / "latest.ckpt"),
        "--task",
        "lift",
        "--trials",
        "1",
        "--max-steps",
        "3",
        "--workers",
        "1",
        "--log",
        str(log),
        "--quiet",
        "--video",
        str(tmp_path / "videos"),
    )
    assert status == 0
    trial = json.loads(log.read_text().splitlines()[0])
    assert trial["steps"] == 3 and trial["policy_ms"] > 0
    from PIL import Image

    # The video shows both cameras side by side: two 64-px frames drawn at 3x.
    with Image.open(trial["video"]) as gif:
        assert gif.size[0] == 2 * 64 * 3
    from automa_robot.rollout import Policy

    # What eval builds the env with: the policy reads obs[<camera>_image] at every step.
    assert Policy.load(out / "latest.ckpt").extra_cameras() == (WRIST,)


def test_two_localisers_of_one_object_get_each_its_own_cameras_pixels(
    wrist_data: Path, tmp_path: Path
) -> None:
    import h5py
    import numpy as np

    from compiler.batch import make_batch

    path = tmp_path / "lift_wristloc.hier"
    path.write_text(LIFT_WRIST_LOCALISER)
    hierarchy = load(path)
    plan = lower(hierarchy)
    source = RobotSource(wrist_data, hierarchy, plan, val_fraction=0.0)
    demos = source.training()
    with h5py.File(wrist_data, "r") as handle:
        group = handle["data"][sorted(handle["data"])[0]]
        front = group["labels/object_uv"][:, 0].astype(np.float64)
        wrist = group[f"labels/{WRIST}/object_uv"][:, 0].astype(np.float64)
        seen = group[f"labels/{WRIST}/object_visible"][:, 0]
    rows = list(range(8))
    batch = make_batch(plan, demos, rows)
    # The front camera's labels scaled with its image to 128 px; the wrist ones as they are.
    np.testing.assert_allclose(
        batch.labels["RedLoc"].numpy(), (front[:8] + 0.5) * 2 - 0.5, atol=1e-3
    )
    present = batch.present["WristLoc"].numpy().astype(bool)
    np.testing.assert_array_equal(present, seen[:8])
    np.testing.assert_allclose(
        batch.labels["WristLoc"].numpy()[present], wrist[:8][present], atol=1e-3
    )
    assert np.abs(wrist[:8] - front[:8]).max() > 5.0  # two different cameras' pixels
