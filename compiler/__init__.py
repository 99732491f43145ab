"""Lowering of checked hierarchies into plans, and the generic model that runs them.

`lower` and the plan types import no deep-learning framework, so the command line
stays fast; the model, losses and training loop load torch when first used.
"""

from __future__ import annotations

import importlib
from typing import Any

from compiler.lower import LoweringError, lower
from compiler.plan import MASK_MODES, MaskMode, Plan

# Names that need torch, and the module that defines each: imported on first use.
_LAZY = {
    "ModelConfig": "compiler.config",
    "LossConfig": "compiler.config",
    "TrainConfig": "compiler.config",
    "CurriculumStage": "compiler.config",
    "build_model": "compiler.model",
    "PlanModel": "compiler.model",
    "compute_losses": "compiler.losses",
    "Batch": "compiler.batch",
    "Demos": "compiler.batch",
    "make_batch": "compiler.batch",
    "Trainer": "compiler.training",
    "evaluate": "compiler.training",
    "fixed_set_batches": "compiler.training",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'compiler' has no attribute {name!r}")


__all__ = ["MASK_MODES", "LoweringError", "MaskMode", "Plan", "lower", *_LAZY]
