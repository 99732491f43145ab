"""A small reusable training loop: a model, batches and a config -> trained weights.

The loop knows plans and losses, not datasets: it takes any function from a step
number to a `Batch`. `fixed_set_batches` is the usual one, epochs over a fixed set.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch

from compiler.batch import Batch, Demos, make_batch
from compiler.config import TrainConfig
from compiler.losses import attention_targets, compute_losses, needs_attention
from compiler.model import PlanModel

BatchSource = Callable[[int], Batch]


@dataclass
class History:
    """Loss terms per step, and wall time."""

    steps: list[dict[str, float]] = field(default_factory=list)
    seconds: float = 0.0

    def last(self, key: str = "total", window: int = 20) -> float:
        """Mean of `key` over the last `window` steps."""
        values = [step[key] for step in self.steps[-window:] if key in step]
        return float(np.mean(values)) if values else float("nan")


class Trainer:
    """AdamW over the model's trainable parameters, warmup then cosine decay, gradient clip.

    Parameters with requires_grad=False (frozen by a reuse plan) are left out of the
    optimiser and get no gradient.
    """

    def __init__(self, model: PlanModel, config: TrainConfig) -> None:
        self.model = model
        self.config = config
        self.plan = model.plan
        if config.threads is not None:
            torch.set_num_threads(config.threads)
        self.parameters = [p for p in model.parameters() if p.requires_grad]
        if not self.parameters:
            raise ValueError("every parameter is frozen: nothing to train")
        self.optimizer = torch.optim.AdamW(
            self.parameters, lr=config.learning_rate, weight_decay=config.weight_decay
        )
        self.step_count = 0

    def learning_rate(self, step: int) -> float:
        """Linear warmup, then cosine decay to a tenth of the peak over `steps`."""
        peak = self.config.learning_rate
        if step < self.config.warmup_steps:
            return peak * (step + 1) / self.config.warmup_steps
        span = max(1, self.config.steps - self.config.warmup_steps)
        progress = min(1.0, (step - self.config.warmup_steps) / span)
        return peak * (0.1 + 0.9 * 0.5 * (1.0 + math.cos(math.pi * progress)))

    def step(self, batch: Batch) -> dict[str, float]:
        """One optimiser step on one batch; returns the loss terms as floats."""
        self.model.train()
        for group in self.optimizer.param_groups:
            group["lr"] = self.learning_rate(self.step_count)
        output = self.model(
            batch.inputs,
            need_attention=needs_attention(self.plan, self.config.loss, self.step_count),
        )
        terms = compute_losses(self.plan, output, batch, self.config.loss, self.step_count)
        self.optimizer.zero_grad(set_to_none=True)
        terms.total.backward()
        if self.config.grad_clip is not None:
            torch.nn.utils.clip_grad_norm_(self.parameters, self.config.grad_clip)
        self.optimizer.step()
        self.step_count += 1
        return terms.scalars()

    def fit(
        self,
        batches: BatchSource,
        steps: int | None = None,
        on_step: Callable[[int, dict[str, float]], None] | None = None,
    ) -> History:
        """Train for `steps` (default: the config's) more steps."""
        history = History()
        start = time.perf_counter()
        for _ in range(self.config.steps if steps is None else steps):
            scalars = self.step(batches(self.step_count))
            history.steps.append(scalars)
            if on_step is not None:
                on_step(self.step_count, scalars)
        history.seconds = time.perf_counter() - start
        return history


def fixed_set_batches(model: PlanModel, demos: Demos, batch_size: int, seed: int) -> BatchSource:
    """Epochs over a fixed set in a seeded order: batch k is the same on every run."""
    order: list[int] = []
    generator = np.random.default_rng(seed)
    size = len(demos)
    if size == 0:
        raise ValueError("the training set is empty")

    def batch_at(step: int) -> Batch:
        needed = (step + 1) * batch_size
        while len(order) < needed:
            order.extend(generator.permutation(size).tolist())
        return make_batch(model.plan, demos, order[step * batch_size : needed])

    return batch_at


@torch.no_grad()
def evaluate(model: PlanModel, demos: Demos, batch_size: int = 256) -> dict[str, float]:
    """Held-out metrics per head, and attention on target for every focused module.

    category: `accuracy/<M>`; point2d: `pixel_error/<M>` (mean) and `within_3px/<M>`;
    vector and action: `mae/<M>`; `attention_on_target/<M>` where the plan focuses.
    """
    model.eval()
    plan = model.plan
    focused = [t.module for t in plan.targets if t.focus]
    sums: dict[str, float] = {}
    for begin in range(0, len(demos), batch_size):
        rows = list(range(begin, min(begin + batch_size, len(demos))))
        batch = make_batch(plan, demos, rows)
        output = model(batch.inputs, need_attention=bool(focused))
        for head in plan.heads:
            if head.module not in batch.labels:
                continue
            prediction = output.predictions[head.module]
            label = batch.labels[head.module]
            present = batch.present[head.module]
            if not bool(present.any()):
                continue
            prediction, label = prediction[present], label[present]
            if head.type == "category":
                _add(sums, f"accuracy/{head.module}", (prediction.argmax(-1) == label).float())
            elif head.type == "point2d":
                error = (prediction - label).norm(dim=-1)
                _add(sums, f"pixel_error/{head.module}", error)
                _add(sums, f"within_3px/{head.module}", (error <= 3.0).float())
            else:
                _add(sums, f"mae/{head.module}", (prediction - label).abs().mean(dim=-1))
        if focused:
            targets = attention_targets(plan, batch, output)
            for module in focused:
                mass = (output.attention[module] * targets[module].unsqueeze(1)).sum(-1).mean(1)
                _add(sums, f"attention_on_target/{module}", mass)
    return {key: total / count for key, (total, count) in sorted(_pairs(sums).items())}


def _add(sums: dict[str, float], key: str, values: torch.Tensor) -> None:
    sums[key + "#sum"] = sums.get(key + "#sum", 0.0) + float(values.sum())
    sums[key + "#count"] = sums.get(key + "#count", 0.0) + values.numel()


def _pairs(sums: dict[str, float]) -> dict[str, tuple[float, float]]:
    keys = {key.rsplit("#", 1)[0] for key in sums}
    return {key: (sums[key + "#sum"], sums[key + "#count"]) for key in keys}
