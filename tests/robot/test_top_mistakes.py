"""Sort's landings on the top: the first descent comes down off the centre, one finger onto
the object's top, and rises when it rests there; only the rise is learnt."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from automa_robot.collect import CollectConfig
from automa_robot.dataset import DatasetError
from automa_robot.episode import (
    TOP_OVERSHOOT_RANGE_M,
    TOP_TURN_ERROR_RANGE,
    draw_top_landing,
    run_episode,
)
from automa_robot.experts import SortExpert, TopLanding, make_expert, wrap_half
from automa_robot.tasks import TaskEnv
from tests.robot.stored_settings import assert_setting_is_stored
from tests.robot.test_cli_errors import assert_one_line_error, run
from tests.robot.test_turn_mistakes import closing_yaw

MILK_SEED = 11  # a milk carton, 14.4 cm tall; its landing comes unturned
CEREAL_SEED = 12  # a cereal box whose landing comes 35 degrees off the grasp yaw


def test_the_share_and_the_shape_of_the_landings() -> None:
    assert all(draw_top_landing(seed, 0.0) is None for seed in range(50))
    landings = [draw_top_landing(seed, 1.0) for seed in range(200)]
    assert all(landing is not None for landing in landings)
    drawn = [landing for landing in landings if landing is not None]
    low, high = TOP_OVERSHOOT_RANGE_M
    assert all(low <= landing.overshoot_m <= high for landing in drawn)
    assert {landing.side for landing in drawn} == {-1.0, 1.0}
    turned = [abs(landing.turn_error) for landing in drawn if landing.turn_error != 0.0]
    assert 0.35 < len(turned) / len(drawn) < 0.65
    assert all(TOP_TURN_ERROR_RANGE[0] <= error <= TOP_TURN_ERROR_RANGE[1] for error in turned)
    half = [draw_top_landing(seed, 0.5) is not None for seed in range(400)]
    assert 0.4 < np.mean(half) < 0.6
    assert draw_top_landing(7, 1.0) == draw_top_landing(7, 1.0)


def landing_steps(demo) -> tuple[int, int]:
    """The first and last step of the demo's one deliberate (not imitated) run."""
    imitate = demo.arrays["labels/imitate"].astype(bool)
    missed = np.flatnonzero(~imitate)
    assert len(missed) > 0 and np.array_equal(missed, np.arange(missed[0], missed[-1] + 1))
    return int(missed[0]), int(missed[-1])


def test_the_hand_rests_on_the_cartons_top_beside_its_centre_and_rises(sort_env) -> None:
    demo = run_episode(sort_env, MILK_SEED, grasp_turn="needed", turn_first=True, top_mistakes=1)
    assert sort_env.episode.object_names[0] == "milk"
    assert demo.success
    first, last = landing_steps(demo)
    hand = demo.arrays["labels/eef_pos"]
    carton = demo.arrays["labels/object_pos"][:, 0]
    half_height = sort_env.named_object_box().half_extents[2]
    # Where the landing ends, the hand rests on the top, off the centre across.
    assert np.hypot(*(hand[last, :2] - carton[last, :2])) > 0.015
    assert hand[last, 2] - carton[last, 2] > half_height - 0.01
    # The first step learnt after it goes up. The push leaves the carton standing: its centre
    # is back at its height (fallen over, it would be some 5 cm lower).
    assert demo.arrays["actions"][last + 1, 2] > 0.3
    assert abs(carton[last + 10, 2] - carton[0, 2]) < 0.003
    # Then the grasp: the hand closes over the centre.
    close = first + int(np.argmax(demo.arrays["actions"][first:, -1] > 0))
    assert close > last
    assert np.hypot(*(hand[close, :2] - carton[close, :2])) < 0.01


def test_a_turned_landing_comes_down_off_the_grasp_yaw_and_grasps_at_it(sort_env) -> None:
    sort_env.reset(CEREAL_SEED)
    expert = SortExpert(sort_env, grasp_turn="needed")
    grasp_yaw = expert.grasp_yaw()
    landing = draw_top_landing(CEREAL_SEED, 1.0)
    assert landing is not None and abs(landing.turn_error) > np.radians(25)
    demo = run_episode(sort_env, CEREAL_SEED, grasp_turn="needed", turn_first=True, top_mistakes=1)
    assert sort_env.episode.object_names[0] == "cereal"
    assert demo.success
    _, last = landing_steps(demo)
    yaw = closing_yaw(demo)
    assert abs(wrap_half(yaw[last] - grasp_yaw - landing.turn_error)) < np.radians(5)
    close = last + int(np.argmax(demo.arrays["actions"][last:, -1] > 0))
    assert abs(wrap_half(yaw[close] - grasp_yaw)) < np.radians(5)


def test_a_landing_is_refused_where_it_does_not_apply(tmp_path: Path) -> None:
    out = tmp_path / "x.hdf5"
    with pytest.raises(DatasetError, match="top mistakes is a share of episodes in"):
        CollectConfig(task="sort", out=out, demos=1, top_mistakes=1.5)
    with pytest.raises(DatasetError, match="with --dagger the policy drives"):
        CollectConfig(task="sort", out=out, demos=1, top_mistakes=0.5, dagger=tmp_path / "p.pt")
    lift = TaskEnv("lift", image_size=32)
    try:
        lift.reset(0)
        with pytest.raises(ValueError, match="applies to the sort tasks"):
            make_expert(lift, top_landing=TopLanding(1.0, 0.01, 0.0))
    finally:
        lift.close()
    result = run("collect", "stack", "--demos", "1", "--out", str(out), "--top-mistakes", "0.5")
    assert_one_line_error(result, "--top-mistakes applies to the sort tasks")
    assert not out.exists()


def test_the_dataset_records_the_share_and_a_merge_keeps_to_it(tmp_path: Path) -> None:
    assert_setting_is_stored(
        tmp_path / "sort-top.hdf5", "top_mistakes", 0.5, "collected with top mistakes 0.5"
    )
