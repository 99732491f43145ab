"""Sort's short turns: the first approach comes above the object turned too little, then the
expert turns the rest in place, and only the turn in place is learnt."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from automa_robot.collect import CollectConfig
from automa_robot.dataset import DatasetError
from automa_robot.episode import draw_miss, draw_short_turn, run_episode
from automa_robot.experts import SortExpert, make_expert, wrap_half
from automa_robot.tasks import TaskEnv
from tests.robot.stored_settings import assert_setting_is_stored
from tests.robot.test_cli_errors import assert_one_line_error, run

CEREAL_SEED = 103  # a cereal box that needs a turn of some 23 degrees from home


def closing_yaw(demo) -> np.ndarray:
    """The yaw (radians) the fingers close along at every recorded step."""
    closing = Rotation.from_quat(demo.arrays["labels/eef_quat"]).as_matrix()[:, :, 0]
    return np.arctan2(closing[:, 1], closing[:, 0])


def test_a_short_first_approach_turns_the_rest_in_place_and_only_that_is_learnt(sort_env):
    sort_env.reset(CEREAL_SEED)
    expert = SortExpert(sort_env, grasp_turn="needed")
    grasp_yaw, home_yaw = expert.grasp_yaw(), expert.home_yaw
    assert abs(wrap_half(grasp_yaw - home_yaw)) > np.radians(20)

    demo = run_episode(sort_env, CEREAL_SEED, grasp_turn="needed", turn_mistakes=1.0)
    assert demo.success
    imitate = demo.arrays["labels/imitate"].astype(bool)
    short = int(np.argmax(imitate))
    assert short > 5 and imitate[short:].all(), "one excluded prefix: the short approach"
    yaw = closing_yaw(demo)
    share = draw_short_turn(CEREAL_SEED, 1.0)
    assert share is not None
    # Where the short approach ends, the hand is turned that share of the way.
    made = wrap_half(yaw[short] - home_yaw) / wrap_half(grasp_yaw - home_yaw)
    assert made == pytest.approx(share, abs=0.15)
    # The first learnt steps turn the hand in place above the object.
    position = demo.arrays["labels/eef_pos"]
    turning = slice(short, short + 8)
    assert np.abs(demo.arrays["actions"][turning, 5]).min() > 0.1
    assert np.linalg.norm(position[short + 8] - position[short]) < 0.01
    # By the close it is at the grasp yaw, as in a demo with no short turn.
    close = int(np.argmax(demo.arrays["actions"][:, -1] > 0))
    assert abs(wrap_half(yaw[close] - grasp_yaw)) < np.radians(4)


def test_short_turns_leave_the_scene_as_it_was_and_draw_from_their_own_stream(sort_env):
    plain = run_episode(sort_env, CEREAL_SEED, grasp_turn="needed")
    short = run_episode(sort_env, CEREAL_SEED, grasp_turn="needed", turn_mistakes=1.0)
    np.testing.assert_array_equal(plain.arrays["states"][0], short.arrays["states"][0])
    assert "labels/imitate" not in plain.arrays
    assert not short.arrays["labels/imitate"].all()
    # Which episodes miss does not follow which turn short.
    misses = [draw_miss(seed, 0.5) is None for seed in range(200)]
    shorts = [draw_short_turn(seed, 0.5) is None for seed in range(200)]
    assert misses != shorts
    shares = [draw_short_turn(seed, 0.5) for seed in range(200)]
    drawn = [share for share in shares if share is not None]
    assert 70 < len(drawn) < 130
    assert all(0.0 <= share < 0.6 for share in drawn)


def test_a_turn_too_small_to_shorten_is_left_whole(sort_env):
    sort_env.reset(0)  # the round can: the needed rule does not turn for it
    expert = SortExpert(sort_env, grasp_turn="needed", short_turn=0.3)
    assert expert.short_yaw() is None
    demo = run_episode(sort_env, 0, grasp_turn="needed", turn_mistakes=1.0)
    assert demo.arrays["labels/imitate"].all()


def test_a_short_turn_is_refused_where_it_does_not_apply(tmp_path: Path, sort_env) -> None:
    with pytest.raises(ValueError, match="share of the turn"):
        SortExpert(sort_env, short_turn=1.5)
    lift = TaskEnv("lift", image_size=32)
    try:
        lift.reset(0)
        with pytest.raises(ValueError, match="applies to the sort tasks"):
            make_expert(lift, short_turn=0.3)
    finally:
        lift.close()
    with pytest.raises(DatasetError, match="turn mistakes is a share"):
        CollectConfig(task="sort", out=tmp_path / "x.hdf5", demos=1, turn_mistakes=2.0)
    with pytest.raises(DatasetError, match="with --dagger the policy drives"):
        CollectConfig(
            task="sort",
            out=tmp_path / "x.hdf5",
            demos=1,
            turn_mistakes=0.5,
            dagger=tmp_path / "policy.pt",
        )
    out = str(tmp_path / "x.hdf5")
    result = run("collect", "stack", "--demos", "1", "--out", out, "--turn-mistakes", "0.5")
    assert_one_line_error(result, "--turn-mistakes applies to the sort tasks")
    assert not Path(out).exists()


def test_the_dataset_records_the_share_and_a_merge_keeps_to_it(tmp_path: Path) -> None:
    out = tmp_path / "sort-short.hdf5"
    assert_setting_is_stored(out, "turn_mistakes", 0.5, "collected with turn mistakes 0.5")
    with h5py.File(out, "r") as handle:
        assert "imitate" in handle["data/demo_0/labels"]
