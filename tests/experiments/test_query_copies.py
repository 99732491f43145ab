"""The query-copy script: each demo again, naming another object, for the modules only."""

from __future__ import annotations

import json
from pathlib import Path
from types import ModuleType

import h5py
import numpy as np
import pytest

from tests.experiments import load_script

NAMES = ["milk", "bread", "cereal", "bin"]


@pytest.fixture()
def copies(monkeypatch: pytest.MonkeyPatch) -> ModuleType:
    return load_script("query_copies", monkeypatch)


def _dataset(path: Path, demos: int) -> None:
    with h5py.File(path, "w") as data_file:
        data = data_file.create_group("data")
        data.attrs["total"] = 2 * demos
        for index in range(demos):
            demo = data.create_group(f"demo_{index}")
            demo.attrs["object_names"] = json.dumps(NAMES)
            demo.attrs["slots"] = json.dumps({"task": "sort", "object": "milk"})
            demo.attrs["instruction"] = "put the milk in its bin"
            demo.attrs["num_samples"] = 2
            demo.attrs["seed"] = 100 + index
            objects = np.arange(2 * 4 * 3, dtype=np.float32).reshape(2, 4, 3) / 10
            demo.create_dataset("labels/object_pos", data=objects)
            demo.create_dataset("labels/eef_pos", data=np.full((2, 3), 0.5, dtype=np.float32))
            demo.create_dataset("labels/imitate", data=np.ones(2, dtype=np.uint8))
            demo.create_dataset("labels/target_offset", data=np.zeros((2, 3), dtype=np.float32))
            demo.create_dataset("actions", data=np.full((2, 7), index, dtype=np.float32))
            demo.create_dataset("obs/agentview_image", data=np.zeros((2, 4, 4, 3), np.uint8))


def test_each_copy_names_another_object_and_teaches_the_modules_only(
    copies: ModuleType, tmp_path: Path
) -> None:
    source, out = tmp_path / "in.hdf5", tmp_path / "out.hdf5"
    _dataset(source, demos=3)
    copies.main(source, out, "named")
    with h5py.File(out, "r") as data_file:
        data = data_file["data"]
        assert sorted(data, key=lambda n: int(n.split("_")[1]))[3:] == [
            "demo_3",
            "demo_4",
            "demo_5",
        ]
        assert data.attrs["total"] == 12
        named = []
        for index in range(3):
            demo, copy = data[f"demo_{index}"], data[f"demo_{index + 3}"]
            other = json.loads(copy.attrs["slots"])["object"]
            named.append(other)
            assert copy.attrs["instruction"] == f"put the {other} in its bin"
            assert copy.attrs["seed"] == demo.attrs["seed"]  # the same side of the split
            assert copy.attrs["query_copy_of"] == f"demo_{index}"
            assert not copy["labels/imitate"][:].any()
            position = demo["labels/object_pos"][:, NAMES.index(other)]
            np.testing.assert_allclose(copy["labels/target_offset"][:], (position - 0.5) * 10)
            # Linked, not copied: the images and actions are the demo's own arrays.
            assert copy["obs/agentview_image"].id == demo["obs/agentview_image"].id
            np.testing.assert_array_equal(copy["actions"][:], demo["actions"][:])
        # The other objects in turn, never the named one or the bin.
        assert named == ["bread", "cereal", "bread"]
    with h5py.File(source, "r") as data_file:
        assert len(data_file["data"]) == 3  # the input is untouched


def test_a_dataset_that_holds_copies_is_refused(copies: ModuleType, tmp_path: Path) -> None:
    source, out = tmp_path / "in.hdf5", tmp_path / "out.hdf5"
    _dataset(source, demos=1)
    copies.main(source, out, "absent")
    with pytest.raises(SystemExit, match="already holds query copies"):
        copies.main(out, tmp_path / "again.hdf5", "absent")
    assert not (tmp_path / "again.hdf5").exists()


def test_an_absent_offset_leaves_the_copies_offset_unlabelled(
    copies: ModuleType, tmp_path: Path
) -> None:
    source, out = tmp_path / "in.hdf5", tmp_path / "out.hdf5"
    _dataset(source, demos=2)
    copies.main(source, out, "absent")
    with h5py.File(out, "r") as data_file:
        assert np.isnan(data_file["data/demo_2/labels/target_offset"][:]).all()
        assert np.isfinite(data_file["data/demo_0/labels/target_offset"][:]).all()
    with pytest.raises(SystemExit, match="--offset must be one of named, absent"):
        copies.main(source, tmp_path / "other.hdf5", "nearest")
