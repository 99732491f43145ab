"""`automa data add-camera`: another camera rendered into a dataset from its stored states."""

from __future__ import annotations

import hashlib
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from automa_robot.cameras import add_camera
from automa_robot.dataset import DatasetError, demo_names, open_dataset

WRIST = "robot0_eye_in_hand"
KEY = f"{WRIST}_image"
AUTOMA = [str(Path(sys.executable).with_name("automa"))]


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def with_wrist(datasets: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    source = datasets["lift"]
    before = digest(source)
    out = tmp_path_factory.mktemp("cameras") / "lift-wrist.hdf5"
    report = add_camera(source, WRIST, out)
    assert digest(source) == before, "the source dataset must be left as it was"
    assert report.demos == 2 and report.key == KEY and report.rendered
    assert report.largest_difference < 2.0
    return out


def test_every_step_gets_the_new_camera_beside_the_old(with_wrist: Path) -> None:
    with open_dataset(with_wrist) as handle:
        data = handle["data"]
        for name in demo_names(handle):
            obs = data[name]["obs"]
            wrist, agentview = obs[KEY], obs["agentview_image"]
            assert wrist.shape == agentview.shape and wrist.dtype == np.uint8
            frames = wrist[:]
            # A real view that changes as the hand moves, and not the front camera's.
            assert frames.std() > 5.0
            assert np.abs(frames[0].astype(int) - frames[-1]).mean() > 5.0
            assert np.abs(frames[0].astype(int) - agentview[0]).mean() > 5.0
        assert data.attrs["extra_cameras"] == f'["{WRIST}"]'


def test_objects_are_labelled_in_the_new_camera_as_it_moves(
    datasets: dict[str, Path], with_wrist: Path
) -> None:
    with open_dataset(with_wrist) as handle, open_dataset(datasets["lift"]) as source:
        for name in demo_names(handle):
            group = handle["data"][name]
            uv = group[f"labels/{WRIST}/object_uv"][:]
            visible = group[f"labels/{WRIST}/object_visible"][:]
            steps = int(group.attrs["num_samples"])
            assert uv.shape == (steps, 1, 2) and visible.shape == (steps, 1)
            front = source["data"][name]["labels/object_uv"][:]
            np.testing.assert_array_equal(group["labels/object_uv"][:], front)  # kept as it was
            # The cube barely moves in the front camera until it is lifted; the wrist camera
            # travels with the hand, so the cube's pixel there moves as the hand comes down.
            assert np.abs(uv[0] - uv[steps // 2]).max() > 10.0
            # Held at the end: in view, between the fingers in the lower half of the frame.
            size = group[f"obs/{KEY}"].shape[1]
            assert visible[-1, 0]
            assert abs(uv[-1, 0, 0] - size / 2) < size / 8 and uv[-1, 0, 1] > size / 2


WRIST_LOCALISER = f"""hierarchy lift {{
  instruction "lift the {{object}} block"
  input Lang : text(tokens=16)
  input Image : image(64, patch=16)
  input {WRIST} : image(64, patch=16)
  input EE : vector(7)
  module Object : category(red) <- Lang@label ~ slot(object)
  module RedLoc : point2d <- Image@label, Object ~ detect(Object)
  module WristLoc : point2d <- {WRIST}@label, Object ~ detect(Object)
  module CTRL : action(7) <- RedLoc, WristLoc, EE ~ action
  output CTRL
}}
"""


def test_a_localiser_on_the_new_camera_is_labelled_in_its_pixels(with_wrist: Path) -> None:
    from automa_dsl.loader import analyse_text
    from automa_robot.labels import module_targets

    hierarchy = analyse_text(WRIST_LOCALISER).hierarchy
    with open_dataset(with_wrist) as handle:
        group = handle["data"]["demo_0"]
        targets = module_targets(hierarchy, group)
        np.testing.assert_array_equal(targets["RedLoc"].target, group["labels/object_uv"][:, 0])
        np.testing.assert_array_equal(
            targets["WristLoc"].target, group[f"labels/{WRIST}/object_uv"][:, 0]
        )
        np.testing.assert_array_equal(
            targets["WristLoc"].mask, group[f"labels/{WRIST}/object_visible"][:, 0]
        )


RESIZED_FRONT = f"""hierarchy lift {{
  instruction "lift the {{object}} block"
  input Lang : text(tokens=16)
  input Image : image(128, patch=16)
  input {WRIST} : image(64, patch=16)
  input EE : vector(7)
  module Object : category(red) <- Lang@label ~ slot(object)
  module FrontHand : point2d <- Image, EE ~ field(eef_uv)
  module WristHand : point2d <- {WRIST}, EE ~ field(wrist_uv)
  module Guess : point2d <- Object ~ detect(Object)
  module CTRL : action(7) <- FrontHand, WristHand, Guess, EE ~ action
  output CTRL
}}
"""


def test_point_labels_are_scaled_by_their_own_image(with_wrist: Path, tmp_path: Path) -> None:
    """Each point2d label is in its module's image: the front one resized, the wrist's not."""
    from automa_dsl.loader import analyse_text
    from automa_robot.labels import module_targets
    from automa_robot.policy_data import PolicyDataError, RobotSource
    from compiler.batch import make_batch
    from compiler.lower import lower

    data = tmp_path / "wrist-field.hdf5"
    shutil.copyfile(with_wrist, data)
    with h5py.File(data, "r+") as handle:
        for name in handle["data"]:  # a stand-in pixel field of the wrist camera
            labels = handle["data"][name]["labels"]
            labels["wrist_uv"] = labels["eef_uv"][:]
    hierarchy = analyse_text(RESIZED_FRONT).hierarchy
    plan = lower(hierarchy)
    source = RobotSource(data, hierarchy, plan, val_fraction=0.0)
    with open_dataset(data) as handle:
        group = handle["data/demo_0"]
        raw = group["labels/eef_uv"][:].astype(np.float64)
        # Guess reads no image, so it is in the first image's pixels: the front camera's.
        targets = module_targets(hierarchy, group)
        np.testing.assert_array_equal(targets["Guess"].target, group["labels/object_uv"][:, 0])
    batch = make_batch(plan, source.training(), list(range(len(raw))))
    # The front camera is 64 px in the file and 128 px as an input: centres map to (c + .5) 2 - .5.
    np.testing.assert_allclose(batch.labels["FrontHand"].numpy(), (raw + 0.5) * 2 - 0.5, atol=1e-4)
    np.testing.assert_allclose(batch.labels["WristHand"].numpy(), raw, atol=1e-4)
    np.testing.assert_allclose(
        batch.labels["Guess"].numpy(),
        (targets["Guess"].target + 0.5) * 2 - 0.5,
        atol=1e-4,
    )
    # One recorded pixel field cannot be in two images' pixels at once.
    shared = analyse_text(RESIZED_FRONT.replace("field(wrist_uv)", "field(eef_uv)")).hierarchy
    with pytest.raises(PolicyDataError, match=r"field\(eef_uv\) labels `FrontHand`"):
        RobotSource(data, shared, lower(shared), val_fraction=0.0).training()


def test_frames_without_labels_get_the_labels_alone(with_wrist: Path, tmp_path: Path) -> None:
    from automa_dsl.loader import analyse_text
    from automa_robot.labels import LabelError, module_targets

    older = tmp_path / "frames-only.hdf5"
    shutil.copyfile(with_wrist, older)
    with h5py.File(older, "r+") as handle:
        for name in handle["data"]:
            del handle["data"][name]["labels"][WRIST]
        frames = handle["data/demo_0/obs"][KEY][:]
    # Front-camera pixels must never stand in for the wrist camera's.
    hierarchy = analyse_text(WRIST_LOCALISER).hierarchy
    with open_dataset(older) as handle, pytest.raises(LabelError, match="add-camera"):
        module_targets(hierarchy, handle["data/demo_0"])
    report = add_camera(older, WRIST)
    assert not report.rendered and report.frames == 0
    with open_dataset(older) as handle, open_dataset(with_wrist) as full:
        group = handle["data/demo_0"]
        np.testing.assert_array_equal(group[f"obs/{KEY}"][:], frames)
        np.testing.assert_allclose(
            group[f"labels/{WRIST}/object_uv"][:], full[f"data/demo_0/labels/{WRIST}/object_uv"][:]
        )


def test_relabel_projects_the_labels_again_and_keeps_the_frames(
    with_wrist: Path, tmp_path: Path
) -> None:
    stale = tmp_path / "stale-labels.hdf5"
    shutil.copyfile(with_wrist, stale)
    with h5py.File(stale, "r+") as handle:
        group = handle["data/demo_0"]
        group[f"labels/{WRIST}/object_uv"][...] = -7.0
        group[f"labels/{WRIST}/object_visible"][...] = False
        frames = group[f"obs/{KEY}"][:]
    out = tmp_path / "relabelled.hdf5"
    report = add_camera(stale, WRIST, out, relabel=True)
    assert not report.rendered and report.frames == 0
    with open_dataset(out) as handle, open_dataset(with_wrist) as full:
        group, fresh = handle["data/demo_0"], full["data/demo_0"]
        np.testing.assert_array_equal(group[f"obs/{KEY}"][:], frames)
        for label in ("object_uv", "object_visible"):
            np.testing.assert_array_equal(
                group[f"labels/{WRIST}/{label}"][:], fresh[f"labels/{WRIST}/{label}"][:]
            )
    with open_dataset(stale) as handle:  # the source is left as it was
        assert (handle[f"data/demo_0/labels/{WRIST}/object_uv"][:] == -7.0).all()


def test_rendered_frames_equal_what_the_live_env_shows(with_wrist: Path) -> None:
    from automa_robot.tasks import TaskEnv

    with open_dataset(with_wrist) as handle:
        group = handle["data"]["demo_0"]
        seed = int(group.attrs["seed"])
        stored = group[f"obs/{KEY}"][0]
        size = stored.shape[0]
    env = TaskEnv("lift", "Panda", size, "agentview", extra_cameras=(WRIST,))
    try:
        env.reset(seed)
        live = env.last_obs[KEY]
    finally:
        env.close()
    # The same orientation (row 0 at the top) and the same scene as the policy sees at run time.
    assert np.abs(live.astype(int) - stored).mean() < 2.0
    assert np.abs(live.astype(int) - stored[::-1]).mean() > 5.0


def test_states_that_do_not_reproduce_the_frames_are_refused(
    datasets: dict[str, Path], tmp_path: Path
) -> None:
    broken = tmp_path / "broken.hdf5"
    shutil.copyfile(datasets["lift"], broken)
    with h5py.File(broken, "r+") as handle:
        states = handle["data/demo_1/states"]
        # Another demo's scene under this demo's frames.
        states[...] = np.repeat(handle["data/demo_0/states"][-1:], len(states), axis=0)
    before = digest(broken)
    with pytest.raises(DatasetError, match="do not reproduce"):
        add_camera(broken, WRIST)
    assert digest(broken) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["broken.hdf5"]  # no temp file left


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(AUTOMA + list(args), capture_output=True, text=True, timeout=120)


def assert_one_line_error(result: subprocess.CompletedProcess, fragment: str) -> None:
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert "Traceback" not in result.stderr
    assert len(lines) == 1 and fragment in lines[0], result.stderr


def test_cli_refuses_an_unknown_camera_and_a_camera_already_there(
    datasets: dict[str, Path], with_wrist: Path, tmp_path: Path
) -> None:
    out = tmp_path / "out.hdf5"
    unknown = run(
        "data", "add-camera", str(datasets["lift"]), "--camera", "nosuch", "--out", str(out)
    )
    assert_one_line_error(unknown, "has no camera 'nosuch'")
    assert "robot0_eye_in_hand" in unknown.stderr  # the error lists the cameras there are
    assert not out.exists()
    again = run("data", "add-camera", str(with_wrist), "--camera", WRIST, "--no-progress")
    assert_one_line_error(again, f"already holds obs/{KEY} and its labels")
    assert "--relabel" in again.stderr
    nothing = run(
        "data", "add-camera", str(datasets["lift"]), "--camera", WRIST, "--relabel",
        "--out", str(out),
    )  # fmt: skip
    assert_one_line_error(nothing, f"has no obs/{KEY} to label again")
    assert not out.exists()
    missing = run("data", "add-camera", str(tmp_path / "nope.hdf5"), "--camera", WRIST)
    assert_one_line_error(missing, "no such file")
