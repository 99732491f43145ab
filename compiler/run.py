"""A training run: hierarchy + data source (+ a parent checkpoint) -> trained checkpoints.

`start_model` builds the model of a hierarchy and, given a parent checkpoint,
initialises it through a reuse plan: frozen tensors get the parent's values and
`requires_grad=False` (so `Trainer` leaves them out of the optimiser), fine-tuned
ones get the parent's values, reinit and new ones keep their fresh initialisation.
`train_run` trains it on a `DataSource`, evaluates on held-out samples, and writes
`latest.ckpt`, `log.jsonl` and `run.json` into the run folder.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from automa_dsl.files import atomic_write_text
from automa_dsl.model import Hierarchy
from compiler.batch import make_batch
from compiler.checkpoint import (
    Checkpoint,
    CheckpointError,
    default_checkpoint,
    read_checkpoint,
    save_checkpoint,
)
from compiler.config import ModelConfig, TrainConfig
from compiler.lower import lower
from compiler.model import PlanModel, build_model
from compiler.plan import MaskMode
from compiler.reuse import ReusePlan, apply_reuse, plan_reuse
from compiler.run_log import RunLog
from compiler.sources import DataSource
from compiler.text import minilm_available
from compiler.training import History, Trainer, fixed_set_batches

StopRule = Callable[[int, dict[str, float]], bool]


@dataclass
class Started:
    """A model ready to train, and how it was initialised."""

    model: PlanModel
    reuse: ReusePlan | None = None
    parent: Checkpoint | None = None
    applied: dict[str, int] = field(default_factory=dict)


@dataclass(frozen=True)
class RunOptions:
    """How to train: mask mode, configs, a parent checkpoint, where to write."""

    mask_mode: MaskMode = "hard"
    model: ModelConfig | None = None  # None: the parent checkpoint's, else ModelConfig()
    train: TrainConfig = field(default_factory=TrainConfig)
    init_from: str | Path | None = None
    parent: Hierarchy | None = None  # if given, the parent checkpoint must hold it
    out: Path | None = None
    eval_every: int = 0  # 0: evaluate once, at the end
    save_every: int = 0  # 0: save once, at the end
    progress: bool = True


@dataclass
class RunResult:
    """What a run did."""

    model: PlanModel
    reuse: ReusePlan | None
    history: History
    evaluations: list[dict[str, float]]
    metrics: dict[str, float]
    steps: int
    seconds: float
    checkpoint: Path | None
    stopped_early: bool


def resolve_model_config(config: ModelConfig) -> ModelConfig:
    """The config with `text_encoder="auto"` made concrete, so a checkpoint rebuilds anywhere."""
    if config.text_encoder != "auto":
        return config
    return dataclasses.replace(config, text_encoder="minilm" if minilm_available() else "learned")


def start_model(
    hierarchy: Hierarchy,
    mask_mode: MaskMode = "hard",
    model_config: ModelConfig | None = None,
    init_from: str | Path | None = None,
    parent: Hierarchy | None = None,
) -> Started:
    """Build the model of `hierarchy`, initialised from a parent checkpoint if one is given."""
    if init_from is None:
        config = resolve_model_config(model_config or ModelConfig())
        return Started(build_model(lower(hierarchy, mask_mode), config))
    checkpoint = read_checkpoint(init_from)
    if parent is not None and parent.hash != checkpoint.meta.hierarchy.hash:
        record = checkpoint.meta.hierarchy
        raise CheckpointError(
            f"`{checkpoint.path}` holds `{record.name}` ({record.hash[:12]}), but the parent "
            f"given is `{parent.name}` ({parent.hash[:12]}); pass the parent it was trained for"
        )
    config = resolve_model_config(model_config or checkpoint.model_config)
    model = build_model(lower(hierarchy, mask_mode), config)
    child_shapes = {name: tuple(t.shape) for name, t in model.state_dict().items()}
    reuse = plan_reuse(hierarchy, checkpoint.hierarchy, child_shapes, checkpoint.shapes)
    applied = apply_reuse(model, reuse, checkpoint.tensors)
    return Started(model, reuse, checkpoint, applied)


def train_run(
    hierarchy: Hierarchy,
    source: DataSource,
    options: RunOptions,
    stop: StopRule | None = None,
) -> RunResult:
    """Train `hierarchy` on `source`; stop early when `stop(step, metrics)` says so."""
    started = start_model(
        hierarchy, options.mask_mode, options.model, options.init_from, options.parent
    )
    model = started.model
    config = options.train
    trainer = Trainer(model, config)
    training = source.training()
    held_out = source.held_out()
    info = source.info()
    batches = fixed_set_batches(model, training, config.batch_size, config.seed)
    make_batch(model.plan, training, [0])  # data that does not fit fails before anything is written
    out = options.out
    log: RunLog | None = None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        log = RunLog(out, 0)
    history = History()
    evaluations: list[dict[str, float]] = []
    metrics: dict[str, float] = {}
    stopped_early = False
    begin = time.perf_counter()
    bar = _progress(config.steps, hierarchy.name, options.progress)

    def save(step: int) -> Path | None:
        if out is None:
            return None
        path = default_checkpoint(out)
        save_checkpoint(
            path,
            model,
            training=config,
            dataset=info,
            step=step,
            metrics=metrics,
            reuse=started.reuse,
        )
        return path

    try:
        step = 0
        for step in range(1, config.steps + 1):
            scalars = trainer.step(batches(step - 1))
            history.steps.append(scalars)
            if log is not None:
                log.step(step, scalars)
            if bar is not None:
                bar.set_postfix(_postfix(scalars), refresh=False)
                bar.update(1)
            if options.eval_every and step % options.eval_every == 0:
                metrics = source.metrics(model, held_out)
                evaluations.append({"step": float(step), **metrics})
                if log is not None:
                    log.evaluation(step, metrics)
                if stop is not None and stop(step, metrics):
                    stopped_early = step < config.steps
                    break
            if options.save_every and step % options.save_every == 0:
                save(step)
        if not evaluations or evaluations[-1]["step"] != step:
            metrics = source.metrics(model, held_out)
            evaluations.append({"step": float(step), **metrics})
            if log is not None:
                log.evaluation(step, metrics)
        checkpoint = save(step)
    finally:
        if bar is not None:
            bar.close()
        if log is not None:
            log.close()
    history.seconds = time.perf_counter() - begin
    if out is not None:
        summary = _summary(hierarchy, options, started, info.model_dump(mode="json"))
        summary.update(steps=step, seconds=history.seconds, metrics=metrics)
        atomic_write_text(out / "run.json", json.dumps(summary, indent=2) + "\n")
    return RunResult(
        model=model,
        reuse=started.reuse,
        history=history,
        evaluations=evaluations,
        metrics=metrics,
        steps=step,
        seconds=history.seconds,
        checkpoint=checkpoint,
        stopped_early=stopped_early,
    )


def _progress(total: int, name: str, enabled: bool) -> Any:
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=name, unit="step", file=sys.stderr, dynamic_ncols=True)


def _postfix(scalars: dict[str, float]) -> dict[str, str]:
    """Loss terms for the progress bar: total, L_h, each L_sub head, the action."""
    shown = {"loss": scalars["total"], "L_h": scalars.get("hierarchy", 0.0)}
    for key, value in scalars.items():
        if key.startswith("subtask/"):
            shown[key.split("/", 1)[1]] = value
    shown["action"] = scalars.get("action", 0.0)
    return {key: f"{value:.3g}" for key, value in shown.items()}


def _summary(
    hierarchy: Hierarchy, options: RunOptions, started: Started, dataset: dict[str, Any]
) -> dict[str, Any]:
    return {
        "hierarchy": hierarchy.name,
        "hash": hierarchy.hash,
        "mask_mode": options.mask_mode,
        "model": started.model.config.to_dict(),
        "training": options.train.to_dict(),
        "dataset": dataset,
        "init_from": str(options.init_from) if options.init_from is not None else None,
        "reuse": started.reuse.counts() if started.reuse is not None else None,
        "applied": started.applied,
    }
