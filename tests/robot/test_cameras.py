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
    assert report.demos == 2 and report.key == KEY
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
    assert_one_line_error(again, f"already holds obs/{KEY}")
    missing = run("data", "add-camera", str(tmp_path / "nope.hdf5"), "--camera", WRIST)
    assert_one_line_error(missing, "no such file")
