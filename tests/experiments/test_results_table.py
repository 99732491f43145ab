"""The results script: tables from run logs, and the README's tables rewritten in place."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def table(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> ModuleType:
    """``experiments/table2/table.py`` reading the logs of one Lift run in ``tmp_path``."""
    spec = importlib.util.spec_from_file_location("table", ROOT / "experiments/table2/table.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    logs = tmp_path / "logs"
    logs.mkdir()
    monkeypatch.setattr(module, "LOGS", logs)
    files = {
        "collect_lift.json": {"demos": 300},
        "train_lift_automa-chunk10.json": {"steps": 2000, "seconds": 300.0},
        "eval_lift_automa-chunk10.json": {
            "success_rate": 0.95,
            "wilson_95": [0.89, 0.98],
            "trials": 100,
            "policy_ms_per_step": 6.1,
            "stages": {"scored": 100, "reached": 100, "lifted": 97, "success": 95},
        },
        "inspect_lift_automa-chunk10.json": {
            "category": {"Object": {"accuracy": 1.0, "classes": 1, "majority": 1.0}},
            "point2d": {"RedLoc": {"mean_px": 1.14, "sd_px": 0.84}},
            "end_effector": {"Arm": {"mean_cm": 0.2, "sd_cm": 0.11}},
        },
    }
    for name, content in files.items():
        (logs / name).write_text(json.dumps(content))
    return module


def test_each_table_has_the_run_labelled_by_its_variant(table: ModuleType) -> None:
    results = table.results_table().splitlines()
    assert results[2] == (
        "| AutoMA, action chunks of 10 | lift | 95% (89%-98%) | 100 | 100% | 300 | 2000 | "
        "5.0 min | 128 px | 6.1 |"
    )
    assert table.stages_table().splitlines()[2] == (
        "| AutoMA, action chunks of 10 | lift | 100 | 100 | 97 | - | 95 | centre, 4 cm |"
    )
    assert table.inspect_table().splitlines()[2] == (
        "| AutoMA, action chunks of 10 | lift | Object 100% (one class) | "
        "RedLoc 1.14 ± 0.84 px | Arm 0.20 ± 0.11 cm |"
    )


def test_a_trial_log_with_box_gaps_is_marked_as_scored_by_the_box(table: ModuleType) -> None:
    trial = {"trial": 0, "success": True, "stage": "success", "closest_cm": 3.1, "gap_cm": 0.0}
    (table.LOGS / "eval_lift_automa-chunk10.jsonl").write_text(json.dumps(trial) + "\n")
    assert table.stages_table().splitlines()[2].endswith("| 95 | box, 2 cm |")


def test_the_readme_tables_are_rewritten_where_they_stand(
    table: ModuleType, tmp_path: Path
) -> None:
    headers = [make().splitlines()[0] for make in (table.results_table, table.stages_table)]
    inspect_header = table.inspect_table().splitlines()[0]
    readme = tmp_path / "README.md"
    old_rows = "| stale | row |\n| another | stale row |"
    readme.write_text(
        f"# Results\n\n{headers[0]}\n{old_rows}\n\nStages:\n\n{headers[1]}\n{old_rows}\n\n"
        f"Table III:\n\n{inspect_header}\n{old_rows}\nThe end.\n"
    )
    table.update_readme(readme)
    text = readme.read_text()
    assert "stale" not in text
    for make in (table.results_table, table.stages_table, table.inspect_table):
        assert make() in text
    assert text.startswith("# Results\n\n") and text.endswith("\nThe end.\n")
    assert "\nStages:\n" in text and "\nTable III:\n" in text


def test_a_readme_without_a_table_is_left_alone(table: ModuleType, tmp_path: Path) -> None:
    readme = tmp_path / "README.md"
    readme.write_text("# No tables here\n")
    with pytest.raises(SystemExit, match="no table with the header"):
        table.update_readme(readme)
    assert readme.read_text() == "# No tables here\n"
