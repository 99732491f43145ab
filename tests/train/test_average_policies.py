"""`automa eval --average-with`: a policy that acts on the mean of several runs' chunks."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tests.train.conftest import LIFT, TINY, automa

CHUNKED = LIFT.read_text().replace("action(7)", "action(7, horizon=3)")


@pytest.fixture(scope="module")
def runs(lift_data: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Two chunked Lift runs that differ by their seeds, and one that predicts one step."""
    root = tmp_path_factory.mktemp("average")
    chunked = root / "lift_chunked.hier"
    chunked.write_text(CHUNKED)
    found = {}
    for name, hierarchy, seed in (
        ("first", chunked, "0"),
        ("second", chunked, "1"),
        ("one_step", LIFT, "0"),
    ):
        status = automa(
            "train", str(hierarchy), "--data", str(lift_data), "--steps", "2",
            "--batch-size", "2", "--seed", seed, "--init-seed", seed,
            "--out", str(root / name), "--quiet", *TINY,
        )  # fmt: skip
        assert status == 0
        found[name] = root / name / "latest.ckpt"
    return found


def test_an_averaged_policy_acts_on_the_mean_of_the_chunks(runs: dict[str, Path]) -> None:
    from automa_robot.rollout import Policy, load_policy
    from automa_robot.tasks import TaskEnv

    first, second = Policy.load(runs["first"]), Policy.load(runs["second"])
    averaged = load_policy(str(runs["first"]), (str(runs["second"]),))
    task_env = TaskEnv("lift", "Panda", 128, "agentview")
    try:
        episode = task_env.reset(11)
        obs, instruction = task_env.last_obs, episode.instruction
        own = first.chunk(obs, instruction, task_env)[0]
        other = second.chunk(obs, instruction, task_env)[0]
        averaged.reset()
        action, _ = averaged.act(obs, instruction, task_env)
    finally:
        task_env.close()
    assert not np.allclose(own, other), "the two seeds should give two different policies"
    # The first step is covered by one chunk only, so the action is its first row.
    expected = np.clip((own[0] + other[0]) / 2, -1.0, 1.0)
    assert np.allclose(action, expected, atol=1e-5)


def test_an_averaged_policy_draws_every_policys_attention(runs: dict[str, Path]) -> None:
    from automa_robot.rollout import Policy, load_policy
    from automa_robot.tasks import TaskEnv

    second = Policy.load(runs["second"])
    alone = Policy.load(runs["first"])
    averaged = load_policy(str(runs["first"]), (str(runs["second"]),))
    task_env = TaskEnv("lift", "Panda", 128, "agentview")
    try:
        episode = task_env.reset(11)
        obs, instruction = task_env.last_obs, episode.instruction
        _, own = second.act(obs, instruction, task_env, attention=True)
        _, extras = averaged.act(obs, instruction, task_env, attention=True)
        _, single = alone.act(obs, instruction, task_env, attention=True)
        frame = averaged.video_frame(obs, extras)
        closing = averaged.video_frame(obs, {})
        single_frame = alone.video_frame(obs, single)
    finally:
        task_env.close()
    (partner,) = extras["partners"]
    assert set(partner["attention"]) == {"RedLoc"}
    assert np.allclose(partner["attention"]["RedLoc"], own["attention"]["RedLoc"])
    assert np.allclose(partner["points"]["RedLoc"], own["points"]["RedLoc"])
    assert frame is not None and closing is not None and single_frame is not None
    # One panel per policy, and the closing frames (no readings) keep the video's size.
    assert frame.shape[1] == 2 * single_frame.shape[1]
    assert closing.shape == frame.shape
    width = single_frame.shape[1]
    assert np.array_equal(frame[:, :width], single_frame)
    assert not np.array_equal(frame[:, width:], closing[:, width:]), "no attention drawn"


def test_eval_averages_and_logs_which_policies_ran(
    runs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    from automa_robot.rollout import policy_id

    first, second = str(runs["first"]), str(runs["second"])
    log = tmp_path / "averaged.jsonl"
    status = automa(
        "eval", first, "--average-with", second, "--trials", "1", "--max-steps", "3",
        "--log", str(log), "--quiet", "--json",
    )  # fmt: skip
    captured = capsys.readouterr()
    assert status == 0, captured.err
    assert json.loads(captured.out)["averaged_with"] == [second]
    trial = json.loads(log.read_text())
    assert trial["policy_id"] == policy_id(second, first) != policy_id(first)
    # A log of the averaged policy does not resume as the single one.
    status = automa(
        "eval", first, "--trials", "1", "--max-steps", "3", "--log", str(log), "--resume",
        "--quiet",
    )  # fmt: skip
    assert status == 2
    assert "was run by another checkpoint" in capsys.readouterr().err


def test_eval_refuses_policies_that_cannot_be_averaged(
    runs: dict[str, Path], capsys: pytest.CaptureFixture
) -> None:
    first = str(runs["first"])
    status = automa("eval", first, "--average-with", str(runs["one_step"]), "--trials", "1")
    error = capsys.readouterr().err
    assert status == 2
    assert "predicts 1 step of 7 action values at a time" in error
    assert "Traceback" not in error and len(error.strip().splitlines()) == 1
    # The same file spelt another way is still the policy being evaluated.
    folder = runs["first"].parent
    same_file = str(folder / ".." / folder.name / runs["first"].name)
    assert same_file != first
    status = automa("eval", first, "--average-with", same_file, "--trials", "1")
    assert status == 2
    assert "is the policy being evaluated" in capsys.readouterr().err
    status = automa(
        "eval", first, "--average-with", str(runs["second"]), "--average-with",
        str(runs["second"]), "--trials", "1",
    )  # fmt: skip
    assert status == 2
    assert "is given twice" in capsys.readouterr().err
