"""Shared helpers for the reuse tests: tiny models, so that every test trains in seconds."""

from __future__ import annotations

from pathlib import Path

from automa_dsl import Hierarchy, load
from compiler import lower
from compiler.config import ModelConfig
from compiler.reuse import ReusePlan, parameter_shapes, plan_reuse

ROOT = Path(__file__).resolve().parents[2]
LIBRARY = ROOT / "hierarchies"
# Small and fast; the learned text encoder needs no language model.
TINY = ModelConfig(width=16, heads=2, text_encoder="learned", image_channels=4, text_buckets=64)


def library(name: str) -> Hierarchy:
    """A hierarchy of the library by name."""
    return load(LIBRARY / f"{name}.hier")


def plan_between(child: Hierarchy, parent: Hierarchy, config: ModelConfig = TINY) -> ReusePlan:
    """The reuse plan from the shapes of both models under `config`."""
    return plan_reuse(
        child,
        parent,
        parameter_shapes(lower(child), config),
        parameter_shapes(lower(parent), config),
    )


def table(plan: ReusePlan) -> list[tuple[str, str, str, str | None, str | None]]:
    """(kind, name, mode, source, rule) per row."""
    return [(r.kind, r.name, r.mode, r.source, r.rule) for r in plan.rows]
