"""Kill training mid-run and resume: the final weights equal an uninterrupted run's."""

from __future__ import annotations

import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.train.conftest import LIFT, ROOT, TINY

STEPS = 30


def _command(data: Path, out: Path, *extra: str) -> list[str]:
    return [
        sys.executable,
        "-m",
        "automa_dsl.cli",
        "train",
        str(LIFT),
        "--data",
        str(data),
        "--out",
        str(out),
        "--quiet",
        *extra,
    ]


def _fresh(data: Path, out: Path) -> list[str]:
    return _command(
        data,
        out,
        "--steps",
        str(STEPS),
        "--batch-size",
        "4",
        "--save-every",
        "5",
        "--eval-every",
        "10",
        *TINY,
    )


def _env() -> dict[str, str]:
    return {**os.environ, "MUJOCO_GL": "egl", "PYTHONPATH": str(ROOT)}


def _logged_step(out: Path) -> int:
    try:
        lines = (out / "log.jsonl").read_text().splitlines()
    except OSError:
        return 0
    steps = [json.loads(line)["step"] for line in lines[:-1] if line.strip()]
    return max(steps, default=0)


def _stop_at(command: list[str], out: Path, step: int, sig: int) -> int:
    process = subprocess.Popen(
        command, env=_env(), cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )
    deadline = time.monotonic() + 240
    while _logged_step(out) < step:
        assert process.poll() is None, process.stderr.read().decode()
        assert time.monotonic() < deadline, "training never reached the step"
        time.sleep(0.05)
    process.send_signal(sig)
    process.wait(timeout=60)
    return process.returncode


def _weights(out: Path) -> dict:
    from compiler.checkpoint import read_checkpoint

    return read_checkpoint(out / "latest.ckpt").tensors


def _step_lines(out: Path) -> list[dict]:
    lines = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    return [line for line in lines if "eval" not in line]


@pytest.fixture(scope="module")
def reference(lift_data: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("resume") / "straight"
    subprocess.run(
        _fresh(lift_data, out), env=_env(), cwd=ROOT, check=True, stdout=subprocess.DEVNULL
    )
    return out


@pytest.mark.parametrize(
    "sig",
    [signal.SIGKILL, pytest.param(signal.SIGTERM, marks=pytest.mark.slow)],
    ids=["kill", "term"],
)
def test_resume_matches_an_uninterrupted_run(
    reference: Path, lift_data: Path, tmp_path: Path, sig: int
) -> None:
    import torch

    out = tmp_path / "run"
    status = _stop_at(_fresh(lift_data, out), out, 12, sig)
    if sig == signal.SIGTERM:
        assert status == 130  # saved where it stopped
    else:
        assert status == -signal.SIGKILL
    from compiler.checkpoint import read_checkpoint

    stopped = read_checkpoint(out / "latest.ckpt").meta.step
    assert 0 < stopped < STEPS
    subprocess.run(
        _command(lift_data, out, "--resume"),
        env=_env(),
        cwd=ROOT,
        check=True,
        stdout=subprocess.DEVNULL,
    )
    expected, found = _weights(reference), _weights(out)
    assert expected.keys() == found.keys()
    for name in expected:
        assert torch.equal(expected[name], found[name]), name
    assert _step_lines(out) == _step_lines(reference)
    if importlib.util.find_spec("tensorboard") is not None:
        # TensorBoard drops the events past the resume step too: every step appears once.
        from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

        events = EventAccumulator(str(out / "tensorboard"))
        events.Reload()
        steps = [event.step for event in events.Scalars("train/action")]
        assert steps == list(range(1, STEPS + 1))
