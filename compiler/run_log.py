"""A training run's log: JSON lines always, TensorBoard event files when it is installed.

Every `automa train` run writes one, whatever its data source.

`log.jsonl` is the record (one line per step, plus `{"step", "eval"}` lines); a resumed
run cuts it back to the step it resumes from, so it reads as one uninterrupted run.
TensorBoard (`pip install tensorboard`) gets the same scalars under `tensorboard/`,
purged past the resume step the same way; without it the run logs JSON lines only.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from automa_dsl.files import atomic_write_text

TENSORBOARD_DIR = "tensorboard"


def tensorboard_writer(out: Path, start: int) -> Any | None:
    """A SummaryWriter under `out/tensorboard` (events past `start` dropped), or None."""
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:  # tensorboard is optional
        return None
    return SummaryWriter(str(out / TENSORBOARD_DIR), purge_step=start + 1 if start else None)


class RunLog:
    """Where a run's scalars go: `log.jsonl`, and TensorBoard if it is installed."""

    def __init__(self, out: Path, start: int) -> None:
        path = out / "log.jsonl"
        kept: list[str] = []
        if start and path.exists():
            for line in path.read_text(encoding="utf-8").splitlines():
                try:
                    if int(json.loads(line)["step"]) <= start:
                        kept.append(line)
                except (ValueError, KeyError, TypeError):
                    break  # a line cut short by the kill
        atomic_write_text(path, "".join(line + "\n" for line in kept))
        self._lines = path.open("a", encoding="utf-8")
        self.tensorboard = tensorboard_writer(out, start)

    def step(self, step: int, scalars: dict[str, float]) -> None:
        """One training step's loss terms and learning rate."""
        self._lines.write(json.dumps({"step": step, **scalars}) + "\n")
        if self.tensorboard is not None:
            for name, value in scalars.items():
                self.tensorboard.add_scalar(f"train/{name}", value, step)

    def evaluation(self, step: int, metrics: dict[str, float]) -> None:
        """The validation metrics at `step`."""
        self._lines.write(json.dumps({"step": step, "eval": metrics}) + "\n")
        if self.tensorboard is not None:
            for name, value in metrics.items():
                self.tensorboard.add_scalar(f"val/{name}", value, step)
        self.flush()

    def flush(self) -> None:
        """Make everything written so far durable."""
        self._lines.flush()
        if self.tensorboard is not None:
            self.tensorboard.flush()

    def close(self) -> None:
        """Flush and close."""
        self._lines.close()
        if self.tensorboard is not None:
            self.tensorboard.close()
