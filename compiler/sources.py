"""Data sources for training runs: where samples come from, and how they are recorded.

A run asks its source for a training set, a held-out set, a description for the
checkpoint (`DatasetInfo`: fingerprint and normalisation stats) and its metrics.
`SyntheticSource` draws the synthetic squares (`compiler.synthetic`, and the growth
chain of `compiler.growth`); a robot dataset is another class with the same methods.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np

from compiler.batch import Demos
from compiler.checkpoint import DatasetInfo, Stats

if TYPE_CHECKING:
    from compiler.model import PlanModel

# Held-out samples are drawn from a seed this far from the training seed.
_HELD_OUT_OFFSET = 1_000_003
PICK = "pick"


class DataSource(Protocol):
    """What a training run needs from its data."""

    def training(self) -> Demos:
        """The training samples (the same on every call)."""
        ...

    def held_out(self) -> Demos:
        """Samples never trained on, for evaluation."""
        ...

    def info(self) -> DatasetInfo:
        """The record that goes into checkpoints."""
        ...

    def metrics(self, model: PlanModel, demos: Demos) -> dict[str, float]:
        """Evaluation metrics of `model` on `demos`."""
        ...


@dataclass
class SyntheticSource:
    """The synthetic squares: `pick` (compiler.synthetic) or a growth stage (compiler.growth)."""

    task: str
    train_size: int = 2000
    held_out_size: int = 256
    seed: int = 0
    squares: int | None = None  # `pick` only: squares per image (target + distractors)
    tolerance: float = 3.0  # pixels, for the `success` metric

    def __post_init__(self) -> None:
        from compiler.growth import GROWTH_TASKS

        known = (PICK, *GROWTH_TASKS)
        if self.task not in known:
            raise ValueError(f"unknown synthetic task `{self.task}`; use one of {', '.join(known)}")
        if self.train_size < 1 or self.held_out_size < 1:
            raise ValueError("the synthetic training and held-out sets need at least one sample")
        if self.squares is not None and self.task != PICK:
            raise ValueError(f"--squares applies to the `{PICK}` task only")
        from compiler.synthetic import SyntheticConfig

        # Built now, so that a bad value is reported before anything trains.
        self._pick = SyntheticConfig(squares=self.squares) if self.squares else SyntheticConfig()
        self._cache: dict[str, Demos] = {}

    def _draw(self, count: int, seed: int) -> Demos:
        if self.task == PICK:
            from compiler.synthetic import generate

            return generate(count, seed, self._pick)
        from compiler.growth import generate as generate_growth

        return generate_growth(self.task, count, seed)

    def training(self) -> Demos:
        """The fixed training set (a small set shows what supervision buys)."""
        if "train" not in self._cache:
            self._cache["train"] = self._draw(self.train_size, self.seed)
        return self._cache["train"]

    def held_out(self) -> Demos:
        """Layouts drawn from another seed."""
        if "held_out" not in self._cache:
            self._cache["held_out"] = self._draw(self.held_out_size, self.seed + _HELD_OUT_OFFSET)
        return self._cache["held_out"]

    def info(self) -> DatasetInfo:
        """Fingerprint and stats of the training set."""
        demos = self.training()
        details: dict[str, object] = {
            "task": self.task,
            "seed": self.seed,
            "held_out": self.held_out_size,
            "held_out_seed": self.seed + _HELD_OUT_OFFSET,
        }
        if self.squares is not None:
            details["squares"] = self.squares
        return DatasetInfo(
            source=f"synthetic:{self.task}",
            fingerprint=fingerprint(demos),
            samples=len(demos),
            details=details,
            normalisation=normalisation_stats(demos),
        )

    def metrics(self, model: PlanModel, demos: Demos) -> dict[str, float]:
        """The compiler's per-head metrics, plus action success within the tolerance."""
        from compiler.growth import action_success
        from compiler.training import evaluate

        found = evaluate(model, demos)
        found.update(action_success(model, demos, self.tolerance))
        return found


def fingerprint(demos: Demos) -> str:
    """sha256 of every sample: instructions, observations, actions, objects, fields, answers."""
    digest = hashlib.sha256()

    def array(tag: str, value: np.ndarray) -> None:
        value = np.ascontiguousarray(value)
        digest.update(f"{tag}\0{value.dtype.str}\0{value.shape}\0".encode())
        digest.update(value.tobytes())

    digest.update(json.dumps(demos.instructions, ensure_ascii=False).encode("utf-8"))
    for name in sorted(demos.observations):
        array(f"obs/{name}", demos.observations[name])
    if demos.actions is not None:
        array("action", demos.actions)
    if demos.objects is not None:
        objects = [{k: list(v) for k, v in sorted(row.items())} for row in demos.objects]
        digest.update(json.dumps(objects).encode("utf-8"))
    # Only when there are any, so that data without other cameras keeps its fingerprint.
    for image, table in sorted(demos.objects_by_image.items()):
        rows = [{k: list(v) for k, v in sorted(row.items())} for row in table]
        digest.update(json.dumps({image: rows}).encode("utf-8"))
    for key in sorted(demos.fields):
        array(f"field/{key}", demos.fields[key])
    digest.update(json.dumps(demos.answers, sort_keys=True, ensure_ascii=False).encode("utf-8"))
    return digest.hexdigest()


def normalisation_stats(demos: Demos) -> dict[str, Stats]:
    """Per-dimension mean, std, min and max of the actions, vector observations and fields.

    Images get per-channel stats (in [0, 1] for uint8 images).
    """
    found: dict[str, Stats] = {}

    def add(tag: str, value: np.ndarray, axes: tuple[int, ...]) -> None:
        value = np.asarray(value, dtype=np.float64)
        if value.size == 0:
            return
        found[tag] = Stats(
            mean=tuple(float(v) for v in value.mean(axis=axes).ravel()),
            std=tuple(float(v) for v in value.std(axis=axes).ravel()),
            min=tuple(float(v) for v in value.min(axis=axes).ravel()),
            max=tuple(float(v) for v in value.max(axis=axes).ravel()),
        )

    if demos.actions is not None:
        actions = np.asarray(demos.actions)
        add("action", actions.reshape(len(actions), -1), (0,))
    for name, value in sorted(demos.observations.items()):
        if value.ndim == 4:  # N x C x H x W images: per channel
            scale = 255.0 if value.dtype == np.uint8 else 1.0
            add(f"obs/{name}", value.astype(np.float64) / scale, (0, 2, 3))
        elif value.ndim == 2:
            add(f"obs/{name}", value, (0,))
    for key, value in sorted(demos.fields.items()):
        array = np.asarray(value)
        if np.issubdtype(array.dtype, np.number):
            add(f"field/{key}", array.reshape(len(array), -1), (0,))
    return found
