"""Bad inputs give one-line errors with exit status 2."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from tests.train.conftest import LIFT, ROOT, TINY, automa, train_lift


def _one_line(capsys: pytest.CaptureFixture, command: str) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith(f"automa {command}: error: ")
    return err


@pytest.fixture(scope="module")
def run(lift_data: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("errors") / "run"
    assert train_lift(lift_data, out, "--steps", "1", "--batch-size", "2") == 0
    return out


def test_not_a_dataset(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    junk = tmp_path / "junk.hdf5"
    junk.write_text("not hdf5")
    assert (
        automa("train", str(LIFT), "--data", str(junk), "--out", str(tmp_path / "r"), "--quiet")
        == 2
    )
    assert "not a readable HDF5 file" in _one_line(capsys, "train")


def test_dataset_of_another_task(
    lift_data: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    stack = ROOT / "hierarchies" / "stack.hier"
    assert (
        automa(
            "train",
            str(stack),
            "--data",
            str(lift_data),
            "--out",
            str(tmp_path / "r"),
            "--quiet",
            *TINY,
        )
        == 2
    )
    assert "automa check stack.hier --data" in _one_line(capsys, "train")


def test_truncated_checkpoint(
    run: Path, tmp_path: Path, capsys: pytest.CaptureFixture, lift_data: Path
) -> None:
    data = (run / "latest.ckpt").read_bytes()
    cut = tmp_path / "cut.ckpt"
    cut.write_bytes(data[: len(data) // 2])
    assert automa("eval", str(cut), "--trials", "1", "--quiet") == 2
    assert "truncated" in _one_line(capsys, "eval")
    assert automa("inspect", str(cut), "--data", str(lift_data)) == 2
    assert "truncated" in _one_line(capsys, "inspect")


def test_inspect_splits_follow_the_episode_seeds(
    run: Path, lift_data: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    import h5py

    checkpoint = str(run / "latest.ckpt")
    # A copy elsewhere holds the same episodes, so it still has the run's split.
    copy = tmp_path / "copy.hdf5"
    shutil.copy(lift_data, copy)
    assert automa("inspect", checkpoint, "--data", str(copy), "--json") == 0
    assert json.loads(capsys.readouterr().out)["split"] == "val"
    # Another dataset reuses the demo names (demo_0, ...) but not the episode seeds.
    other = tmp_path / "other.hdf5"
    shutil.copy(lift_data, other)
    with h5py.File(other, "r+") as handle:
        for demo in handle["data"].values():
            demo.attrs["seed"] = int(demo.attrs["seed"]) + 1
    for split in ("val", "train"):
        assert automa("inspect", checkpoint, "--data", str(other), "--split", split) == 2
        assert "not the dataset this run was trained on" in _one_line(capsys, "inspect")
    assert automa("inspect", checkpoint, "--data", str(other), "--json") == 0
    report = json.loads(capsys.readouterr().out)
    assert report["split"] == "all" and report["demos"] == 2


def test_resume_errors(
    run: Path, tmp_path: Path, lift_data: Path, capsys: pytest.CaptureFixture
) -> None:
    assert (
        automa(
            "train",
            str(LIFT),
            "--data",
            str(lift_data),
            "--out",
            str(tmp_path / "none"),
            "--resume",
            "--quiet",
        )
        == 2
    )
    assert "cannot resume" in _one_line(capsys, "train")
    assert (
        automa(
            "train",
            str(LIFT),
            "--data",
            str(lift_data),
            "--out",
            str(run),
            "--resume",
            "--steps",
            "9",
            "--quiet",
        )
        == 2
    )
    assert "drop --steps" in _one_line(capsys, "train")
    assert (
        automa("train", str(LIFT), "--data", str(lift_data), "--out", str(run), "--quiet", *TINY)
        == 2
    )
    assert "already holds a run" in _one_line(capsys, "train")


def test_resume_refuses_other_demos(
    lift_data: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    import h5py

    data = tmp_path / "lift.hdf5"
    shutil.copy(lift_data, data)
    out = tmp_path / "run"
    assert train_lift(data, out, "--steps", "2", "--batch-size", "2") == 0
    before = (out / "latest.ckpt").read_bytes()
    with h5py.File(data, "r+") as handle:
        for demo in handle["data"].values():
            demo["actions"][0] = demo["actions"][0] + 0.5
    assert automa("train", str(LIFT), "--data", str(data), "--out", str(out), "--resume") == 2
    assert "not the ones" in _one_line(capsys, "train")
    assert (out / "latest.ckpt").read_bytes() == before  # the run is left as it was


def test_bad_config(tmp_path: Path, lift_data: Path, capsys: pytest.CaptureFixture) -> None:
    config = tmp_path / "run.toml"

    def train_with(config: Path) -> int:
        return automa(
            "train",
            str(LIFT),
            "--data",
            str(lift_data),
            "--config",
            str(config),
            "--out",
            str(tmp_path / "r"),
            "--quiet",
        )

    config.write_text("[train]\nstepz = 3\n")
    assert train_with(config) == 2
    assert "unknown key stepz" in _one_line(capsys, "train")
    config.write_text("[train]\nlearning_rate = 7.0\n")
    assert train_with(config) == 2
    assert "learning_rate" in _one_line(capsys, "train")
    # Checked against the hierarchy's action before anything is written.
    config.write_text("[train.loss]\naction_dim_weights = [1.0, 2.0]\n")
    assert train_with(config) == 2
    assert "has 2 weights, but `CTRL` predicts 7 action dimensions; give 7" in _one_line(
        capsys, "train"
    )
    config.write_text("[train.loss]\naction_magnitude_weight = [0, 0, 1]\n")
    assert train_with(config) == 2
    assert "action_magnitude_weight has 3 weights, but `CTRL` predicts 7" in _one_line(
        capsys, "train"
    )
    assert not (tmp_path / "r" / "latest.ckpt").exists()


def test_robot_flags_need_data(capsys: pytest.CaptureFixture, tmp_path: Path) -> None:
    assert (
        automa(
            "train",
            str(ROOT / "hierarchies" / "synthetic.hier"),
            "--synthetic",
            "pick",
            "--baseline",
            "modattn",
            "--out",
            str(tmp_path / "r"),
        )
        == 2
    )
    assert "--baseline applies to --data" in _one_line(capsys, "train")
