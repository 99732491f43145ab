"""Sort's collect settings: a dataset stores them (recorded, shown by `data info`, kept by
merges), and a cube task's expert refuses them."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import h5py
import pytest

from automa_robot.collect import CollectConfig, collect
from automa_robot.dataset import DatasetError
from tests.robot.test_cli_errors import run


def assert_setting_is_stored(
    out: Path, name: str, value: Any, info_line: str, **others: Any
) -> None:
    """Collect one Sort demo with ``name=value`` (and ``others``, which it needs); check the
    file, `data info` and a refused merge of demos collected without it."""
    settings = {name: value, **others}
    collect(CollectConfig(task="sort", out=out, demos=1, image_size=32, **settings))
    with h5py.File(out, "r") as handle:
        assert handle["data"].attrs[name] == value
    assert info_line in run("data", "info", str(out)).stdout
    default = getattr(CollectConfig(task="sort", out=out, demos=1), name)
    with pytest.raises(DatasetError, match=f"{name}={value!r}, not {default!r}"):
        collect(CollectConfig(task="sort", out=out, demos=2, image_size=32, **others))
    with h5py.File(out, "r") as handle:
        assert len(handle["data"]) == 1, "the refused merge left the file as it was"


def assert_cube_expert_refuses(**setting: Any) -> None:
    """Lift's expert refuses a Sort-only expert ``setting`` with a ValueError."""
    from automa_robot.experts import make_expert
    from automa_robot.tasks import TaskEnv

    lift = TaskEnv("lift", image_size=32)
    try:
        lift.reset(0)
        with pytest.raises(ValueError, match="applies to the sort tasks"):
            make_expert(lift, **setting)
    finally:
        lift.close()
