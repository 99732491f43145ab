"""The failures script: an evaluation's failed trials per object, by stage and tipping."""

from __future__ import annotations

import json
from pathlib import Path
from types import ModuleType

import pytest

from tests.experiments import load_script


@pytest.fixture()
def failures() -> ModuleType:
    return load_script("failures")


def test_failures_are_counted_by_object_stage_and_tipping(
    failures: ModuleType, tmp_path: Path
) -> None:
    from automa_robot.stages import TIPPED_DEG

    assert failures.TIPPED_DEG == TIPPED_DEG
    trials = [
        ("cereal", False, "reached", 88.0),
        ("cereal", False, "reached", 12.0),
        ("cereal", True, "success", 3.0),
        ("can", False, "lifted", 91.0),
        ("can", False, "reached", None),  # logged before the tilt was measured
    ]
    log = tmp_path / "eval.jsonl"
    log.write_text(
        "".join(
            json.dumps(
                {"instruction": f"put the {name} in its bin", "success": ok, "stage": stage}
                | ({} if tilt is None else {"tilt_deg": tilt})
            )
            + "\n"
            for name, ok, stage, tilt in trials
        )
    )
    rows = failures.table(failures.tally([log])).splitlines()
    assert rows[2] == "| can | 2 | 0 | 0 | 1 | 1 (1 tipped) | 0 |"
    assert rows[3] == "| cereal | 3 | 1 | 0 | 2 (1 tipped) | 0 | 0 |"
    assert rows[4] == "| all | 5 | 1 | 0 | 3 (1 tipped) | 1 (1 tipped) | 0 |"
