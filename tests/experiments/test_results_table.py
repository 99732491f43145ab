"""The results script: tables from run logs, and the README's tables rewritten in place."""

from __future__ import annotations

import json
from pathlib import Path
from types import ModuleType

import pytest

from tests.experiments import load_script


@pytest.fixture
def table(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> ModuleType:
    """``experiments/table2/table.py`` reading the logs of one Lift run in ``tmp_path``."""
    module = load_script("table")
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
            "other": {
                "Offset": {"mae": 0.083, "mae_field": 0.048, "field": "target_offset"},
                "Yaw": {"mae": 0.068},
            },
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
        "RedLoc 1.14 ± 0.84 px | Arm 0.20 ± 0.11 cm | Offset 0.048 (target_offset), "
        "Yaw 0.068 (z) |"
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
    best_header = table.best_table().splitlines()[0]
    readme = tmp_path / "README.md"
    old_rows = "| stale | row |\n| another | stale row |"
    readme.write_text(
        f"# Results\n\nBest:\n\n{best_header}\n{old_rows}\n\nAll:\n\n"
        f"{headers[0]}\n{old_rows}\n\nStages:\n\n{headers[1]}\n{old_rows}\n\n"
        f"Table III:\n\n{inspect_header}\n{old_rows}\nThe end.\n"
    )
    table.update_readme(readme)
    text = readme.read_text()
    assert "stale" not in text
    for make in (table.best_table, table.results_table, table.stages_table, table.inspect_table):
        assert make() in text
    assert text.startswith("# Results\n\nBest:\n\n") and text.endswith("\nThe end.\n")
    assert "\nAll:\n" in text and "\nStages:\n" in text and "\nTable III:\n" in text


def test_the_best_table_takes_each_methods_best_run_of_100_trials_or_more(
    table: ModuleType,
) -> None:
    def run(name: str, rate: float, trials: int, wilson: list[float]) -> None:
        (table.LOGS / f"train_lift_{name}.json").write_text(
            json.dumps({"steps": 2000, "seconds": 60.0})
        )
        evaluation = {
            "success_rate": rate,
            "wilson_95": wilson,
            "trials": trials,
            "policy_ms_per_step": 6.0,
        }
        (table.LOGS / f"eval_lift_{name}.json").write_text(json.dumps(evaluation))

    run("automa", 0.81, 100, [0.72, 0.87])
    run("automa-chunk10-seed1", 1.0, 30, [0.89, 1.0])  # too few trials to count
    run("modattn", 0.08, 100, [0.04, 0.15])
    assert table.best_table().splitlines()[2:] == [
        "| lift | AutoMA | 100% | 95% (89%-98%) | 2 | AutoMA, action chunks of 10 |",
        "| lift | ModAttn | 96% | 8% (4%-15%) | 1 | ModAttn |",
    ]


def test_a_readme_without_a_table_is_left_alone(table: ModuleType, tmp_path: Path) -> None:
    readme = tmp_path / "README.md"
    readme.write_text("# No tables here\n")
    with pytest.raises(SystemExit, match="no table with the header"):
        table.update_readme(readme)
    assert readme.read_text() == "# No tables here\n"


def test_tables_split_over_two_files_are_each_rewritten_where_they_stand(
    table: ModuleType, tmp_path: Path
) -> None:
    makers = (table.best_table, table.results_table, table.stages_table, table.inspect_table)
    headers = [make().splitlines()[0] for make in makers]
    stale = "| stale | row |"
    readme, findings = tmp_path / "README.md", tmp_path / "FINDINGS.md"
    readme.write_text(f"# R\n\n{headers[0]}\n{stale}\n\n{headers[1]}\n{stale}\n")
    findings.write_text(f"# F\n\n{headers[2]}\n{stale}\n\n{headers[3]}\n{stale}\n")
    table.update_readme(readme, findings)
    assert readme.read_text() == f"# R\n\n{makers[0]()}\n\n{makers[1]()}\n"
    assert findings.read_text() == f"# F\n\n{makers[2]()}\n\n{makers[3]()}\n"


def test_a_table_in_neither_file_leaves_both_files_alone(table: ModuleType, tmp_path: Path) -> None:
    header = table.best_table().splitlines()[0]
    readme, findings = tmp_path / "README.md", tmp_path / "FINDINGS.md"
    readme.write_text(f"{header}\n| stale | row |\n")
    findings.write_text("# nothing\n")
    with pytest.raises(SystemExit, match="no table with the header"):
        table.update_readme(readme, findings)
    assert readme.read_text() == f"{header}\n| stale | row |\n"
