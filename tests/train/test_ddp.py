"""Two CPU processes under torchrun (DDP, gloo) train the same model as one process with
the same global batch, within floating-point tolerance."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.train.conftest import LIFT, ROOT, TINY

ARGS = ["--steps", "6", "--batch-size", "8", "--save-every", "0", "--eval-every", "0", "--quiet"]


def _train(prefix: list[str], data: Path, out: Path) -> None:
    env = {**os.environ, "MUJOCO_GL": "egl", "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    subprocess.run(
        [*prefix, "train", str(LIFT), "--data", str(data), "--out", str(out), *ARGS, *TINY],
        env=env,
        cwd=ROOT,
        check=True,
        stdout=subprocess.DEVNULL,
        timeout=600,
    )


@pytest.mark.skipif(
    shutil.which("torchrun", path=str(Path(sys.executable).parent)) is None,
    reason="torchrun is not installed beside this python",
)
def test_two_processes_match_one(lift_data: Path, tmp_path: Path) -> None:
    import torch

    from compiler.checkpoint import read_checkpoint

    torchrun = str(Path(sys.executable).parent / "torchrun")
    _train([sys.executable, "-m", "automa_dsl.cli"], lift_data, tmp_path / "one")
    _train(
        [torchrun, "--standalone", "--nproc-per-node", "2", "-m", "automa_dsl.cli"],
        lift_data,
        tmp_path / "two",
    )
    import json

    assert json.loads((tmp_path / "two" / "config.json").read_text())["world_size"] == 2
    assert json.loads((tmp_path / "one" / "config.json").read_text())["world_size"] == 1
    one = read_checkpoint(tmp_path / "one" / "latest.ckpt")
    two = read_checkpoint(tmp_path / "two" / "latest.ckpt")
    assert one.meta.step == two.meta.step == 6
    worst = 0.0
    for name, tensor in one.tensors.items():
        difference = float((tensor - two.tensors[name]).abs().max())
        worst = max(worst, difference)
        assert torch.allclose(tensor, two.tensors[name], atol=1e-4, rtol=1e-3), name
    assert worst < 1e-4
