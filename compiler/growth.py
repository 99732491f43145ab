"""The growth chain on the synthetic squares: lift-like -> stack-like -> stack with distractors.

It mirrors the paper's Fig. 9 (h_lift -> h_stack -> h_stack_dist) without a
simulator. Every image is `SyntheticConfig.image_size` pixels with coloured squares:

- `lift`: one red square; "lift the red square"; the action is its centre.
- `stack`: a red and a green square; "stack the red square on the green square";
  the action is both centres (where to pick, where to place).
- `stack_dist`: four squares of four colours; two of them are named as the top and
  the bottom square, two are distractors; the action is the two named centres.

Actions are in [-1, 1] image coordinates (as in `compiler.synthetic`). A sample
succeeds when every point of the predicted action lies within a tolerance (in
pixels) of its target. The hierarchies are `hierarchies/synthetic_lift.hier`,
`synthetic_stack.hier` and `synthetic_stack_dist.hier`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from compiler.batch import Demos
from compiler.synthetic import BACKGROUND, PALETTE, SyntheticConfig

if TYPE_CHECKING:
    from compiler.model import PlanModel


@dataclass(frozen=True)
class GrowthTask:
    """One stage: which colours appear, which are named, and the instruction."""

    name: str
    instruction: str
    colours: tuple[str, ...]  # the colours on the table; `squares` of them per image
    squares: int
    points: int  # named squares: 1 (lift) or 2 (top, bottom)
    fixed: bool  # the named squares are the first colours, always (no language needed)


GROWTH_TASKS: dict[str, GrowthTask] = {
    "lift": GrowthTask("lift", "lift the {object} square", ("red",), 1, 1, fixed=True),
    "stack": GrowthTask(
        "stack", "stack the {top} square on the {bottom} square", ("red", "green"), 2, 2, True
    ),
    "stack_dist": GrowthTask(
        "stack_dist",
        "stack the {top} square on the {bottom} square",
        ("red", "green", "blue", "yellow"),
        4,
        2,
        fixed=False,
    ),
}
GROWTH_CHAIN: tuple[str, ...] = ("lift", "stack", "stack_dist")


def growth_task(name: str) -> GrowthTask:
    """The task called `name`, or a ValueError that lists the known ones."""
    task = GROWTH_TASKS.get(name)
    if task is None:
        raise ValueError(f"unknown growth task `{name}`; use one of {', '.join(GROWTH_TASKS)}")
    return task


def generate(task: str, count: int, seed: int, config: SyntheticConfig | None = None) -> Demos:
    """`count` samples of a growth task drawn from `seed`."""
    spec = growth_task(task)
    config = config or SyntheticConfig()
    rng = np.random.default_rng(seed)
    size, square = config.image_size, config.square
    images = np.empty((count, 3, size, size), dtype=np.uint8)
    images[:] = np.array(BACKGROUND, dtype=np.uint8)[None, :, None, None]
    instructions: list[str] = []
    objects: list[dict[str, tuple[float, float]]] = []
    actions = np.empty((count, 2 * spec.points), dtype=np.float32)
    for row in range(count):
        if spec.fixed:
            colours = list(spec.colours[: spec.squares])
        else:
            order = rng.permutation(len(spec.colours))[: spec.squares]
            colours = [spec.colours[int(i)] for i in order]
        placed: dict[str, tuple[float, float]] = {}
        for colour, (x, y) in zip(colours, _layout(rng, config, spec.squares), strict=True):
            images[row, :, y : y + square, x : x + square] = np.array(PALETTE[colour])[
                :, None, None
            ]
            placed[colour] = (x + square / 2.0, y + square / 2.0)  # pixel i spans [i, i + 1)
        named = colours[: spec.points]
        if spec.points == 1:
            instructions.append(spec.instruction.format(object=named[0]))
        else:
            instructions.append(spec.instruction.format(top=named[0], bottom=named[1]))
        objects.append(placed)
        actions[row] = [value / size * 2.0 - 1.0 for colour in named for value in placed[colour]]
    return Demos(
        instructions=instructions,
        observations={config.image_input: images},
        actions=actions,
        objects=objects,
    )


def _layout(rng: np.random.Generator, config: SyntheticConfig, count: int) -> list[tuple[int, int]]:
    """Top-left corners of `count` squares that neither overlap nor touch."""
    limit = config.image_size - config.square
    reach = config.square + config.gap
    while True:
        corners: list[tuple[int, int]] = []
        for _ in range(200):
            x, y = (int(value) for value in rng.integers(0, limit + 1, size=2))
            if all(abs(x - a) >= reach or abs(y - b) >= reach for a, b in corners):
                corners.append((x, y))
                if len(corners) == count:
                    return corners


def action_success(
    model: PlanModel, demos: Demos, tolerance: float = 3.0, batch_size: int = 256
) -> dict[str, float]:
    """Share of samples with every action point within `tolerance` pixels; mean pixel error."""
    import torch

    from compiler.batch import make_batch

    assert demos.actions is not None
    size = next(iter(demos.observations.values())).shape[-1]
    model.eval()
    hits = 0
    error_sum = 0.0
    points = 0
    with torch.no_grad():
        for begin in range(0, len(demos), batch_size):
            rows = list(range(begin, min(begin + batch_size, len(demos))))
            batch = make_batch(model.plan, demos, rows)
            predicted = model(batch.inputs).predictions[model.plan.output]
            target = torch.as_tensor(demos.actions[rows])
            error = ((predicted - target).reshape(len(rows), -1, 2) * (size / 2.0)).norm(dim=-1)
            hits += int((error <= tolerance).all(dim=1).sum())
            error_sum += float(error.sum())
            points += error.numel()
    return {"success": hits / len(demos), "action_px": error_sum / max(points, 1)}
