"""Sort's opening low: after its deliberate miss the expert opens the empty hand where it
closed, so no learnt step shows a closed hand opening at the travel height."""

from __future__ import annotations

from pathlib import Path

import pytest

from automa_robot.collect import CollectConfig
from automa_robot.dataset import DatasetError
from automa_robot.episode import draw_miss
from automa_robot.experts import CLOSED, OPEN, SAFE_Z, make_expert
from automa_robot.tasks import TaskEnv
from tests.robot.stored_settings import assert_cube_expert_refuses, assert_setting_is_stored
from tests.robot.test_cli_errors import assert_one_line_error, run

SEED = 2


def recovery_start(task_env: TaskEnv, open_low: bool) -> tuple[int, float, float, float]:
    """Step the expert of an episode with a deliberate miss up to its first learnt step
    after the miss: that step's index, the hand's height there, and the grip of the step
    before it and of it."""
    task_env.reset(SEED)
    expert = make_expert(
        task_env, draw_miss(SEED, 1.0), "needed", turn_first=True, open_low=open_low
    )
    missed = False
    grip_before = 0.0
    for step, action in enumerate(expert.actions()):
        missed = missed or not expert.imitate
        if missed and expert.imitate:
            return step, float(expert.eef_pos()[2]), grip_before, float(action[-1])
        grip_before = float(action[-1])
        task_env.step(action)
    raise AssertionError("the expert never recovered from its miss")


def test_the_miss_opens_where_it_closed(sort_env) -> None:
    high_step, high_z, *high_grips = recovery_start(sort_env, open_low=False)
    low_step, low_z, *low_grips = recovery_start(sort_env, open_low=True)
    # Both recoveries start by opening the hand, which closed on nothing just before.
    assert high_grips == low_grips == [CLOSED, OPEN]
    assert high_z > SAFE_Z - 0.03
    assert low_z < SAFE_Z - 0.08
    # Opening low leaves out the unlearnt rise.
    assert low_step < high_step


def test_opening_low_is_refused_where_it_means_nothing(tmp_path: Path) -> None:
    out = tmp_path / "x.hdf5"
    with pytest.raises(DatasetError, match="with --mistakes 0 there is none"):
        CollectConfig(task="sort", out=out, demos=1, open_low=True)
    with pytest.raises(DatasetError, match="with --dagger the policy drives"):
        CollectConfig(
            task="sort", out=out, demos=1, mistakes=0.5, open_low=True, dagger=tmp_path / "p.pt"
        )
    assert_cube_expert_refuses(open_low=True)
    result = run(
        "collect", "lift", "--demos", "1", "--out", str(out), "--mistakes", "0.5", "--open-low"
    )
    assert_one_line_error(result, "--open-low applies to the sort tasks")
    assert not out.exists()


def test_the_dataset_records_it_and_a_merge_keeps_to_it(tmp_path: Path) -> None:
    assert_setting_is_stored(
        tmp_path / "sort-low.hdf5", "open_low", True, "expert opens low", mistakes=1.0
    )
