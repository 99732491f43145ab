"""Shared fixtures: small real-simulator datasets, collected once per test session."""

from __future__ import annotations

import os

# Headless rendering; must be set before MuJoCo is imported anywhere.
os.environ.setdefault("MUJOCO_GL", "egl")

from pathlib import Path  # noqa: E402

import pytest  # noqa: E402

from automa_robot.tasks import TASKS  # noqa: E402

DEMOS_PER_TASK = 2
IMAGE = 64


@pytest.fixture(scope="module")
def sort_env():
    """One small Sort env for a test module's experts and episodes."""
    from automa_robot.tasks import TaskEnv

    task_env = TaskEnv("sort", image_size=32)
    yield task_env
    task_env.close()


@pytest.fixture(scope="session")
def datasets(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """One 64-px dataset of DEMOS_PER_TASK expert demos per task."""
    from automa_robot.collect import CollectConfig, collect

    root = tmp_path_factory.mktemp("datasets")
    paths = {}
    for task in TASKS:
        out = root / f"{task}.hdf5"
        collect(
            CollectConfig(
                task=task, out=out, demos=DEMOS_PER_TASK, image_size=IMAGE, seed=7, workers=2
            )
        )
        paths[task] = out
    return paths
