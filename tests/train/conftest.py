"""Shared fixtures for the training and evaluation tests: one tiny Lift dataset."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import pytest  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
LIFT = ROOT / "hierarchies" / "lift.hier"
# A small model and the learned text encoder keep every run to seconds.
TINY = ["--width", "32", "--heads", "2", "--text-encoder", "learned", "--threads", "2"]


@pytest.fixture(scope="session")
def lift_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two 64-px Lift demos (the hierarchy reads 128 px: the loader resizes)."""
    from automa_robot.collect import CollectConfig, collect

    out = tmp_path_factory.mktemp("train-data") / "lift.hdf5"
    collect(CollectConfig(task="lift", out=out, demos=2, image_size=64, seed=3, workers=1))
    return out


def automa(*argv: str) -> int:
    """Run the CLI in-process."""
    from automa_dsl.cli import main

    return main(list(argv))


def train_tiny(hierarchy: Path, data: Path, out: Path, *flags: str) -> int:
    """Train the tiny model of `hierarchy` on `data` into `out` (the flags add to TINY)."""
    return automa(
        "train", str(hierarchy), "--data", str(data), "--out", str(out), "--quiet", *TINY, *flags
    )


def train_lift(data: Path, out: Path, *flags: str) -> int:
    """Train the tiny Lift model on `data` into `out` (the flags add to TINY)."""
    return train_tiny(LIFT, data, out, *flags)


def first_lift_step(checkpoint: Path, attention: bool = True) -> tuple[Any, dict[str, Any]]:
    """The policy and its extras for the first step of a Lift episode (seed 11)."""
    from automa_robot.rollout import Policy
    from automa_robot.tasks import TaskEnv

    policy = Policy.load(checkpoint)
    task_env = TaskEnv("lift", "Panda", 128, "agentview")
    try:
        episode = task_env.reset(11)
        policy.reset()
        _, extras = policy.act(task_env.last_obs, episode.instruction, task_env, attention)
    finally:
        task_env.close()
    return policy, extras
