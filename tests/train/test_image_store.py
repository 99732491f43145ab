"""Images held on disk: the same samples and the same trained weights as in memory."""

from __future__ import annotations

import errno
import json
import mmap
import os
from pathlib import Path

import numpy as np
import pytest

from automa_dsl.loader import load
from automa_robot import image_store
from automa_robot.image_store import ImageStore
from automa_robot.policy_data import PolicyDataError, RobotSource
from compiler.lower import lower
from tests.train.conftest import LIFT, train_lift


def _mapped(array: np.ndarray) -> bool:
    base = array
    while isinstance(base, np.ndarray):
        base = base.base
    return isinstance(base, memoryview) and isinstance(base.obj, mmap.mmap)


def test_disk_arrays_are_mapped_and_leave_no_file(tmp_path: Path) -> None:
    store = ImageStore(on_disk=True, directory=tmp_path)
    array = store.empty((5, 3, 4, 4), np.uint8)
    array[...] = 7
    assert _mapped(array) and array.flags.writeable and int(array.sum()) == 7 * 5 * 3 * 16
    assert os.listdir(tmp_path) == []  # unlinked at once: a killed run leaves nothing
    assert not _mapped(ImageStore(on_disk=False).empty((2, 2), np.uint8))


def test_disk_samples_equal_memory_samples(lift_data: Path) -> None:
    hierarchy = load(LIFT)
    plan = lower(hierarchy)
    memory = RobotSource(lift_data, hierarchy, plan, val_fraction=0.5, images="memory")
    disk = RobotSource(lift_data, hierarchy, plan, val_fraction=0.5, images="disk")
    assert memory.info().fingerprint == disk.info().fingerprint
    for held, mapped in (
        (memory.training(), disk.training()),
        (memory.held_out(), disk.held_out()),
    ):
        image = mapped.observations["Image"]
        assert _mapped(image) and not _mapped(held.observations["Image"])
        assert np.array_equal(held.observations["Image"], image)
        assert np.array_equal(held.actions, mapped.actions)


def test_auto_goes_to_disk_only_when_images_crowd_memory(
    lift_data: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    hierarchy = load(LIFT)
    plan = lower(hierarchy)
    images = RobotSource(lift_data, hierarchy, plan, val_fraction=0.0, images="memory")
    size = images.training().observations["Image"].nbytes
    monkeypatch.setattr(image_store, "available_memory", lambda: 4 * size)
    roomy = RobotSource(lift_data, hierarchy, plan, val_fraction=0.0)
    assert not _mapped(roomy.training().observations["Image"])
    monkeypatch.setattr(image_store, "available_memory", lambda: size)
    crowded = RobotSource(lift_data, hierarchy, plan, val_fraction=0.0)
    assert _mapped(crowded.training().observations["Image"])


def test_a_full_disk_is_a_one_line_error(lift_data: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def full(descriptor: int, offset: int, length: int) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(image_store.os, "posix_fallocate", full)
    hierarchy = load(LIFT)
    with pytest.raises(PolicyDataError) as error:
        RobotSource(lift_data, hierarchy, lower(hierarchy), images="disk")
    message = str(error.value)
    assert "\n" not in message and "No space left on device" in message and "TMPDIR" in message
    assert str(lift_data) in message


def test_training_from_disk_matches_memory(lift_data: Path, tmp_path: Path) -> None:
    import torch

    from compiler.checkpoint import read_checkpoint

    runs = {}
    for mode in ("memory", "disk"):
        config = tmp_path / f"{mode}.toml"
        config.write_text(f'[data]\nimages = "{mode}"\n', encoding="utf-8")
        out = tmp_path / mode
        flags = ("--steps", "6", "--batch-size", "4", "--config", str(config))
        assert train_lift(lift_data, out, *flags) == 0
        saved = json.loads((out / "config.json").read_text(encoding="utf-8"))
        assert saved["config"]["data"]["images"] == mode
        runs[mode] = read_checkpoint(out / "latest.ckpt").tensors
    assert runs["memory"].keys() == runs["disk"].keys()
    for name, tensor in runs["memory"].items():
        assert torch.equal(tensor, runs["disk"][name]), name


def test_the_image_store_setting_is_checked_and_saved(tmp_path: Path) -> None:
    from automa_robot.policy_train import config_from_dict, load_config
    from compiler.config import ConfigError

    # Left out of the saved config when `auto`, so earlier runs' digests (and --resume) hold.
    assert "images" not in config_from_dict({}).to_dict()["data"]
    on_disk = config_from_dict({"data": {"images": "disk"}})
    assert config_from_dict(on_disk.to_dict()) == on_disk

    config = tmp_path / "bad.toml"
    config.write_text('[data]\nimages = "ram"\n', encoding="utf-8")
    with pytest.raises(ConfigError, match="data.images must be one of auto, memory, disk"):
        load_config(config)
