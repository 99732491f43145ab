"""The validation split: whole demos, chosen by episode seed."""

from __future__ import annotations

from automa_robot.policy_data import split_demos


def _held_seeds(seeds: list[int], fraction: float = 0.1, split_seed: int = 0) -> set[int]:
    _, held = split_demos(seeds, fraction, split_seed)
    return {seeds[i] for i in held}


def test_split_ignores_the_order_of_the_demos() -> None:
    seeds = list(range(1000, 1300))
    assert _held_seeds(seeds) == _held_seeds(seeds[::-1]) == _held_seeds(seeds[7:] + seeds[:7])


def test_a_grown_dataset_keeps_the_demos_it_held_out() -> None:
    first = list(range(300))
    held = _held_seeds(first)
    grown = _held_seeds(first + list(range(300, 600)))
    assert held and held <= grown
    assert not grown & set(first) - held  # no training demo of the first set moves over


def test_split_holds_out_about_the_fraction_and_whole_demos() -> None:
    seeds = list(range(2000))
    train, held = split_demos(seeds, 0.1, 0)
    assert sorted(train + held) == list(range(2000)) and not set(train) & set(held)
    assert 150 < len(held) < 250
    assert _held_seeds(seeds, split_seed=1) != _held_seeds(seeds)


def test_split_keeps_a_demo_on_each_side() -> None:
    for seeds in ([5, 9], [1, 2, 3]):
        train, held = split_demos(seeds, 0.1, 0)
        assert len(held) >= 1 and len(train) >= 1
        train, held = split_demos(seeds, 0.99, 0)
        assert len(held) >= 1 and len(train) >= 1
    assert split_demos([4], 0.5, 0) == ([0], [])
    assert split_demos([4, 5], 0.0, 0) == ([0, 1], [])
