"""`automa collect --dagger`: a trained policy drives, the expert labels, the file aggregates."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from tests.train.conftest import ROOT, TINY, automa

SORT = ROOT / "hierarchies" / "sort.hier"


@pytest.fixture(scope="module")
def sort_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """Two 64-px Sort demos collected with mistakes, and a tiny policy trained on them."""
    from automa_robot.collect import CollectConfig, collect

    root = tmp_path_factory.mktemp("dagger")
    data = root / "sort.hdf5"
    collect(CollectConfig(task="sort", out=data, demos=2, image_size=64, seed=3, mistakes=0.5))
    run = root / "run"
    status = automa(
        "train", str(SORT), "--data", str(data), "--out", str(run), "--quiet", *TINY,
        *("--steps", "2", "--batch-size", "4"),
    )  # fmt: skip
    assert status == 0
    return data, run / "latest.ckpt"


def test_dagger_episodes_join_the_policys_own_dataset(
    sort_run, tmp_path: Path, capsys, monkeypatch
) -> None:
    import dataclasses

    from automa_robot.tasks import TASKS

    # Two training steps never sort, so the episode runs to the step limit: a short one
    # records as many kinds of step as Sort's 500.
    monkeypatch.setitem(TASKS, "sort", dataclasses.replace(TASKS["sort"], max_steps=60))
    data, checkpoint = sort_run
    aggregate = tmp_path / "aggregate.hdf5"
    shutil.copyfile(data, aggregate)
    with h5py.File(data, "r") as handle:
        before = {name: handle["data"][name]["actions"][:] for name in handle["data"]}
        meta = dict(handle["data"].attrs)
    args = ["collect", "sort", "--demos", "3", "--out", str(aggregate), "--image", "64"]
    status = automa(*args, "--dagger", str(checkpoint), "--no-progress", "--json")
    assert status == 0
    report = json.loads(capsys.readouterr().out)
    assert report["demos"] == 3 and report["already"] == 2 and report["attempts"] == 1
    assert report["dagger"] == str(checkpoint)
    with h5py.File(aggregate, "r") as handle:
        group = handle["data"]
        assert sorted(group) == ["demo_0", "demo_1", "demo_2"]
        for name, actions in before.items():  # the expert demos are untouched
            assert np.array_equal(group[name]["actions"][:], actions)
        # The file keeps describing how its expert demos were collected.
        assert group.attrs["mistakes"] == meta["mistakes"] == 0.5
        new = group["demo_2"]
        assert new.attrs["policy"] == str(checkpoint)
        assert not new.attrs["policy_success"]  # two training steps do not sort
        steps = int(new.attrs["num_samples"])
        assert steps > 20 and new["labels/imitate"].shape == (steps,)
        assert not np.allclose(new["actions"][:], new["executed_actions"][:])
        seeds = {int(group[name].attrs["seed"]) for name in group}
        assert len(seeds) == 3  # a new scene, not a training one replayed

    assert automa("data", "info", str(aggregate), "--json") == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["demos"] == 3
    assert summary["dagger"] == {str(checkpoint): {"demos": 1, "policy_successes": 0}}
    assert automa("data", "info", str(aggregate)) == 0
    assert f"1 demo driven by {checkpoint} (DAgger" in capsys.readouterr().out

    # Training reads the aggregate: the expert's labels on the policy's states.
    status = automa(
        "train", str(SORT), "--data", str(aggregate), "--out", str(tmp_path / "again"),
        "--quiet", *TINY, *("--steps", "1", "--batch-size", "4"),
    )  # fmt: skip
    assert status == 0
    # A second run with --demos 3 finds the file full and adds nothing.
    assert automa(*args, "--dagger", str(checkpoint), "--no-progress") == 0
    with h5py.File(aggregate, "r") as handle:
        assert len(handle["data"]) == 3


def test_dagger_refuses_a_policy_trained_on_another_task(sort_run, tmp_path: Path) -> None:
    from automa_robot.collect import CollectConfig, check_dagger_policy
    from automa_robot.dataset import DatasetError

    _, checkpoint = sort_run
    config = CollectConfig(task="sort_dist", out=tmp_path / "d.hdf5", demos=1, dagger=checkpoint)
    with pytest.raises(DatasetError, match="was trained on task 'sort', not 'sort_dist'"):
        check_dagger_policy(config)
