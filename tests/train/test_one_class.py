"""A category module of several classes trained on labels of one of them is warned about."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from automa_dsl.loader import load
from automa_robot.policy_data import one_class_warnings
from tests.train.conftest import LIFT, TINY, automa

FOUR_COLOURS = "category(red, green, blue, yellow)"


def test_a_four_colour_category_on_red_only_demos_is_warned_about(
    lift_data: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    text = LIFT.read_text(encoding="utf-8")
    assert "category(red)" in text
    four = tmp_path / "lift4.hier"
    four.write_text(text.replace("category(red)", FOUR_COLOURS), encoding="utf-8")
    for path, out in ((LIFT, tmp_path / "one"), (four, tmp_path / "four")):
        code = automa(
            "train",
            str(path),
            "--data",
            str(lift_data),
            "--out",
            str(out),
            "--steps",
            "2",
            "--quiet",
            "--json",
            *TINY,
        )
        assert code == 0
    captured = capsys.readouterr()
    summaries = [json.loads(part) for part in captured.out.replace("}\n{", "}\n\n{").split("\n\n")]
    assert summaries[0]["warnings"] == [], "one class by design is not warned about"
    (warning,) = summaries[1]["warnings"]
    assert warning.startswith("module Object: every training label is 'red' of its 4 classes")
    assert captured.err.count("automa train: warning: module Object") == 1


def test_a_field_category_warns_by_class_name_and_a_varied_one_does_not() -> None:
    hierarchy = load(
        """hierarchy held {
  version 1
  instruction "hold it"
  input EE : vector(7)
  module Held : category(empty, held) <- EE   ~ field(held)
  module CTRL : action(7)             <- Held ~ action
  output CTRL
}
"""
    )

    def record(*held: int) -> SimpleNamespace:
        return SimpleNamespace(slots={}, fields={"held": np.array(held, dtype=np.float32)})

    (warning,) = one_class_warnings(hierarchy, [record(1, 1), record(1)])
    assert "every training label is 'held' of its 2 classes (empty, held)" in warning
    assert one_class_warnings(hierarchy, [record(0, 0), record(0, 1)]) == []
    assert one_class_warnings(hierarchy, []) == []
