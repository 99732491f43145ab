"""Collecting with action noise: the sim steps drifted actions, the dataset keeps the expert's."""

from __future__ import annotations

import shutil
import subprocess

import h5py
import numpy as np
import pytest

from automa_robot.collect import CollectConfig, collect, episode_seed
from automa_robot.dataset import DatasetError
from automa_robot.episode import NOISE_CORRELATION, ActionNoise, run_episode
from tests.robot.test_cli_errors import AUTOMA, assert_one_line_error, run


def test_the_drift_has_the_asked_spread_and_persists() -> None:
    noise = ActionNoise(0.2, seed=5)
    drifts = np.array([noise.apply(np.zeros(7))[:3] for _ in range(20000)])
    assert np.allclose(drifts.std(axis=0), 0.2, rtol=0.1)
    lag_one = [np.corrcoef(drifts[:-1, k], drifts[1:, k])[0, 1] for k in range(3)]
    assert np.allclose(lag_one, NOISE_CORRELATION, atol=0.02)


def test_only_the_translation_moves_and_the_seed_fixes_it() -> None:
    action = np.array([0.1, -0.2, 0.3, 0.05, -0.05, 0.02, 1.0])
    first = ActionNoise(0.3, seed=1)
    again = ActionNoise(0.3, seed=1)
    other = ActionNoise(0.3, seed=2)
    for _ in range(20):
        noisy = first.apply(action)
        assert np.array_equal(noisy[3:], action[3:]), "rotation and gripper stay exact"
        assert np.all(np.abs(noisy[:3]) <= 1.0)
        assert np.array_equal(noisy, again.apply(action))
        assert not np.array_equal(noisy, other.apply(action))


@pytest.fixture(scope="module")
def lift_env():
    from automa_robot.tasks import TaskEnv

    return TaskEnv("lift", "Panda", 64, "agentview")


def test_a_noisy_episode_keeps_the_scene_and_records_the_expert(lift_env) -> None:
    seed = episode_seed(7, 0)
    clean = run_episode(lift_env, seed)
    noisy = run_episode(lift_env, seed, action_noise=0.2)
    assert "executed_actions" not in clean.arrays
    # The noise draws from its own stream, so the scene is the clean episode's.
    assert np.array_equal(clean.arrays["states"][0], noisy.arrays["states"][0])
    assert noisy.success
    expert, executed = noisy.arrays["actions"], noisy.arrays["executed_actions"]
    assert expert.shape == executed.shape
    assert np.array_equal(expert[:, 3:], executed[:, 3:])
    assert np.abs(expert[:, :3] - executed[:, :3]).mean() > 0.05
    # The expert corrects the drift it sees, so its path differs from the clean one.
    shortest = min(len(clean.arrays["actions"]), len(expert))
    assert not np.allclose(clean.arrays["actions"][:shortest], expert[:shortest])


def test_the_dataset_says_it_was_collected_with_noise(tmp_path) -> None:
    out = tmp_path / "lift-noise.hdf5"
    collect(CollectConfig(task="lift", out=out, demos=1, image_size=64, seed=7, action_noise=0.2))
    with h5py.File(out, "r") as handle:
        assert handle["data"].attrs["action_noise"] == pytest.approx(0.2)
        assert "executed_actions" in handle["data/demo_0"]
    info = subprocess.run(AUTOMA + ["data", "info", str(out)], capture_output=True, text=True)
    assert "collected with action noise 0.2" in info.stdout


def test_a_clean_dataset_is_not_topped_up_with_noisy_demos(datasets, tmp_path) -> None:
    out = tmp_path / "lift.hdf5"
    shutil.copyfile(datasets["lift"], out)
    before = out.read_bytes()
    with pytest.raises(DatasetError, match="action_noise=0.0, not 0.2"):
        collect(
            CollectConfig(task="lift", out=out, demos=3, image_size=64, seed=7, action_noise=0.2)
        )
    assert out.read_bytes() == before


@pytest.mark.parametrize("value", [-0.1, 1.5])
def test_noise_outside_the_action_range_is_refused(tmp_path, value: float) -> None:
    with pytest.raises(DatasetError, match="action noise must be in"):
        CollectConfig(task="lift", out=tmp_path / "x.hdf5", demos=1, action_noise=value)
    result = run(
        "collect",
        "lift",
        "--demos",
        "1",
        "--out",
        str(tmp_path / "x.hdf5"),
        "--action-noise",
        str(value),
    )
    assert_one_line_error(result, "action noise must be in [0, 1.0]")
    assert not (tmp_path / "x.hdf5").exists()
