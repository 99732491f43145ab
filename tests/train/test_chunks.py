"""Action chunks: `action(N, horizon=H)` targets from demos, and their ensemble in a rollout."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from automa_dsl.loader import load
from automa_robot.chunks import ChunkEnsemble, action_chunks
from automa_robot.policy_data import RobotSource, z_parameters
from automa_robot.policy_train import ConfigError, check_action_weights
from compiler.config import LossConfig
from compiler.losses import weighted_action_loss
from compiler.lower import lower
from tests.train.conftest import LIFT, TINY, automa

CHUNKED = LIFT.read_text().replace("action(7)", "action(7, horizon=3)")


def test_chunks_are_the_next_steps_and_repeat_the_last() -> None:
    actions = np.arange(10, dtype=np.float32).reshape(5, 2)
    chunks = action_chunks(actions, 3)
    assert chunks.shape == (5, 3, 2)
    assert np.array_equal(chunks[0], actions[0:3])
    assert np.array_equal(chunks[3], actions[[3, 4, 4]])
    assert np.array_equal(chunks[4], actions[[4, 4, 4]])
    assert action_chunks(actions, 1) is actions


def test_ensemble_averages_every_chunk_covering_the_step() -> None:
    ensemble = ChunkEnsemble(3, decay=0.0)
    # A chunk made at step s predicts s + i for step s + i; a second, disagreeing one adds 6.
    assert ensemble.step(np.array([[0.0], [1.0], [2.0]]))[0] == 0.0
    assert ensemble.step(np.array([[7.0], [8.0], [9.0]]))[0] == pytest.approx((1 + 7) / 2)
    assert ensemble.step(np.array([[2.0], [3.0], [4.0]]))[0] == pytest.approx((2 + 8 + 2) / 3)
    # Only the last three chunks cover a step: the first one has run out.
    assert ensemble.step(np.array([[3.0], [4.0], [5.0]]))[0] == pytest.approx((9 + 3 + 3) / 3)
    ensemble.reset()
    assert ensemble.step(np.array([[5.0], [0.0], [0.0]]))[0] == 5.0


def test_ensemble_weights_the_oldest_chunk_most() -> None:
    ensemble = ChunkEnsemble(2, decay=1.0)
    ensemble.step(np.array([[0.0], [0.0]]))
    action = ensemble.step(np.array([[1.0], [1.0]]))[0]
    assert action == pytest.approx(np.exp(-1.0) / (1.0 + np.exp(-1.0)))
    with pytest.raises(ValueError, match="chunk of 2 steps"):
        ensemble.step(np.zeros((3, 1)))


def test_a_steep_decay_acts_on_one_chunk_without_overflow() -> None:
    oldest, newest = ChunkEnsemble(3, decay=1000.0), ChunkEnsemble(3, decay=-1000.0)
    for value in (1.0, 2.0, 3.0):
        chunk = np.full((3, 1), value)
        first, last = oldest.step(chunk)[0], newest.step(chunk)[0]
    assert first == 1.0 and last == 3.0


def test_training_targets_are_normalised_chunks(lift_data: Path) -> None:
    hierarchy = load(CHUNKED)
    plan = lower(hierarchy)
    source = RobotSource(lift_data, hierarchy, plan, val_fraction=0.0)
    demos = source.training()
    mean, std = z_parameters(source.stats["action"])
    record = source.train_records[0]
    expected = (action_chunks(record.actions, 3) - mean) / std
    assert demos.actions is not None
    assert np.allclose(demos.actions[: len(record.actions)], expected, atol=1e-5)


def test_a_chunked_policy_trains_and_acts(
    lift_data: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    from automa_robot.rollout import Policy

    hier = tmp_path / "lift_chunked.hier"
    hier.write_text(CHUNKED)
    run = tmp_path / "run"
    status = automa(
        "train", str(hier), "--data", str(lift_data), "--steps", "2", "--batch-size", "2",
        "--out", str(run), "--quiet", *TINY,
    )  # fmt: skip
    assert status == 0
    capsys.readouterr()
    policy = Policy.load(run / "latest.ckpt")
    assert policy.horizon == 3 and policy.plan.head("CTRL").dim == 21
    status = automa(
        "eval", str(run / "latest.ckpt"), "--trials", "1", "--max-steps", "4", "--quiet", "--json",
    )  # fmt: skip
    captured = capsys.readouterr()
    assert status == 0, captured.err
    report = json.loads(captured.out)
    assert report["trials"] == 1 and report["policy_ms_per_step"] > 0
    assert report["action_horizon"] == 3 and report["ensemble_decay"] == 0.01
    log = run / "eval_lift.jsonl"
    status = automa(
        "eval", str(run / "latest.ckpt"), "--trials", "1", "--max-steps", "4", "--quiet",
        "--json", "--ensemble-decay", "-2.5", "--log", str(run / "newest.jsonl"),
    )  # fmt: skip
    captured = capsys.readouterr()
    assert status == 0, captured.err
    assert json.loads(captured.out)["ensemble_decay"] == -2.5
    assert json.loads((run / "newest.jsonl").read_text())["ensemble_decay"] == -2.5
    assert json.loads(log.read_text())["ensemble_decay"] == 0.01


def test_per_dimension_loss_weights_count_the_dimensions_of_one_step() -> None:
    plan = lower(load(CHUNKED))
    head = plan.head("CTRL")
    assert (head.dim, head.horizon, head.step_dim) == (21, 3, 7)
    # Seven weights, one per action dimension, tiled over the three steps of the chunk.
    only_grip = LossConfig(action_dim_weights=(0, 0, 0, 0, 0, 0, 1))
    error = torch.zeros(1, 21)
    error[0, 6::7] = torch.tensor([1.0, 2.0, 3.0])  # the gripper of each step
    error[0, 0] = 50.0  # dx: weighs nothing
    loss = weighted_action_loss(head, error, torch.zeros(1, 21), None, only_grip)
    assert loss.item() == pytest.approx(2.0)
    check_action_weights(only_grip, plan)
    turn_only = LossConfig(action_magnitude_weight=(0, 0, 0, 0, 0, 1, 0))
    check_action_weights(turn_only, plan)
    with pytest.raises(ConfigError, match="has 21 weights, but `CTRL` predicts 7 action"):
        check_action_weights(LossConfig(action_magnitude_weight=(1.0,) * 21), plan)
