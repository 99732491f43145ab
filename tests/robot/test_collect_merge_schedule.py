"""When `collect` merges waiting demos: often while the dataset is small, rarely once it is big."""

from __future__ import annotations

from automa_robot.collect import MERGE_EVERY, MERGE_INTERVAL, merge_due


def simulate(demos: int, seconds_per_demo: float) -> list[int]:
    """The stored count before each merge of a collection that finishes a demo at a steady rate."""
    since_merge = 0.0
    stored = waiting = 0
    merges = []
    for _ in range(demos):
        since_merge += seconds_per_demo
        waiting += 1
        if merge_due(waiting, stored, MERGE_EVERY, since_merge):
            merges.append(stored)
            stored, waiting, since_merge = stored + waiting, 0, 0.0
    return merges


def test_the_copies_stay_linear_in_the_final_size() -> None:
    # 1,800 demos (the paper's Sort with distractors) at one every 8 s: a merge every 25
    # demos or 2 minutes would copy the growing file 112 times, 55 times its final size.
    merges = simulate(1800, seconds_per_demo=8.0)
    assert sum(merges) <= 5 * 1800, sum(merges)
    assert len(merges) <= 25


def test_small_datasets_merge_every_batch() -> None:
    assert simulate(100, seconds_per_demo=0.1) == [0, 25, 50, 75]
    # Slow demos: the interval merges a small dataset before a batch is full.
    assert simulate(20, seconds_per_demo=50.0) == [0, 3, 6, 9, 12, 15]


def test_the_interval_applies_to_small_datasets_only() -> None:
    late = MERGE_INTERVAL + 1
    assert merge_due(1, 50, MERGE_EVERY, late)
    assert not merge_due(1, 1000, MERGE_EVERY, late)
    assert not merge_due(249, 1000, MERGE_EVERY, 0.0)
    assert merge_due(250, 1000, MERGE_EVERY, 0.0)
    assert not merge_due(0, 0, MERGE_EVERY, late)
