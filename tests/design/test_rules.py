"""The prompt's design rule: no two modules share the same (input, output) pair."""

from __future__ import annotations

import pytest

from automa_dsl import analyse_text, load
from automa_dsl.design.backends import Answer
from automa_dsl.design.loop import judge
from automa_dsl.design.rules import DUPLICATE_PAIR, design_rules

from .conftest import LIBRARY

TWIN = (LIBRARY / "stack_dist.hier").read_text().replace("~ slot(bottom)", "~ slot(top)")


@pytest.mark.parametrize("path", sorted(LIBRARY.glob("*.hier")), ids=lambda p: p.stem)
def test_the_library_keeps_the_rule(path) -> None:
    assert design_rules(load(path)) == []


def test_two_modules_learning_the_same_from_the_same_sources_are_flagged() -> None:
    analysis = analyse_text(TWIN, "twin.hier")
    assert analysis.ok  # the language itself allows it
    assert analysis.hierarchy is not None
    found = design_rules(analysis.hierarchy, analysis.source_map)
    assert [d.code for d in found] == [DUPLICATE_PAIR]
    assert "`Top` and `Bottom`" in found[0].message
    assert (found[0].line, found[0].column) == (15, 10)


def test_the_loop_sends_the_rule_back() -> None:
    current, checked = judge(Answer(TWIN), 1, 1 << 20)
    assert checked is None
    assert "D001" in current.feedback() and "same (input, output) pair" in current.feedback()
