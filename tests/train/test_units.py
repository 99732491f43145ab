"""Small pieces: the Wilson interval, the pose canonicalisation, augmentation, configs."""

from __future__ import annotations

import numpy as np
import pytest


def test_wilson_interval() -> None:
    from automa_robot.rollout import wilson_interval

    low, high = wilson_interval(8, 10)
    assert low == pytest.approx(0.4902, abs=1e-3) and high == pytest.approx(0.9433, abs=1e-3)
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == 1.0


def test_canonical_pose_is_the_same_rotation_and_continuous() -> None:
    from scipy.spatial.transform import Rotation

    from automa_robot.policy_data import canonical_pose

    axis = np.array([1.0, 1.0, 0.0]) / np.sqrt(2)
    poses = np.zeros((2, 7), np.float32)
    poses[0, 3:6] = axis * (np.pi - 0.01)
    poses[1, 3:6] = -axis * (np.pi - 0.01)  # nearly the same rotation, the far side
    fixed = canonical_pose(poses)
    for before, after in zip(poses, fixed, strict=True):
        a = Rotation.from_rotvec(before[3:6]).as_matrix()
        b = Rotation.from_rotvec(after[3:6]).as_matrix()
        assert np.allclose(a, b, atol=1e-5)
    assert np.linalg.norm(fixed[0, 3:6] - fixed[1, 3:6]) < 0.05


def test_shift_moves_point_labels_with_the_image() -> None:
    from automa_dsl.loader import analyse_path
    from automa_robot.policy_train import BatchPlan, RunConfig, World
    from compiler.batch import Demos
    from compiler.lower import lower
    from tests.train.conftest import LIFT

    plan = lower(analyse_path(LIFT).hierarchy, "hard")
    images = np.zeros((1, 3, 128, 128), np.uint8)
    images[0, :, 60, 70] = 255  # one bright pixel at (u, v) = (70, 60)
    demos = Demos(
        ["lift the red block"],
        {"Image": images, "EE": np.zeros((1, 7), np.float32)},
        np.zeros((1, 7), np.float32),
        [{"red": (70.0, 60.0)}],
        {"robot0_eef_pose": np.zeros((1, 7), np.float32)},
    )
    config = RunConfig()
    config = type(config)(
        **{
            **config.__dict__,
            "train": type(config.train)(**{**config.train.__dict__, "batch_size": 1}),
            "data": type(config.data)(**{**config.data.__dict__, "shift": 4}),
        }
    )
    batches = BatchPlan(plan, demos, config, World(), action_only=False)
    for step in range(5):
        batch = batches(step)
        u, v = batch.labels["RedLoc"][0].tolist()
        assert batch.inputs["Image"][0, 0, int(v), int(u)] == 255


def test_config_round_trip() -> None:
    from automa_robot.policy_train import RunConfig, config_from_dict
    from compiler.config import ConfigError

    config = RunConfig()
    assert config_from_dict(config.to_dict()) == config
    with pytest.raises(ConfigError, match="baseline"):
        config_from_dict({"baseline": "resnet"})
    modattn = config_from_dict({"baseline": "modattn"}).effective()
    assert modattn.mask == "none" and modattn.train.loss.subtask_weight == 0


def test_image_shift_defaults_per_model() -> None:
    """Image-BC gets the usual ±4 px shift, the compiled model none; a set value wins."""
    from automa_robot.policy_train import config_from_dict

    assert config_from_dict({}).effective().data.shift == 0
    assert config_from_dict({"baseline": "modattn"}).effective().data.shift == 0
    assert config_from_dict({"baseline": "image-bc"}).effective().data.shift == 4
    assert config_from_dict({"data": {"shift": 2}}).effective().data.shift == 2
    assert (
        config_from_dict({"baseline": "image-bc", "data": {"shift": 0}}).effective().data.shift == 0
    )


def test_image_bc_shapes() -> None:
    import torch

    from automa_dsl.loader import analyse_path
    from compiler.baselines import ImageBCConfig, build_image_bc
    from compiler.lower import lower
    from tests.train.conftest import LIFT

    plan = lower(analyse_path(LIFT).hierarchy, "none")
    model = build_image_bc(plan, ImageBCConfig(base_width=16, text_encoder="learned"))
    out = model(
        {
            "Lang": ["lift the red block"] * 2,
            "Image": torch.zeros(2, 3, 128, 128, dtype=torch.uint8),
            "EE": torch.zeros(2, 7),
        }
    )
    assert out.predictions["CTRL"].shape == (2, 7)
    blocks = [b for b in model.blocks]
    assert len(blocks) == 8  # ResNet-18: BasicBlock x [2, 2, 2, 2]


def _noise_batches(noise: dict, rows: int = 16):  # noqa: ANN202
    from automa_dsl.loader import analyse_path
    from automa_robot.policy_train import BatchPlan, World, config_from_dict
    from compiler.batch import Demos
    from compiler.lower import lower
    from tests.train.conftest import LIFT

    plan = lower(analyse_path(LIFT).hierarchy, "hard")
    demos = Demos(
        ["lift the red block"] * rows,
        {
            "Image": np.zeros((rows, 3, 128, 128), np.uint8),
            "EE": np.arange(rows * 7, dtype=np.float32).reshape(rows, 7),
        },
        np.zeros((rows, 7), np.float32),
        [{"red": (70.0, 60.0)}] * rows,
        {"robot0_eef_pose": np.zeros((rows, 7), np.float32)},
    )
    config = config_from_dict({"train": {"batch_size": rows}, "data": {"input_noise": noise}})
    return BatchPlan(plan, demos, config, World(), action_only=False), demos


def test_input_noise_blurs_only_the_dimensions_it_names() -> None:
    import torch

    plain, _ = _noise_batches({})
    noisy, _ = _noise_batches({"EE": [0, 0, 0, 0, 0, 0, 0.5]})
    changes = []
    for step in range(3):
        clean, blurred = plain(step).inputs["EE"], noisy(step).inputs["EE"]
        assert torch.equal(clean[:, :6], blurred[:, :6])
        change = (blurred[:, 6] - clean[:, 6]).numpy()
        assert 0.2 < change.std() < 1.0
        changes.append(np.sort(change))
        # The same draw for the same step: a resumed run sees the batches it would have.
        assert torch.equal(blurred, noisy(step).inputs["EE"])
    assert not np.allclose(changes[0], changes[1]), "each step draws afresh"


def test_input_noise_is_checked_against_the_hierarchy() -> None:
    from automa_robot.policy_train import config_from_dict
    from compiler.config import ConfigError

    with pytest.raises(ConfigError, match="no vector input `Hand`; its vector inputs: EE"):
        _noise_batches({"Hand": [0.1] * 7})
    with pytest.raises(ConfigError, match="lists 2 deviations; `EE` has 7 dimensions"):
        _noise_batches({"EE": [0.1, 0.1]})
    with pytest.raises(ConfigError, match="standard deviations >= 0"):
        config_from_dict({"data": {"input_noise": {"EE": [-1.0] * 7}}})
    # Left out of the saved config when unused, so earlier runs' digests do not change.
    assert "input_noise" not in config_from_dict({}).to_dict()["data"]
    noisy = config_from_dict({"data": {"input_noise": {"EE": [0.5] * 7}}})
    assert config_from_dict(noisy.to_dict()) == noisy


def _shift_batches(  # noqa: ANN202
    data: dict,
    rows: int = 32,
    action_only: bool = False,
    baseline: str | None = None,
    world=None,  # noqa: ANN001
):
    from automa_dsl.loader import analyse_path
    from automa_robot.policy_train import BatchPlan, World, config_from_dict
    from compiler.batch import Demos
    from compiler.lower import lower
    from tests.train.conftest import LIFT

    plan = lower(analyse_path(LIFT).hierarchy, "hard")
    images = np.zeros((rows, 3, 128, 128), np.uint8)
    images[:, :, 60, 70] = 255  # one bright pixel at (u, v) = (70, 60)
    demos = Demos(
        ["lift the red block"] * rows,
        # Each row's EE names it (its first value is the row), so a copy can be traced back.
        {"Image": images, "EE": np.tile(np.arange(rows, dtype=np.float32)[:, None], (1, 7))},
        np.zeros((rows, 7), np.float32),
        [{"red": (70.0, 60.0)}] * rows,
        {"robot0_eef_pose": np.zeros((rows, 7), np.float32)},
    )
    config = config_from_dict({"train": {"batch_size": rows}, "data": data, "baseline": baseline})
    return BatchPlan(plan, demos, config, world or World(), action_only=action_only), images


def _unshifted(batch, images: np.ndarray) -> list[bool]:  # noqa: ANN001
    return [
        bool((batch.inputs["Image"][row].numpy() == images[row]).all()) for row in range(batch.size)
    ]


def _labels_follow_the_pixel(batch) -> bool:  # noqa: ANN001
    for row in range(batch.size):
        u, v = batch.labels["RedLoc"][row].tolist()
        if batch.inputs["Image"][row, 0, int(v), int(u)] != 255:
            return False
    return True


def test_shift_for_modules_keeps_shifted_rows_from_the_controller() -> None:
    """Shifted rows teach the localiser, never the controller; the others are untouched."""
    import torch

    modules = {"shift": 4, "shift_for": "modules", "shift_share": 0.5}
    batches, images = _shift_batches(modules)
    held_out = 0
    for step in range(4):
        batch = batches(step)
        controller = batch.present["CTRL"]
        assert bool(batch.present["RedLoc"].all()), "every row still teaches the localiser"
        assert _labels_follow_the_pixel(batch)
        unshifted = _unshifted(batch, images)
        # A row the controller learns from is never shifted (a drawn zero shift is allowed
        # the other way round: held from the controller and unmoved).
        assert all(unshifted[row] for row in range(batch.size) if bool(controller[row]))
        held_out += int((~controller).sum())
        assert torch.equal(controller, batches(step).present["CTRL"]), "the same draw per step"
    assert 0.3 < held_out / (4 * 32) < 0.7


def test_shift_share_alone_shifts_some_rows_and_keeps_every_label() -> None:
    batches, images = _shift_batches({"shift": 4, "shift_share": 0.25})
    shifted = 0
    for step in range(4):
        batch = batches(step)
        assert bool(batch.present["CTRL"].all()) and _labels_follow_the_pixel(batch)
        shifted += batch.size - sum(_unshifted(batch, images))
    assert 0.1 < shifted / (4 * 32) < 0.4
    everything, _ = _shift_batches({"shift": 4})
    assert sum(_unshifted(everything(0), images)) < 4, "shift_share 1 shifts every row"


def test_shift_copies_add_shifted_rows_and_keep_every_recorded_row() -> None:
    """With shift_copies the controller learns from the whole recorded batch, unshifted."""
    import torch

    batches, images = _shift_batches(
        {"shift": 4, "shift_for": "modules", "shift_share": 0.5, "shift_copies": True}
    )
    recorded, _ = _shift_batches({})
    added = 0
    for step in range(4):
        batch = batches(step)
        assert batch.size > 32, "the copies come on top of the batch"
        added += batch.size - 32
        # The first 32 rows are the batch a run without the shift trains on, whole.
        assert batches.rows(step) == recorded.rows(step)
        assert bool((batch.inputs["Image"][:32].numpy() == images[:32]).all())
        assert bool(batch.present["CTRL"][:32].all()) and not bool(batch.present["CTRL"][32:].any())
        assert torch.equal(batch.labels["CTRL"][:32], recorded(step).labels["CTRL"])
        assert bool(batch.present["RedLoc"].all()) and _labels_follow_the_pixel(batch)
        # Each copy is of a row of this batch, and no row is copied twice.
        copied = batch.inputs["EE"][32:, 0].tolist()
        assert set(copied) <= set(batch.inputs["EE"][:32, 0].tolist())
        assert len(set(copied)) == len(copied)
        copies = batch.inputs["Image"][32:].numpy()
        moved = [not (copy == images[0]).all() for copy in copies]
        assert sum(moved) >= len(copies) - 2, "a copy is shifted (a drawn zero shift aside)"
    assert 0.3 < added / (4 * 32) < 0.7
    # Under two processes each copies its own half's rows, as drawn for the whole batch.
    from automa_robot.policy_train import World

    second, _ = _shift_batches(
        {"shift": 4, "shift_for": "modules", "shift_share": 0.5, "shift_copies": True},
        world=World(rank=1, size=2),
    )
    for step in range(4):
        whole, half = batches(step).inputs["EE"][:, 0].tolist(), second(step).inputs["EE"][:, 0]
        assert half[:16].tolist() == whole[16:32]
        assert half[16:].tolist() == [row for row in whole[32:] if row in whole[16:32]]
    # Copies for every module: the controller learns from them too.
    everything, _ = _shift_batches({"shift": 4, "shift_copies": True})
    batch = everything(0)
    assert batch.size == 64 and bool(batch.present["CTRL"].all()), "share 1 copies every row"


def test_shift_for_is_checked() -> None:
    from automa_robot.policy_train import config_from_dict
    from compiler.config import ConfigError

    with pytest.raises(ConfigError, match="shift_for must be one of all, modules"):
        config_from_dict({"data": {"shift_for": "controller"}})
    with pytest.raises(ConfigError, match="set data.shift_share below 1"):
        config_from_dict({"data": {"shift": 4, "shift_for": "modules"}})
    with pytest.raises(ConfigError, match="needs a shift; set data.shift"):
        config_from_dict({"data": {"shift_for": "modules", "shift_share": 0.5}})
    with pytest.raises(ConfigError, match=r"shift_share must be a number in \(0, 1\]"):
        config_from_dict({"data": {"shift_share": "half"}})
    with pytest.raises(ConfigError, match="shift_copies needs a shift; set data.shift"):
        config_from_dict({"data": {"shift_copies": True}})
    with pytest.raises(ConfigError, match="shift_copies must be true or false"):
        config_from_dict({"data": {"shift": 4, "shift_copies": "yes"}})
    modules = {"shift": 4, "shift_for": "modules", "shift_share": 0.5}
    with pytest.raises(ConfigError, match="trains its action alone"):
        _shift_batches(modules, rows=2, action_only=True)
    with pytest.raises(ConfigError, match="trains its action alone"):
        _shift_batches(modules, rows=2, baseline="modattn")
    # Left out of the saved config at their defaults, so earlier runs' digests stay.
    assert {"shift_for", "shift_share", "shift_copies"}.isdisjoint(
        config_from_dict({}).to_dict()["data"]
    )
    for data in (modules, {"shift": 4, "shift_for": "modules", "shift_copies": True}):
        kept = config_from_dict({"data": data})
        assert config_from_dict(kept.to_dict()) == kept
