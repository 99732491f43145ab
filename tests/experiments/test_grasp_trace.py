"""The grasp-trace script's geometry and summary (the rollouts themselves need a checkpoint)."""

from __future__ import annotations

from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from automa_robot.stages import Box
from tests.experiments import load_script

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def trace() -> ModuleType:
    return load_script("grasp_trace")


def _hand(yaw_degrees: float) -> np.ndarray:
    """A top-down hand whose closing axis (column 0) points at ``yaw_degrees``."""
    yaw = np.radians(yaw_degrees)
    return np.array(
        [[np.cos(yaw), np.sin(yaw), 0.0], [np.sin(yaw), -np.cos(yaw), 0.0], [0.0, 0.0, -1.0]]
    )


def test_turn_is_measured_against_the_narrow_side(trace: ModuleType) -> None:
    # A cereal-like box, narrow along its own y axis, turned 30 degrees in the world.
    turn = np.radians(30.0)
    rotation = np.array(
        [[np.cos(turn), -np.sin(turn), 0.0], [np.sin(turn), np.cos(turn), 0.0], [0, 0, 1.0]]
    )
    box = Box(np.zeros(3), rotation, np.array([0.05, 0.015, 0.075]))
    assert trace._turn_degrees(_hand(120.0), box) == pytest.approx(0.0, abs=1e-6)
    # A parallel gripper closes the same way half a turn round.
    assert trace._turn_degrees(_hand(-60.0), box) == pytest.approx(0.0, abs=1e-6)
    # Closing along the box's 10 cm side is as far off as it gets.
    assert abs(trace._turn_degrees(_hand(30.0), box)) == pytest.approx(90.0, abs=1e-6)
    assert trace._turn_degrees(_hand(140.0), box) == pytest.approx(20.0, abs=1e-6)


def _row(success: bool, obj: str, gap: float, turn: float, held: bool) -> dict:
    close = {
        "gap_cm": gap,
        "turn_deg": turn,
        "pixel_error": 3.0 if not success else 1.0,
        "pixel_error_before": 2.0,
        "cm_per_pixel": 1.1,
    }
    return {"success_here": success, "object": obj, "first_close": close, "held": held}


def test_summary_counts_by_what_happened_in_the_trace(trace: ModuleType) -> None:
    rows = [
        _row(False, "cereal", 0.0, 78.0, False),
        _row(False, "milk", 2.5, 10.0, False),
        _row(True, "can", 0.0, 5.0, True),
        {"success_here": False, "object": "bread", "first_close": None, "held": False},
    ]
    failed, solved = trace.summarise(rows)
    assert failed.startswith("failed here: 2 trials, held at the first close 0, ")
    assert "off the object (gap > 0.5 cm) 1" in failed
    assert "pixel error at the close 3.00" in failed
    assert failed.endswith("cereal turns +78")
    assert solved.startswith("succeeded here: 1 trials, held at the first close 1, ")
    assert solved.endswith("cereal turns none")


def test_yaw_read_is_measured_against_the_narrow_side(
    trace: ModuleType, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.syspath_prepend(str(ROOT / "experiments/table2"))  # as when run as a script
    turn = np.radians(30.0)
    rotation = np.array(
        [[np.cos(turn), -np.sin(turn), 0.0], [np.sin(turn), np.cos(turn), 0.0], [0, 0, 1.0]]
    )
    box = Box(np.zeros(3), rotation, np.array([0.05, 0.015, 0.075]))  # narrow side at 120

    def doubled(degrees: float) -> list[float]:
        return [float(np.cos(np.radians(2 * degrees))), float(np.sin(np.radians(2 * degrees)))]

    assert trace._yaw_read_degrees(doubled(120.0), box) == pytest.approx(0.0, abs=1e-4)
    assert trace._yaw_read_degrees(doubled(-60.0), box) == pytest.approx(0.0, abs=1e-4)
    assert trace._yaw_read_degrees(doubled(150.0), box) == pytest.approx(30.0, abs=1e-4)
    assert abs(trace._yaw_read_degrees(doubled(30.0), box)) == pytest.approx(90.0, abs=1e-4)


def test_summary_adds_the_yaw_read_at_the_cereal_closes(trace: ModuleType) -> None:
    row = _row(False, "cereal", 0.0, 78.0, False)
    row["first_close"]["yaw_read_deg"] = -4.0
    (failed,) = trace.summarise([row])
    assert failed.endswith("cereal turns +78; the yaw read at those closes -4")


def test_the_traced_seeds_are_the_first_failures_then_the_first_successes(
    trace: ModuleType,
) -> None:
    logged = [{"seed": seed, "success": seed % 3 == 0} for seed in range(10)]
    assert trace.failed_then_solved(logged, 2) == [1, 2, 0, 3]
    assert trace.failed_then_solved(logged, 10) == [1, 2, 4, 5, 7, 8, 0, 3, 6, 9]
