"""The localiser-error script's parts that need no checkpoint: steps, nearest object, text."""

from __future__ import annotations

import json
from pathlib import Path
from types import ModuleType, SimpleNamespace

import h5py
import numpy as np
import pytest

from tests.experiments import load_script


@pytest.fixture()
def errors(monkeypatch: pytest.MonkeyPatch) -> ModuleType:
    return load_script("localiser_errors", monkeypatch)


class _Record:
    def __init__(self, kept: list[int]) -> None:
        self.kept = np.array(kept)

    def kept_rows(self, horizon: int) -> np.ndarray:
        return self.kept


def test_samples_map_back_to_their_demo_and_step(errors: ModuleType) -> None:
    # The second demo's steps 1 and 2 lie in a deliberate miss and are not samples.
    loaded = SimpleNamespace(
        plan=SimpleNamespace(output_horizon=10), records=[_Record([0, 1]), _Record([0, 3, 4])]
    )
    demo_of, step_of = errors.sample_steps(loaded)
    assert demo_of.tolist() == [0, 0, 1, 1, 1]
    assert step_of.tolist() == [0, 1, 0, 3, 4]


def test_the_nearest_object_is_read_from_the_recorded_pixels(
    errors: ModuleType, tmp_path: Path
) -> None:
    with h5py.File(tmp_path / "d.hdf5", "w") as handle:
        group = handle.create_group("data/demo_0")
        group.attrs["object_names"] = json.dumps(["bread", "cereal", "bin"])
        pixels = np.array([[[10, 10], [50, 50], [90, 90]], [[10, 10], [20, 60], [90, 90]]])
        group.create_dataset("labels/object_uv", data=pixels.astype(np.float32))
        assert errors.nearest_object(group, 0, np.array([48.0, 50.0])) == ("cereal", 2.0)
        # At step 1 the cereal box has moved away, so the same point is nearest the bin.
        name, distance = errors.nearest_object(group, 1, np.array([80.0, 80.0]))
        assert name == "bin" and distance == pytest.approx(np.hypot(10, 10))


def test_the_text_lists_only_the_demos_that_go_far(errors: ModuleType) -> None:
    result = {
        "module": "ObjLoc",
        "frames": 30,
        "split": "val",
        "mean_px": 4.0,
        "percentiles_px": {50: 1.0, 99: 30.0},
        "far_px": 10.0,
        "far": 0.1,
        "by_object": {"bread": {"frames": 30, "mean_px": 4.0, "median_px": 1.0, "far": 0.1}},
        "demos": [
            {"demo": "demo_3", "object": "bread", "frames": 20, "far_frames": 0, "mean_px": 1.0},
            {
                "demo": "demo_8",
                "object": "bread",
                "frames": 10,
                "far_frames": 3,
                "mean_px": 9.0,
                "first_far_step": 0,
                "nearest": "cereal",
                "nearest_px": 1.5,
            },
        ],
    }
    text = errors.render(result)
    assert "10.0% over 10 px" in text.splitlines()[0]
    assert "demos with a frame over 10 px: 1 of 2" in text
    assert "demo_8    bread      3/10   far, first at step 0, nearest cereal (1.5 px)" in text
    assert "demo_3" not in text
