"""The offset-sensitivity script's choice of episodes (scoring them needs a checkpoint)."""

from __future__ import annotations

from pathlib import Path
from types import ModuleType

import h5py
import pytest

from tests.experiments import load_script


@pytest.fixture()
def sensitivity(monkeypatch: pytest.MonkeyPatch) -> ModuleType:
    return load_script("offset_sensitivity", monkeypatch)


def test_expert_demos_and_the_policys_episodes_are_told_apart(
    sensitivity: ModuleType, tmp_path: Path
) -> None:
    # `collect --dagger` marks the episodes a policy drove with the checkpoint that drove them.
    path = tmp_path / "aggregate.hdf5"
    with h5py.File(path, "w") as handle:
        for name in ("demo_0", "demo_1", "demo_2", "demo_3"):
            handle.create_group(f"data/{name}")
        for name in ("demo_2", "demo_3"):
            handle["data"][name].attrs["policy"] = "runs/x/latest.ckpt"
    assert sensitivity._episodes(str(path), "demos", None) == ["demo_0", "demo_1"]
    assert sensitivity._episodes(str(path), "policy", None) == ["demo_2", "demo_3"]
    assert sensitivity._episodes(str(path), "both", None) == [
        "demo_0",
        "demo_1",
        "demo_2",
        "demo_3",
    ]
    # A run's validation split narrows either kind.
    held_out = {"demo_1", "demo_3"}
    assert sensitivity._episodes(str(path), "policy", held_out) == ["demo_3"]
    assert sensitivity._episodes(str(path), "demos", held_out) == ["demo_1"]
