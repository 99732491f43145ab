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
        corners = place_squares(rng, config, config.squares)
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


def place_squares(
    rng: np.random.Generator, config: SyntheticConfig, count: int
) -> list[tuple[int, int]]:
    """Top-left corners of `count` squares that neither overlap nor touch, by rejection."""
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


def action_pixels(actions: np.ndarray, image_size: int) -> np.ndarray:
    """Actions in [-1, 1] image coordinates -> pixels."""
    return (np.asarray(actions) + 1.0) / 2.0 * image_size


def target_pixels(demos: Demos) -> np.ndarray:
    """The target's centre (u, v) in pixels for every sample."""
    assert demos.actions is not None
    size = next(iter(demos.observations.values())).shape[-1]
    return action_pixels(demos.actions, size)


@dataclass(frozen=True)
class SyntheticRun:
    """One training run on the synthetic task: a fixed small training set, held-out layouts."""

    mask_mode: str = "hard"
    hierarchy_loss: bool = True  # L_h (only where the mask mode trains it)
    subtask_loss: bool = True  # L_sub
    train_size: int = 512
    test_size: int = 512
    steps: int = 300
    batch_size: int = 32
    learning_rate: float = 1e-3
    width: int = 64
    heads: int = 4
    seed: int = 0
    threads: int | None = 1
    task: SyntheticConfig = SyntheticConfig()


def train_and_evaluate(run: SyntheticRun, hierarchy_path: str | None = None) -> dict[str, float]:
    """Train on `run.train_size` fixed samples, evaluate on unseen layouts; metrics by name.

    `action_px` is the action's error in pixels (the target's centre), `action_within_3px`
    the share within 3 pixels; the per-head metrics are those of `training.evaluate`.
    """
    import time
    from pathlib import Path

    import torch

    from automa_dsl.loader import load
    from compiler.batch import make_batch
    from compiler.config import LossConfig, ModelConfig, TrainConfig
    from compiler.lower import lower
    from compiler.model import build_model
    from compiler.training import Trainer, evaluate, fixed_set_batches

    path = hierarchy_path or str(
        Path(__file__).resolve().parents[1] / "hierarchies" / "synthetic.hier"
    )
    plan = lower(load(path), run.mask_mode)  # type: ignore[arg-type]
    model = build_model(
        plan,
        ModelConfig(
            width=run.width,
            heads=run.heads,
            text_encoder="learned",
            text_buckets=256,
            seed=run.seed,
        ),
    )
    # Training and test layouts come from different seeds: the test layouts are unseen.
    train = generate(run.train_size, seed=10_000 + run.seed, config=run.task)
    test = generate(run.test_size, seed=20_000 + run.seed, config=run.task)
    losses = LossConfig(
        hierarchy_weight=1.0 if run.hierarchy_loss else 0.0,
        subtask_weight=1.0 if run.subtask_loss else 0.0,
    )
    config = TrainConfig(
        steps=run.steps,
        batch_size=run.batch_size,
        learning_rate=run.learning_rate,
        seed=run.seed,
        threads=run.threads,
        loss=losses,
    )
    previous_threads = torch.get_num_threads()
    start = time.perf_counter()
    try:
        trainer = Trainer(model, config)
        trainer.fit(fixed_set_batches(model, train, run.batch_size, run.seed))
        metrics = evaluate(model, test)
        with torch.no_grad():
            batch = make_batch(plan, test, list(range(len(test))))
            predicted = model(batch.inputs).predictions[plan.output].numpy()
    finally:
        torch.set_num_threads(previous_threads)
    error = np.linalg.norm(
        action_pixels(predicted, run.task.image_size) - target_pixels(test), axis=1
    )
    metrics["action_px"] = float(error.mean())
    metrics["action_within_3px"] = float((error <= 3.0).mean())
    metrics["seconds"] = time.perf_counter() - start
    return metrics
