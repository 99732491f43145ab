"""The scripted experts' own behaviour on the real simulator."""

from __future__ import annotations

import numpy as np
import pytest

from automa_robot.experts import CLOSED, STALL_STEPS, make_expert
from automa_robot.tasks import TaskEnv


@pytest.mark.parametrize(("seed", "name"), [(0, "can"), (11, "milk")])
def test_the_sort_expert_closes_as_soon_as_its_descent_stops(seed: int, name: str) -> None:
    # The hand comes to rest on the can's and the carton's top short of its aim. A close
    # that waited for the move to time out came some 35 still steps later, a wait no
    # camera frame shows the end of.
    task_env = TaskEnv("sort", image_size=64)
    try:
        episode = task_env.reset(seed)
        assert name in episode.instruction
        expert = make_expert(task_env)
        heights = [expert.eef_pos()[2]]
        for action in expert.actions():
            if action[-1] == CLOSED:
                break
            task_env.step(action)
            heights.append(expert.eef_pos()[2])
        else:
            pytest.fail("the expert never closed")
        assert len(heights) > 20
        still = 0
        for drop in -np.diff(heights)[::-1]:
            if drop > 0.0005:
                break
            still += 1
        assert still <= STALL_STEPS + 1
    finally:
        task_env.close()
