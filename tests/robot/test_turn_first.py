"""Sort's turn first: the expert turns to its grasp yaw in place, where the camera sees the
object whole, before it moves over the object."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from automa_robot.collect import CollectConfig
from automa_robot.dataset import DatasetError
from automa_robot.episode import run_episode
from automa_robot.experts import SortExpert, wrap_half
from tests.robot.stored_settings import assert_cube_expert_refuses, assert_setting_is_stored
from tests.robot.test_cli_errors import assert_one_line_error, run
from tests.robot.test_turn_mistakes import closing_yaw

LARGE_TURN_SEED = 138  # a cereal box that needs a turn of some 58 degrees from home


def travel_when_turned(demo, grasp_yaw: float) -> float:
    """How far (metres, horizontally) the hand has come from its start when it first holds
    the grasp yaw within 4 degrees."""
    yaw = closing_yaw(demo)
    turned = int(np.argmax(np.abs(wrap_half(yaw - grasp_yaw)) < np.radians(4)))
    position = demo.arrays["labels/eef_pos"]
    return float(np.linalg.norm(position[turned, :2] - position[0, :2]))


def test_the_expert_turns_in_place_before_it_moves(sort_env) -> None:
    sort_env.reset(LARGE_TURN_SEED)
    expert = SortExpert(sort_env, grasp_turn="needed")
    grasp_yaw = expert.grasp_yaw()
    assert abs(wrap_half(grasp_yaw - expert.home_yaw)) > np.radians(45)

    first = run_episode(sort_env, LARGE_TURN_SEED, grasp_turn="needed", turn_first=True)
    on_the_way = run_episode(sort_env, LARGE_TURN_SEED, grasp_turn="needed")
    assert first.success and on_the_way.success
    np.testing.assert_array_equal(first.arrays["states"][0], on_the_way.arrays["states"][0])
    assert travel_when_turned(first, grasp_yaw) < 0.01
    assert travel_when_turned(on_the_way, grasp_yaw) > 0.03
    # Both close at the grasp yaw.
    for demo in (first, on_the_way):
        close = int(np.argmax(demo.arrays["actions"][:, -1] > 0))
        assert abs(wrap_half(closing_yaw(demo)[close] - grasp_yaw)) < np.radians(4)


def test_a_turn_first_is_refused_where_it_does_not_apply(tmp_path: Path, sort_env) -> None:
    with pytest.raises(ValueError, match="cannot also fall short"):
        SortExpert(sort_env, short_turn=0.3, turn_first=True)
    assert_cube_expert_refuses(turn_first=True)
    out = tmp_path / "x.hdf5"
    with pytest.raises(DatasetError, match="leave out --turn-mistakes or --turn-first"):
        CollectConfig(task="sort", out=out, demos=1, turn_first=True, turn_mistakes=0.5)
    with pytest.raises(DatasetError, match="with --dagger the policy drives"):
        CollectConfig(task="sort", out=out, demos=1, turn_first=True, dagger=tmp_path / "policy.pt")
    result = run("collect", "lift", "--demos", "1", "--out", str(out), "--turn-first")
    assert_one_line_error(result, "--turn-first applies to the sort tasks")
    assert not out.exists()


def test_the_dataset_records_the_order_and_a_merge_keeps_to_it(tmp_path: Path) -> None:
    assert_setting_is_stored(tmp_path / "sort-first.hdf5", "turn_first", True, "expert turns first")
