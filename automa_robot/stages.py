"""How far a trial got: the task's stages, scored from the simulator during a rollout.

A success rate says how many trials failed, not where. Every automa task moves one named
object (Lift's cube, Stack's top cube, Sort's object), so these stages apply to all of
them: the hand *reached* that object, the object was *lifted* off the table, it was
*carried* over its goal (Stack's bottom cube, Sort's bin compartment), and the task
*succeeded*. A trial that never reached the object failed in the approach (a localiser on
the wrong object, a hand that hovers); one that reached it but never lifted it missed the
grasp; one that lifted it but never carried it over its goal went the wrong way or dropped
it on the way; one that carried it there failed to set it down. Lift has no goal: being
lifted is its success, so it has no `carried` stage.

Beside the stages, a trial records how far the named object tilted from the way it stood
at the start while it was still down (not lifted): a hand that knocks a tall object over
leaves it in a pose no demo grasps, which is a failure of its own kind.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# The hand's grip site within this distance of the object's box: it is at the object. On
# Lift's 4 cm cube that is 4 cm from the centre, the rule the cube tasks were scored by
# before the box was measured; a grip site between the fingers of a grasp is inside the box.
REACH_M = 0.02
# The object's centre this far above where it lay at the start: it is off the table.
LIFT_M = 0.03
# A lifted object's centre this near its goal's, seen from above: it is over the goal. A
# stacked cube must be centred within the 2.5 cm half size of the one below it.
OVER_GOAL_M = 0.04
STAGES = ("reached", "lifted", "carried", "success")
# An object down and tilted further than this from its start has been knocked over.
TIPPED_DEG = 45.0


@dataclass(frozen=True)
class Box:
    """An object's collision box in the world: centre (3,), rotation (3, 3), half sizes (3,)."""

    centre: np.ndarray
    rotation: np.ndarray  # columns are the box's axes in world coordinates
    half_extents: np.ndarray

    @classmethod
    def point(cls, centre: np.ndarray) -> Box:
        """A box of no size at ``centre``: its gap is the distance to the centre."""
        return cls(np.asarray(centre, dtype=np.float64), np.eye(3), np.zeros(3))

    def gap(self, point: np.ndarray) -> float:
        """Distance from ``point`` (3,) to the box's surface; 0 inside it."""
        local = self.rotation.T @ (np.asarray(point[:3], dtype=np.float64) - self.centre)
        outside = np.maximum(np.abs(local) - self.half_extents, 0.0)
        return float(np.linalg.norm(outside))


@dataclass
class StageTracker:
    """The stages one trial has reached so far, from the hand and the named object's poses."""

    start: np.ndarray  # the named object's centre (3,) when the trial began
    has_goal: bool = True  # False for Lift, where being lifted is the task
    closest_m: float = float("inf")  # to the object's centre
    nearest_gap_m: float = float("inf")  # to the object's box: what `reached` is scored on
    highest_lift_m: float = 0.0
    nearest_goal_m: float = float("inf")  # while lifted, seen from above
    succeeded: bool = False
    # The object's rotation (3, 3) at the start; without it no tilt is measured.
    start_rotation: np.ndarray | None = None
    down_tilt_deg: float = 0.0  # the most it tilted from its start while not lifted

    def observe(
        self,
        hand: np.ndarray,
        target: Box,
        goal: np.ndarray | None = None,
        success: bool = False,
    ) -> None:
        """Take one step's hand grip site (3,), object box, goal (3,) and success."""
        centre = np.asarray(target.centre, dtype=np.float64)
        distance = float(np.linalg.norm(np.asarray(hand[:3]) - centre))
        self.closest_m = min(self.closest_m, distance)
        self.nearest_gap_m = min(self.nearest_gap_m, target.gap(hand))
        lift = float(centre[2] - self.start[2])
        self.highest_lift_m = max(self.highest_lift_m, lift)
        if self.start_rotation is not None and lift < LIFT_M:
            self.down_tilt_deg = max(self.down_tilt_deg, tilt_deg(self.start_rotation, target))
        if goal is not None and lift >= LIFT_M:
            offset = float(np.linalg.norm(centre[:2] - np.asarray(goal[:2], dtype=np.float64)))
            self.nearest_goal_m = min(self.nearest_goal_m, offset)
        self.succeeded = self.succeeded or success

    @property
    def stage(self) -> str:
        """The furthest stage reached: `none`, or one of ``STAGES``."""
        if self.succeeded:
            return "success"
        if self.has_goal and self.nearest_goal_m <= OVER_GOAL_M:
            return "carried"
        if self.highest_lift_m >= LIFT_M:
            return "lifted"
        if self.nearest_gap_m <= REACH_M:
            return "reached"
        return "none"


def tilt_deg(start_rotation: np.ndarray, now: Box) -> float:
    """How far (degrees) the box's axis that pointed up at the start is from up now."""
    was_up = np.asarray(start_rotation, dtype=np.float64).T @ np.array([0.0, 0.0, 1.0])
    up_now = np.asarray(now.rotation, dtype=np.float64) @ was_up
    return float(np.degrees(np.arccos(np.clip(up_now[2], -1.0, 1.0))))


def tipped_count(tilts: list[float | None]) -> int | None:
    """Trials whose object was knocked over; None when no trial measured its tilt."""
    measured = [tilt for tilt in tilts if tilt is not None]
    return sum(tilt > TIPPED_DEG for tilt in measured) if measured else None


def stage_counts(stages: list[str | None], has_goal: bool = True) -> dict[str, int]:
    """Trials that got at least as far as each stage (a success also reached and lifted).

    Trials logged without a stage (by an evaluation that did not score them) are left out;
    ``"scored"`` says how many were counted. Without a goal there is no `carried` count.
    """
    scored = [stage for stage in stages if stage is not None]
    counts = {"scored": len(scored)}
    for index, name in enumerate(STAGES):
        if name == "carried" and not has_goal:
            continue
        counts[name] = sum(stage in STAGES[index:] for stage in scored)
    return counts
