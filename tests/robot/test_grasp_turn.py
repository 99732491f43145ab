"""Sort's grasp-turn rule: the scripted expert turns the hand only as far as a grasp needs."""

from __future__ import annotations

import subprocess
from pathlib import Path

import h5py
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from automa_robot.collect import CollectConfig, collect
from automa_robot.dataset import DatasetError
from automa_robot.episode import run_episode
from automa_robot.experts import SortExpert, wrap_half
from tests.robot.test_cli_errors import AUTOMA, assert_one_line_error, run


@pytest.mark.parametrize(("seed", "name", "most"), [(0, "can", 0.0), (11, "milk", np.pi / 4)])
def test_the_needed_rule_turns_no_further_than_the_object_needs(sort_env, seed, name, most):
    episode = sort_env.reset(seed)
    assert name in episode.instruction
    needed = SortExpert(sort_env, grasp_turn="needed")
    assert abs(wrap_half(needed.grasp_yaw() - needed.home_yaw)) <= most + 1e-9
    # Across the mesh's narrow side is a turn the needed rule leaves out.
    mesh = SortExpert(sort_env, grasp_turn="mesh")
    assert abs(wrap_half(mesh.grasp_yaw() - mesh.home_yaw)) > most + 0.05
    # Both grasp at yaws the object cannot tell apart.
    period = {"can": 0.0, "milk": np.pi / 2}[name]
    if period:
        phase = 2 * np.pi / period
        assert np.isclose(np.cos(phase * needed.grasp_yaw()), np.cos(phase * mesh.grasp_yaw()))


def test_the_cereal_box_is_taken_across_its_narrow_side_by_either_rule(sort_env) -> None:
    sort_env.reset(103)
    needed = SortExpert(sort_env, grasp_turn="needed")
    assert needed.name == "cereal"
    assert np.isclose(needed.grasp_yaw(), SortExpert(sort_env).grasp_yaw())


def test_the_needed_rule_sorts_the_can_without_turning(sort_env) -> None:
    demo = run_episode(sort_env, 0, grasp_turn="needed")
    assert demo.success
    # The yaw the fingers close along, read from the hand's recorded rotation.
    closing = Rotation.from_quat(demo.arrays["labels/eef_quat"]).as_matrix()[:, :, 0]
    yaw = np.arctan2(closing[:, 1], closing[:, 0])
    assert np.abs([wrap_half(y - yaw[0]) for y in yaw]).max() < 0.1
    mesh = run_episode(sort_env, 0, grasp_turn="mesh")
    closing = Rotation.from_quat(mesh.arrays["labels/eef_quat"]).as_matrix()[:, :, 0]
    yaw = np.arctan2(closing[:, 1], closing[:, 0])
    assert np.abs([wrap_half(y - yaw[0]) for y in yaw]).max() > 0.15


def test_an_unknown_rule_is_refused(sort_env) -> None:
    with pytest.raises(ValueError, match="grasp turn must be one of mesh, needed"):
        SortExpert(sort_env, grasp_turn="least")


def test_the_dataset_records_the_rule_and_a_merge_keeps_to_it(tmp_path: Path) -> None:
    out = tmp_path / "sort-needed.hdf5"
    config = CollectConfig(task="sort", out=out, demos=1, image_size=32, grasp_turn="needed")
    collect(config)
    with h5py.File(out, "r") as handle:
        assert handle["data"].attrs["grasp_turn"] == "needed"
    info = subprocess.run(AUTOMA + ["data", "info", str(out)], capture_output=True, text=True)
    assert "expert grasp turn 'needed'" in info.stdout
    with pytest.raises(DatasetError, match="grasp_turn='needed', not 'mesh'"):
        collect(CollectConfig(task="sort", out=out, demos=2, image_size=32))
    with h5py.File(out, "r") as handle:
        assert len(handle["data"]) == 1, "the refused merge left the file as it was"


def test_the_rule_is_refused_where_it_does_not_apply(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="applies to the sort tasks"):
        CollectConfig(task="lift", out=tmp_path / "x.hdf5", demos=1, grasp_turn="needed")
    with pytest.raises(DatasetError, match="with --dagger the state-reactive expert labels"):
        CollectConfig(
            task="sort",
            out=tmp_path / "x.hdf5",
            demos=1,
            grasp_turn="needed",
            dagger=tmp_path / "policy.pt",
        )
    with pytest.raises(DatasetError, match="grasp turn must be one of"):
        CollectConfig(task="sort", out=tmp_path / "x.hdf5", demos=1, grasp_turn="least")
    out = str(tmp_path / "x.hdf5")
    result = run("collect", "stack", "--demos", "1", "--out", out, "--grasp-turn", "needed")
    assert_one_line_error(result, "--grasp-turn applies to the sort tasks")
    assert not Path(out).exists()
