"""The offset-trace script's grouping and summary (the rollouts themselves need a checkpoint)."""

from __future__ import annotations

import json
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from tests.experiments import load_script


@pytest.fixture()
def trace(monkeypatch: pytest.MonkeyPatch) -> ModuleType:
    return load_script("offset_trace", monkeypatch)


def test_steps_are_grouped_by_where_the_hand_is(trace: ModuleType) -> None:
    # Offsets are the object minus the hand: a hand above the object has a negative z.
    assert trace.group_of(np.array([0.005, 0.0, -0.08])) == "low, over it"
    assert trace.group_of(np.array([0.02, 0.02, -0.08])) == "low, beside it"
    assert trace.group_of(np.array([0.0, 0.0, -0.2])) == "high"
    assert trace.group_of(np.array([0.0, 0.0, 0.02])) == "high", "below the object's centre"
    assert trace.group_of(np.array([0.0, 0.0, -0.05]), held=True) == "held"
    assert trace.group_of(np.array([0.02, 0.02, -0.05]), tilt_deg=80.0) == "fallen"
    assert trace.group_of(np.array([0.02, 0.02, -0.05]), tilt_deg=20.0) == "low, beside it"


def test_the_summary_gives_the_error_and_the_share_read(trace: ModuleType) -> None:
    low_beside = "low, beside it"
    rows = [
        {
            "success_here": False,
            "errors_cm": {"low, over it": [], low_beside: [3.0, 1.0], "high": [0.5]},
            "shares": {"low, over it": [], low_beside: [0.0, 0.5], "high": []},
        },
        {
            "success_here": True,
            "errors_cm": {"low, over it": [0.2], low_beside: [], "high": [0.4]},
            "shares": {"low, over it": [], low_beside: [], "high": [1.0]},
        },
    ]
    failed, succeeded = trace.summarise(rows)
    assert failed.startswith("failed here (1 trials): ")
    assert "low, beside it: 2 steps, 2.00 cm off, share read 0.25" in failed
    assert "high: 1 steps, 0.50 cm off" in failed and "low, over it" not in failed
    assert succeeded.startswith("succeeded here (1 trials): low, over it: 1 steps, 0.20 cm off")
    assert "high: 1 steps, 0.40 cm off, share read 1.00" in succeeded


def test_a_written_trace_is_summarised_again(
    trace: ModuleType, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    row = {
        "success_here": True,
        "errors_cm": {"low, over it": [0.5]},
        "shares": {},
    }
    written = tmp_path / "trace.json"
    written.write_text(json.dumps({"checkpoint": "x.ckpt", "trials": [row]}))
    assert trace.main(["--summarise", str(written)]) == 0
    assert capsys.readouterr().out == trace.summarise([row])[0] + "\n"
