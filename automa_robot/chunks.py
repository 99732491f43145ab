"""Action chunks (`action(N, horizon=H)`): training targets and their merge at run time.

A module of type `action(N, horizon=H)` predicts the next H actions at once. Training
cuts each demo's actions into overlapping chunks (`action_chunks`); a rollout asks for
a chunk every step and acts on the weighted mean of every chunk that covers the
current step (`ChunkEnsemble`, the temporal ensembling of ACT, Zhao et al. 2023). The
overlap is what smooths the hesitation a one-step policy shows where the expert's
phases meet (hovering above a waypoint, say).
"""

from __future__ import annotations

from collections import deque

import numpy as np

# ACT's weights: w_i = exp(-DECAY * i), i = 0 for the oldest chunk still covering the step.
# A positive decay trusts the oldest chunk most, a negative one the newest; near 0 all alike.
DECAY = 0.01


def action_chunks(actions: np.ndarray, horizon: int) -> np.ndarray:
    """(T, N) actions -> themselves if horizon is 1, else (T, H, N): steps t .. t+H-1.

    Past a demo's end a chunk repeats the last action, the command the expert gave
    when the task was done.
    """
    if horizon <= 1:
        return actions
    steps = np.minimum(np.arange(len(actions))[:, None] + np.arange(horizon), len(actions) - 1)
    return actions[steps]


class ChunkEnsemble:
    """The action for each step from the chunks predicted at this and earlier steps."""

    def __init__(self, horizon: int, decay: float = DECAY) -> None:
        if horizon < 1:
            raise ValueError(f"an action horizon must be at least 1, got {horizon}")
        self.horizon = horizon
        self.decay = decay
        self._chunks: deque[np.ndarray] = deque(maxlen=horizon)

    def reset(self) -> None:
        """Forget every chunk: a new episode starts."""
        self._chunks.clear()

    def step(self, chunk: np.ndarray) -> np.ndarray:
        """Add this step's (H, N) chunk; the (N,) action to take now."""
        chunk = np.asarray(chunk, dtype=np.float64)
        if chunk.shape[0] != self.horizon:
            raise ValueError(f"expected a chunk of {self.horizon} steps, got {chunk.shape[0]}")
        self._chunks.append(chunk)
        # The chunk made k steps ago (k = len - 1 - position) covers now with its row k.
        count = len(self._chunks)
        rows = np.stack([c[count - 1 - position] for position, c in enumerate(self._chunks)])
        exponents = -self.decay * np.arange(count)
        # Shifted by their largest so that a steep decay (either sign) cannot overflow.
        weights = np.exp(exponents - exponents.max())
        return (weights[:, None] * rows).sum(0) / weights.sum()
