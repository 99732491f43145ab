"""An episode is a function of its seed: two envs reset to one seed start in one state."""

from __future__ import annotations

import numpy as np
import pytest

from automa_robot.tasks import TaskEnv


def _start(task: str, seed: int) -> tuple[np.ndarray, np.ndarray]:
    task_env = TaskEnv(task, image_size=0)
    try:
        task_env.reset(seed)
        sim = task_env.env.sim
        return np.array(sim.data.qpos), np.array(task_env.object_points())
    finally:
        task_env.env.close()


@pytest.mark.parametrize("task", ["lift", "sort", "sort_dist"])
def test_one_seed_gives_one_start_state(task: str) -> None:
    qpos, points = _start(task, 11)
    again_qpos, again_points = _start(task, 11)
    np.testing.assert_array_equal(qpos, again_qpos)
    np.testing.assert_array_equal(points, again_points)
    other_qpos, _ = _start(task, 12)
    assert not np.array_equal(qpos, other_qpos)


def test_the_arm_start_pose_varies_with_the_seed_in_sort() -> None:
    # PickPlace's start-pose jitter stays; it is only drawn from the episode's seed now.
    arms = [_start("sort", seed)[0][:7] for seed in (1, 2)]
    assert 0 < np.abs(arms[0] - arms[1]).max() < 0.2
