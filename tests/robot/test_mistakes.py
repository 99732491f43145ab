"""Demos with a deliberate miss: Stack lets go beside the cube, Sort grasps beside the object."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from automa_dsl.loader import load
from automa_robot.collect import CollectConfig, collect
from automa_robot.dataset import DatasetError
from automa_robot.episode import MISS_RANGE_M, draw_miss
from automa_robot.policy_data import DemoRecord, RobotSource
from automa_robot.policy_train import DataConfig, config_from_dict
from compiler.batch import make_batch
from compiler.config import ConfigError, ModelConfig
from compiler.losses import compute_losses
from compiler.lower import lower
from compiler.model import PlanModel
from tests.robot.test_cli_errors import assert_one_line_error, run
from tests.train.conftest import ROOT


def test_the_share_of_misses_and_their_distance() -> None:
    assert all(draw_miss(seed, 0.0) is None for seed in range(50))
    offsets = [draw_miss(seed, 1.0) for seed in range(50)]
    radii = np.array([np.hypot(*offset) for offset in offsets if offset is not None])
    assert len(radii) == 50
    assert np.all((radii >= MISS_RANGE_M[0]) & (radii <= MISS_RANGE_M[1]))
    half = [draw_miss(seed, 0.5) is not None for seed in range(400)]
    assert 0.4 < np.mean(half) < 0.6
    assert np.array_equal(draw_miss(11, 1.0), draw_miss(11, 1.0))


def record_with(imitate: list[int] | None) -> DemoRecord:
    steps = 8
    return DemoRecord(
        name="demo_0",
        seed=0,
        instruction="",
        slots={},
        observations={},
        actions=np.zeros((steps, 7), np.float32),
        objects=[{} for _ in range(steps)],
        fields={},
        imitate=None if imitate is None else np.array(imitate, bool),
    )


def test_a_chunk_reaching_into_the_miss_is_not_trained_on() -> None:
    record = record_with([1, 1, 1, 0, 0, 1, 1, 1])
    assert record.kept_rows(1).tolist() == [0, 1, 2, 5, 6, 7]
    # Steps 1 and 2 would be taught the miss's first actions through their chunks.
    assert record.kept_rows(3).tolist() == [0, 5, 6, 7]
    assert record_with(None).kept_rows(3).tolist() == list(range(8))


@pytest.fixture(scope="module")
def missed_stack(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One 64-px Stack demo whose expert misses its first placement."""
    out = tmp_path_factory.mktemp("mistakes") / "stack.hdf5"
    collect(CollectConfig(task="stack", out=out, demos=1, image_size=64, seed=3, mistakes=1.0))
    return out


def test_the_expert_misses_then_stacks(missed_stack: Path) -> None:
    with h5py.File(missed_stack, "r") as handle:
        assert handle["data"].attrs["mistakes"] == 1.0
        group = handle["data/demo_0"]
        imitate = group["labels/imitate"][:].astype(bool)
        grip = group["actions"][:, -1]
        points = group["labels/object_pos"][:]
    missed = np.flatnonzero(~imitate)
    assert len(missed) > 0 and np.array_equal(missed, np.arange(missed[0], missed[-1] + 1))
    releases = np.flatnonzero((grip[:-1] > 0) & (grip[1:] < 0)) + 1
    assert len(releases) >= 2
    assert not imitate[releases[0]], "the first release is part of the miss"
    assert imitate[releases[-1]], "the last release, onto the cube, is to be learnt"
    # After the miss the top cube lies beside the bottom one; at the end it is on it.
    beside = np.hypot(*(points[missed[-1], 0, :2] - points[missed[-1], 1, :2]))
    on_top = np.hypot(*(points[-1, 0, :2] - points[-1, 1, :2]))
    assert beside > 0.025 and on_top < 0.02


def test_training_leaves_out_the_miss(missed_stack: Path) -> None:
    hierarchy = load(ROOT / "hierarchies" / "stack.hier")
    plan = lower(hierarchy)
    source = RobotSource(missed_stack, hierarchy, plan, val_fraction=0.0)
    (record,) = source.train_records
    assert record.imitate is not None and not record.imitate.all()
    samples = source.training()
    assert len(samples) == len(record.kept_rows(plan.output_horizon)) < len(record.actions)
    assert len(samples.actions) == len(samples.objects) == len(samples)
    for name, value in samples.observations.items():
        assert len(value) == len(samples), name


def test_modules_learn_from_the_miss_and_the_controller_does_not(missed_stack: Path) -> None:
    hierarchy = load(ROOT / "hierarchies" / "stack.hier")
    plan = lower(hierarchy)
    source = RobotSource(missed_stack, hierarchy, plan, val_fraction=0.0, mistake_steps="modules")
    (record,) = source.train_records
    samples = source.training()
    imitated = record.imitated(plan.output_horizon)
    assert len(samples) == len(record.actions) > int(imitated.sum())
    assert samples.action_present is not None
    assert np.array_equal(samples.action_present, imitated)
    batch = make_batch(plan, samples, np.arange(len(samples)))
    assert np.array_equal(batch.present[plan.output].numpy(), imitated)
    # The localisers are supervised on the miss's steps too, wherever their cube is seen.
    localisers = [head.module for head in plan.heads if head.type == "point2d"]
    assert localisers
    assert any(bool(batch.present[m][~torch.from_numpy(imitated)].any()) for m in localisers)
    # The controller's loss reads only the imitated steps: the miss's actions do not count.
    model = PlanModel(
        plan, ModelConfig(width=16, heads=2, text_encoder="learned", image_channels=4)
    )
    with torch.no_grad():
        output = model(batch.inputs, need_attention=True)
    before = compute_losses(plan, output, batch).action
    batch.labels[plan.output][~torch.from_numpy(imitated)] += 5.0
    assert torch.isclose(compute_losses(plan, output, batch).action, before)
    with pytest.raises(ConfigError, match="mistake_steps must be one of skip, modules"):
        DataConfig(mistake_steps="all")
    # Left out of the saved config at "skip", so earlier runs' digests do not change.
    assert "mistake_steps" not in config_from_dict({}).to_dict()["data"]
    kept = config_from_dict({"data": {"mistake_steps": "modules"}})
    assert config_from_dict(kept.to_dict()) == kept


@pytest.fixture(scope="module", params=["lift", "sort"])
def missed_grasp(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One 64-px demo whose expert misses its first grasp."""
    out = tmp_path_factory.mktemp("mistakes") / f"{request.param}.hdf5"
    config = CollectConfig(task=request.param, out=out, demos=1, image_size=64, seed=4, mistakes=1)
    collect(config)
    return out


def test_the_expert_closes_beside_the_object_then_grasps_it(missed_grasp: Path) -> None:
    with h5py.File(missed_grasp, "r") as handle:
        assert handle["data"].attrs["mistakes"] == 1.0
        group = handle["data/demo_0"]
        imitate = group["labels/imitate"][:].astype(bool)
        grip = group["actions"][:, -1]
        hand = group["labels/eef_pos"][:]
        target = group["labels/object_pos"][:, 0]
    missed = np.flatnonzero(~imitate)
    assert len(missed) > 0 and missed[0] == 0, "the miss is the first grasp"
    assert np.array_equal(missed, np.arange(len(missed)))
    closes = np.flatnonzero((grip[:-1] < 0) & (grip[1:] > 0)) + 1
    assert len(closes) >= 2 and closes[0] in missed and closes[-1] not in missed
    # The missed grasp closes on air beside the object and leaves it where it stood.
    beside = np.hypot(*(hand[closes[0], :2] - target[closes[0], :2]))
    assert MISS_RANGE_M[0] - 0.01 < beside < MISS_RANGE_M[1] + 0.01
    assert np.linalg.norm(target[missed[-1]] - target[0]) < 0.005
    # The recovery starts by opening the empty hand, and ends with the object taken away.
    assert grip[missed[-1] + 1] < 0
    assert np.linalg.norm(target[-1] - target[0]) > 0.03


def test_held_is_off_through_the_missed_close_and_on_while_carrying(missed_grasp: Path) -> None:
    with h5py.File(missed_grasp, "r") as handle:
        group = handle["data/demo_0"]
        held = group["labels/held"][:]
        imitate = group["labels/imitate"][:].astype(bool)
        grip = group["actions"][:, -1]
        height = group["labels/object_pos"][:, 0, 2]
    assert held.dtype == np.int64 and set(np.unique(held)) == {0, 1}
    missed = np.flatnonzero(~imitate)
    assert not held[: missed[-1] + 1].any(), "the missed close is on air"
    # Lifted and in a closed hand: the demo carries it, so the pads are on it.
    carried = (height - height[0] > 0.03) & (grip > 0)
    assert carried.sum() > 5 and held[carried].mean() > 0.9
    assert not held[0]


def test_a_share_of_misses_outside_zero_to_one_is_refused(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="mistakes is a share of episodes"):
        CollectConfig(task="lift", out=tmp_path / "x.hdf5", demos=1, mistakes=-0.1)
    out = str(tmp_path / "x.hdf5")
    result = run("collect", "stack", "--demos", "1", "--out", out, "--mistakes", "2")
    assert_one_line_error(result, "mistakes is a share of episodes in [0, 1]")
    assert not Path(out).exists()
