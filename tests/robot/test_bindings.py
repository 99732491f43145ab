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
