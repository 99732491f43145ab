"""The synthetic task: pick the named square among coloured squares, without a simulator.

A sample is a small RGB image with `squares` coloured squares of distinct colours
(one target, the rest distractors) and the instruction "pick the <colour> square".
Labels: the colour (for a category module) and every square's pixel centre (for a
`detect` module). The action is the target's centre in [-1, 1] image coordinates.
`hierarchies/synthetic.hier` is the hierarchy for it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from compiler.batch import Demos

PALETTE: dict[str, tuple[int, int, int]] = {
    "red": (220, 40, 40),
    "green": (40, 180, 60),
    "blue": (50, 80, 230),
    "yellow": (230, 210, 40),
    "magenta": (210, 50, 200),
    "cyan": (40, 210, 220),
}
BACKGROUND = (24, 24, 24)


@dataclass(frozen=True)
class SyntheticConfig:
    """Image size, square size and how many squares (the target plus distractors)."""

    image_size: int = 64
    square: int = 6
    squares: int = 4
    colours: tuple[str, ...] = tuple(PALETTE)
    gap: int = 2  # pixels between squares, so they never touch
    instruction: str = "pick the {colour} square"
    image_input: str = "Image"

    def __post_init__(self) -> None:
        unknown = [c for c in self.colours if c not in PALETTE]
        if unknown:
            raise ValueError(
                f"SyntheticConfig.colours has unknown colours {unknown}; "
                f"use some of {list(PALETTE)}"
            )
        if not 1 <= self.squares <= len(self.colours):
            raise ValueError(
                f"SyntheticConfig.squares={self.squares} needs between 1 and "
                f"{len(self.colours)} (one colour per square)"
            )
        if self.square < 1 or self.square * 2 > self.image_size:
            raise ValueError(
                f"SyntheticConfig.square={self.square} does not fit a {self.image_size}-pixel image"
            )

    @property
    def distractors(self) -> int:
        """Squares that are not the target."""
        return self.squares - 1


def generate(count: int, seed: int, config: SyntheticConfig | None = None) -> Demos:
    """`count` samples drawn from `seed`: images N x 3 x S x S (uint8), labels and actions."""
    config = config or SyntheticConfig()
    rng = np.random.default_rng(seed)
    size, square = config.image_size, config.square
    images = np.empty((count, 3, size, size), dtype=np.uint8)
    images[:] = np.array(BACKGROUND, dtype=np.uint8)[None, :, None, None]
    instructions: list[str] = []
    objects: list[dict[str, tuple[float, float]]] = []
    actions = np.empty((count, 2), dtype=np.float32)
    for row in range(count):
        colours = rng.choice(len(config.colours), size=config.squares, replace=False)
        corners = _place(rng, config)
        placed: dict[str, tuple[float, float]] = {}
        for colour_index, (x, y) in zip(colours, corners, strict=True):
            name = config.colours[int(colour_index)]
            images[row, :, y : y + square, x : x + square] = np.array(PALETTE[name])[:, None, None]
            placed[name] = (x + square / 2.0, y + square / 2.0)  # pixel i spans [i, i + 1)
        target = config.colours[int(colours[0])]
        instructions.append(config.instruction.format(colour=target))
        objects.append(placed)
        u, v = placed[target]
        actions[row] = (u / size * 2.0 - 1.0, v / size * 2.0 - 1.0)
    return Demos(
        instructions=instructions,
        observations={config.image_input: images},
        actions=actions,
        objects=objects,
    )


def _place(rng: np.random.Generator, config: SyntheticConfig) -> list[tuple[int, int]]:
    """Top-left corners of non-overlapping squares, by rejection."""
    limit = config.image_size - config.square
    reach = config.square + config.gap
    while True:
        corners: list[tuple[int, int]] = []
        for _ in range(200):
            x, y = (int(value) for value in rng.integers(0, limit + 1, size=2))
            if all(abs(x - a) >= reach or abs(y - b) >= reach for a, b in corners):
                corners.append((x, y))
                if len(corners) == config.squares:
                    return corners


def action_pixels(actions: np.ndarray, image_size: int) -> np.ndarray:
    """Actions in [-1, 1] image coordinates -> pixels."""
    return (np.asarray(actions) + 1.0) / 2.0 * image_size


def target_pixels(demos: Demos) -> np.ndarray:
    """The target's centre (u, v) in pixels for every sample."""
    assert demos.actions is not None
    size = next(iter(demos.observations.values())).shape[-1]
    return action_pixels(demos.actions, size)
