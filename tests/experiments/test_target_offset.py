"""The offset-label script: the named object's position from the hand, in decimetres."""

from __future__ import annotations

import json
from pathlib import Path
from types import ModuleType

import h5py
import numpy as np
import pytest

from tests.experiments import load_script


@pytest.fixture()
def offsets(monkeypatch: pytest.MonkeyPatch) -> ModuleType:
    return load_script("target_offset", monkeypatch)


def _dataset(path: Path) -> None:
    with h5py.File(path, "w") as data_file:
        demo = data_file.create_group("data/demo_0")
        # The named object is the second one, so an index taken as 0 would show.
        demo.attrs["object_names"] = json.dumps(["bin", "milk"])
        demo.attrs["slots"] = json.dumps({"task": "sort", "object": "milk"})
        objects = np.array(
            [[[0.0, 0.4, 0.8], [0.10, -0.20, 0.90]], [[0.0, 0.4, 0.8], [0.12, -0.20, 0.85]]],
            dtype=np.float32,
        )
        demo.create_dataset("labels/object_pos", data=objects)
        hand = np.array([[0.0, 0.0, 1.0], [0.10, -0.18, 0.95]], dtype=np.float32)
        demo.create_dataset("labels/eef_pos", data=hand)


def test_offset_is_the_named_object_minus_the_hand_in_decimetres(
    offsets: ModuleType, tmp_path: Path
) -> None:
    source, out = tmp_path / "in.hdf5", tmp_path / "out.hdf5"
    _dataset(source)
    offsets.main(source, out)
    with h5py.File(out, "r") as data_file:
        label = data_file["data/demo_0/labels/target_offset"][:]
    np.testing.assert_allclose(label, [[1.0, -2.0, -1.0], [0.2, -0.2, -1.0]], atol=1e-5)
    with h5py.File(source, "r") as data_file:
        assert "labels/target_offset" not in data_file["data/demo_0"]  # the input is untouched


def test_running_again_replaces_the_label(offsets: ModuleType, tmp_path: Path) -> None:
    source, out = tmp_path / "in.hdf5", tmp_path / "out.hdf5"
    _dataset(source)
    offsets.main(source, out)
    offsets.main(out, out)
    with h5py.File(out, "r") as data_file:
        assert data_file["data/demo_0/labels/target_offset"].shape == (2, 3)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.hdf5", "out.hdf5"]
