"""Sort's jittered grasps: the first grasp closes off the object's centre and turned off its
grasp yaw, as cloned policies grip; when it holds, the carry is learnt, never its approach."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from automa_robot.collect import CollectConfig
from automa_robot.dataset import DatasetError
from automa_robot.episode import (
    JITTER_OFFSET_RANGE_M,
    JITTER_TURN_MAX,
    draw_grasp_jitter,
    run_episode,
)
from automa_robot.experts import GraspJitter, SortExpert, wrap_half
from tests.robot.stored_settings import assert_cube_expert_refuses, assert_setting_is_stored
from tests.robot.test_cli_errors import assert_one_line_error, run
from tests.robot.test_turn_mistakes import closing_yaw

BREAD_SEED = 1  # a bread whose jittered grasp holds at once and is lifted
CEREAL_SEED = 5  # a cereal box whose pads settle on it only as the hand rises


def test_the_share_and_the_size_of_the_jitters() -> None:
    assert all(draw_grasp_jitter(seed, 0.0) is None for seed in range(50))
    drawn = [draw_grasp_jitter(seed, 1.0) for seed in range(200)]
    jitters = [jitter for jitter in drawn if jitter is not None]
    assert len(jitters) == 200
    low, high = JITTER_OFFSET_RANGE_M
    assert all(low <= np.hypot(*jitter.offset) <= high for jitter in jitters)
    assert all(abs(jitter.turn_error) <= JITTER_TURN_MAX for jitter in jitters)
    # Every direction off the centre, and turned both ways.
    angles = [np.arctan2(jitter.offset[1], jitter.offset[0]) for jitter in jitters]
    assert np.histogram(angles, bins=4, range=(-np.pi, np.pi))[0].min() > 30
    assert min(j.turn_error for j in jitters) < 0 < max(j.turn_error for j in jitters)
    half = [draw_grasp_jitter(seed, 0.5) is not None for seed in range(400)]
    assert 0.4 < np.mean(half) < 0.6
    assert draw_grasp_jitter(7, 1.0) == draw_grasp_jitter(7, 1.0)


@pytest.mark.parametrize("seed", [BREAD_SEED, CEREAL_SEED])
def test_a_jittered_grasp_closes_off_the_centre_and_only_its_carry_is_learnt(
    sort_env, seed: int
) -> None:
    sort_env.reset(seed)
    grasp_yaw = SortExpert(sort_env, grasp_turn="needed").grasp_yaw()
    jitter = draw_grasp_jitter(seed, 1.0)
    assert jitter is not None and np.hypot(*jitter.offset) > 0.007
    demo = run_episode(sort_env, seed, grasp_turn="needed", turn_first=True, grasp_jitter=1.0)
    assert demo.success
    actions = demo.arrays["actions"]
    close = int(np.argmax(actions[:, -1] > 0))
    hand = demo.arrays["labels/eef_pos"]
    held = demo.arrays["labels/object_pos"][:, 0]
    # The hand closes where the jitter put it, off the centre, and turned off the grasp yaw.
    assert np.linalg.norm(hand[close, :2] - held[close, :2] - jitter.offset) < 0.005
    assert abs(wrap_half(closing_yaw(demo)[close] - grasp_yaw - jitter.turn_error)) < np.radians(2)
    # One unlearnt run, the approach and the close; everything after it is learnt, the rise
    # (or, where the pads settled only on the way up, the carry) included.
    imitate = demo.arrays["labels/imitate"].astype(bool)
    unlearnt = np.flatnonzero(~imitate)
    assert np.array_equal(unlearnt, np.arange(unlearnt[0], unlearnt[-1] + 1))
    assert unlearnt[0] < close < unlearnt[-1]
    carried = int(np.flatnonzero(np.hypot(*(held[:, :2] - held[0, :2]).T) > 0.03)[0])
    assert unlearnt[-1] < carried, "the carry to the bin is learnt"
    if seed == BREAD_SEED:
        lifted = int(np.flatnonzero(held[:, 2] - held[0, 2] > 0.01)[0])
        assert unlearnt[-1] < lifted, "a grasp that holds at once has its rise learnt"
        assert actions[unlearnt[-1] + 1, 2] > 0.3


def test_a_jitter_is_refused_where_it_does_not_apply(tmp_path: Path) -> None:
    out = tmp_path / "x.hdf5"
    with pytest.raises(DatasetError, match="grasp jitter is a share of episodes in"):
        CollectConfig(task="sort", out=out, demos=1, grasp_jitter=1.5)
    with pytest.raises(DatasetError, match="with --dagger the policy drives"):
        CollectConfig(task="sort", out=out, demos=1, grasp_jitter=0.5, dagger=tmp_path / "p.pt")
    assert_cube_expert_refuses(jitter=GraspJitter((0.01, 0.0), 0.0))
    result = run("collect", "lift", "--demos", "1", "--out", str(out), "--grasp-jitter", "0.5")
    assert_one_line_error(result, "--grasp-jitter applies to the sort tasks")
    assert not out.exists()


def test_the_dataset_records_the_share_and_a_merge_keeps_to_it(tmp_path: Path) -> None:
    assert_setting_is_stored(
        tmp_path / "sort-jitter.hdf5", "grasp_jitter", 0.5, "collected with grasp jitter 0.5"
    )
