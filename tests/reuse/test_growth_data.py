"""The synthetic growth chain's data: what each stage draws, and that it fits its hierarchy."""

from __future__ import annotations

import numpy as np
import pytest

from compiler import lower
from compiler.batch import make_batch
from compiler.growth import GROWTH_CHAIN, generate
from compiler.synthetic import BACKGROUND, PALETTE

from .support import library


@pytest.mark.parametrize("task", GROWTH_CHAIN)
def test_actions_are_the_named_squares_and_the_image_shows_them(task: str) -> None:
    demos = generate(task, 40, seed=3)
    assert demos.actions is not None and demos.objects is not None
    size = demos.observations["Image"].shape[-1]
    for row in range(len(demos)):
        words = demos.instructions[row].split()
        named = [words[2]] if task == "lift" else [words[2], words[6]]
        expected = [v / size * 2 - 1 for colour in named for v in demos.objects[row][colour]]
        assert np.allclose(demos.actions[row], expected)
        image = demos.observations["Image"][row]
        for colour, (u, v) in demos.objects[row].items():
            assert tuple(image[:, int(v), int(u)]) == PALETTE[colour]
        painted = (image != np.array(BACKGROUND)[:, None, None]).any(axis=0).sum()
        assert painted == 36 * len(demos.objects[row])  # 6 x 6 squares that never overlap


def test_stages_differ_as_in_the_growth_chain() -> None:
    lift, stack, dist = (generate(task, 200, seed=0) for task in GROWTH_CHAIN)
    assert set(lift.instructions) == {"lift the red square"}
    assert set(stack.instructions) == {"stack the red square on the green square"}
    assert all(set(row) == {"red", "green"} for row in stack.objects or [])
    assert len(set(dist.instructions)) == 12  # every ordered pair of 4 colours
    assert all(len(row) == 4 for row in dist.objects or [])


def test_same_seed_same_samples_other_seed_other_samples() -> None:
    first, again, other = (
        generate("stack_dist", 8, 1),
        generate("stack_dist", 8, 1),
        generate("stack_dist", 8, 2),
    )
    assert np.array_equal(first.observations["Image"], again.observations["Image"])
    assert first.instructions == again.instructions
    assert not np.array_equal(first.observations["Image"], other.observations["Image"])


@pytest.mark.parametrize("task", GROWTH_CHAIN)
def test_each_stage_fits_its_hierarchy(task: str) -> None:
    plan = lower(library(f"synthetic_{task}"))
    batch = make_batch(plan, generate(task, 4, seed=0), [0, 1, 2, 3])
    assert batch.labels[plan.output].shape == (4, 2 if task == "lift" else 4)
    assert all(bool(present.all()) for present in batch.present.values())


def test_growth_experiment_plumbing_on_a_tiny_budget(tmp_path) -> None:
    from compiler.growth import GrowthConfig, run_growth

    from .support import LIBRARY

    config = GrowthConfig(
        max_steps=4, parent_steps=2, ablation_steps=2, eval_every=2, train_size=16,
        held_out=8, width=16, heads=2, batch_size=4,
    )  # fmt: skip
    lines: list[str] = []
    results = run_growth(config, LIBRARY, tmp_path, report=lines.append)
    assert [(r.stage, r.start, r.variant) for r in results] == [
        ("lift", "scratch", "file rules"),
        ("stack", "scratch", "file rules"),
        ("stack", "lift", "file rules"),
        ("stack", "lift", "Image freeze"),
        ("stack_dist", "scratch", "file rules"),
        ("stack_dist", "stack", "file rules"),
        ("stack_dist", "stack", "Image freeze"),
    ]
    assert len(lines) == len(results)
    by = {(r.stage, r.start, r.variant): r for r in results}
    # Parents train their whole budget; the last stage stops at its cap here.
    assert by[("lift", "scratch", "file rules")].steps == 2
    assert by[("stack", "lift", "file rules")].steps == 2
    assert by[("stack_dist", "stack", "file rules")].steps == 4
    assert by[("stack", "scratch", "file rules")].reuse is None
    grown = by[("stack_dist", "stack", "file rules")].reuse
    frozen = by[("stack_dist", "stack", "Image freeze")].reuse
    assert grown is not None and grown["freeze"] == 0 and grown["finetune"] > 0
    assert frozen is not None and frozen["freeze"] == 1
    for result in results:
        assert [step for step, _, _ in result.curve] == list(range(2, result.steps + 1, 2))
        # Parents (the runs a stage grows from) record how well their encoder sees each colour.
        parent = (result.stage, result.start) in {("lift", "scratch"), ("stack", "lift")}
        if parent and result.variant == "file rules":
            assert result.image_contrast is not None
            assert set(result.image_contrast) == {"red", "green", "blue", "yellow"}
            assert all(value > 0 for value in result.image_contrast.values())
        else:
            assert result.image_contrast is None
