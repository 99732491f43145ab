"""Property tests: random valid hierarchies in random layouts survive fmt with meaning intact."""

from __future__ import annotations

import random

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from automa_dsl import load
from automa_dsl.checker import check
from automa_dsl.formatter import format_hierarchy, format_text
from automa_dsl.syntax import parse

from .hierarchies import Layout, hierarchies

# A fixed example stream: a failure here reproduces on every run.
PROPERTY = settings(
    max_examples=60,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.large_base_example],
)


@PROPERTY
@given(hierarchies())
def test_generated_hierarchies_are_valid(h) -> None:  # noqa: ANN001
    assert [d for d in check(h) if d.severity == "error"] == []


@PROPERTY
@given(hierarchies())
def test_canonical_text_loads_back_to_the_same_hierarchy(h) -> None:  # noqa: ANN001
    assert load(format_hierarchy(h)) == h


@PROPERTY
@given(hierarchies(), st.randoms(use_true_random=False), st.booleans())
def test_fmt_is_idempotent_and_keeps_the_meaning(h, rng: random.Random, keep_order: bool) -> None:  # noqa: ANN001
    text = Layout(rng, comments=True, keep_order=keep_order).write(h)
    assert load(text) == h
    once = format_text(text)
    assert format_text(once) == once
    assert load(once) == h


@PROPERTY
@given(hierarchies(), st.randoms(use_true_random=False))
def test_the_hash_ignores_layout_and_comments(h, rng: random.Random) -> None:  # noqa: ANN001
    with_comments = Layout(rng, comments=True, keep_order=False).write(h)
    without = Layout(rng, comments=False, keep_order=False).write(h)
    assert load(with_comments).hash == load(without).hash == h.hash
    assert load(format_text(with_comments)).hash == h.hash


@PROPERTY
@given(hierarchies(), st.randoms(use_true_random=False))
def test_every_comment_survives_fmt_in_order(h, rng: random.Random) -> None:  # noqa: ANN001
    layout = Layout(rng, comments=True, keep_order=True)
    text = layout.write(h)
    assert [c.text.rstrip() for c in parse(text).comments] == layout.written
    formatted = format_text(text)
    assert [c.text.rstrip() for c in parse(formatted).comments] == layout.written


@PROPERTY
@given(hierarchies())
def test_the_hash_changes_with_the_meaning(h) -> None:  # noqa: ANN001
    assert h.model_copy(update={"version": h.version + 1}).hash != h.hash
    renamed = h.model_copy(update={"name": h.name + "x"})
    assert renamed.hash != h.hash
