"""How far a trial got: the task's stages, scored from the simulator during a rollout.

A success rate says how many trials failed, not where. Every automa task moves one named
object (Lift's cube, Stack's top cube, Sort's object), so three stages apply to all of
them: the hand *reached* that object, the object was *lifted* off the table, and the task
*succeeded*. A trial that never reached the object failed in the approach (a localiser on
the wrong object, a hand that hovers); one that reached it but never lifted it missed the
grasp; one that lifted it and failed dropped or misplaced it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# The hand's grip site within this distance of the object's centre: it is at the object.
# A 5 cm cube's centre is 2.5 cm from its faces; Sort's objects are up to 10 cm long.
REACH_M = 0.04
# The object's centre this far above where it lay at the start: it is off the table.
LIFT_M = 0.03
STAGES = ("reached", "lifted", "success")


@dataclass
class StageTracker:
    """The stages one trial has reached so far, from the hand and the named object's poses."""

    start: np.ndarray  # the named object's centre (3,) when the trial began
    closest_m: float = float("inf")
    highest_lift_m: float = 0.0
    succeeded: bool = False

    def observe(self, hand: np.ndarray, target: np.ndarray, success: bool = False) -> None:
        """Take one step's hand grip site (3,), object centre (3,) and success check."""
        distance = float(np.linalg.norm(np.asarray(hand[:3]) - np.asarray(target[:3])))
        self.closest_m = min(self.closest_m, distance)
        self.highest_lift_m = max(self.highest_lift_m, float(target[2] - self.start[2]))
        self.succeeded = self.succeeded or success

    @property
    def stage(self) -> str:
        """The furthest stage reached: `none`, or one of ``STAGES``."""
        if self.succeeded:
            return "success"
        if self.highest_lift_m >= LIFT_M:
            return "lifted"
        if self.closest_m <= REACH_M:
            return "reached"
        return "none"


def stage_counts(stages: list[str | None]) -> dict[str, int]:
    """Trials that got at least as far as each stage (a success also reached and lifted).

    Trials logged without a stage (by an evaluation that did not score them) are left out;
    ``"scored"`` says how many were counted.
    """
    scored = [stage for stage in stages if stage is not None]
    counts = {"scored": len(scored)}
    for index, name in enumerate(STAGES):
        counts[name] = sum(stage in STAGES[index:] for stage in scored)
    return counts
