"""`check_bindings` reports each kind of mismatch between a hierarchy and a dataset."""

from __future__ import annotations

import json
from pathlib import Path

import h5py

from automa_dsl.loader import analyse_text
from automa_robot.bindings import check_bindings
from automa_robot.dataset import demo_names

HIERARCHIES = Path(__file__).resolve().parents[2] / "hierarchies"


def codes_for(text: str, dataset: Path) -> list[tuple[str, int]]:
    analysis = analyse_text(text)
    assert analysis.ok, [d.message for d in analysis.diagnostics]
    found = check_bindings(analysis.hierarchy, dataset, analysis.source_map)
    return [(d.code, d.line) for d in found if d.severity == "error"]


def seen_objects(dataset: Path) -> set[str]:
    with h5py.File(dataset, "r") as handle:
        return {json.loads(handle["data"][n].attrs["slots"])["object"] for n in demo_names(handle)}


def test_shipped_hierarchy_matches_its_data(datasets):
    text = (HIERARCHIES / "sort_dist.hier").read_text()
    assert codes_for(text, datasets["sort_dist"]) == []


def test_wrong_field_width_is_e501(datasets):
    text = (HIERARCHIES / "sort_dist.hier").read_text()
    broken = text.replace("module Arm    : vector(7)", "module Arm    : vector(6)")
    assert broken != text
    line = next(i for i, t in enumerate(broken.splitlines(), 1) if "vector(6)" in t)
    assert codes_for(broken, datasets["sort_dist"]) == [("E501", line)]


def test_missing_field_is_e501(datasets):
    text = (HIERARCHIES / "sort_dist.hier").read_text()
    broken = text.replace("field(robot0_eef_pose)", "field(robot0_eef_pos3)")
    assert [c for c, _ in codes_for(broken, datasets["sort_dist"])] == ["E501"]


def test_category_missing_a_seen_value_is_e502(datasets):
    text = (HIERARCHIES / "sort_dist.hier").read_text()
    seen = sorted(seen_objects(datasets["sort_dist"]))
    kept = [o for o in ("milk", "bread", "cereal", "can") if o != seen[0]]
    broken = text.replace("category(milk, bread, cereal, can)", f"category({', '.join(kept)})")
    assert [c for c, _ in codes_for(broken, datasets["sort_dist"])] == ["E502"]


def test_automa_check_with_data_reports_bindings_and_exits_1(datasets, tmp_path, capsys):
    from automa_dsl.cli import main

    good = HIERARCHIES / "sort_dist.hier"
    assert main(["check", str(good), "--data", str(datasets["sort_dist"])]) == 0
    broken = tmp_path / "broken.hier"
    broken.write_text(good.read_text().replace("field(robot0_eef_pose)", "field(robot0_eef_pos3)"))
    capsys.readouterr()
    assert main(["check", str(broken), "--data", str(datasets["sort_dist"]), "--json"]) == 1
    found = json.loads(capsys.readouterr().out)
    assert [d["code"] for d in found if d["severity"] == "error"] == ["E501"]
    assert found[0]["file"] == str(broken)


def test_automa_check_with_a_missing_dataset_is_a_one_line_error(tmp_path, capsys):
    from automa_dsl.cli import main

    assert main(["check", str(HIERARCHIES / "lift.hier"), "--data", str(tmp_path / "no.hdf5")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no.hdf5" in err[0]
