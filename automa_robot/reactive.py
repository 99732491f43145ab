"""An expert that reads what to do from the simulator state alone, for labelling any state.

The scripted experts (``automa_robot.experts``) are waypoint programs: they know where they
are in the task because they are the ones that got there. A policy's rollout drifts into
states no script passes through, and to label those (DAgger) the expert has to work out the
phase of the task from the state itself: is the object held, is the hand above it, has it
come down onto it, are the fingers shut on nothing. ``ReactiveSortExpert.act`` does that for
Sort, with the scripted expert's targets and motion primitives, so the two label the states
they share alike.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from automa_robot.experts import (
    CLOSED,
    OPEN,
    SAFE_Z,
    STALL_STEPS,
    Action,
    SortExpert,
    wrap_half,
)
from automa_robot.tasks import TaskEnv

DESCEND_M = 0.02  # the hand comes down (centring as it goes) once this near above the object
ALIGNED_YAW = 0.2  # and turned this near its grasp yaw (radians)
ALIGNED_M = 0.012  # it closes only this near centred over the object
FAR_M = 0.04  # farther than this beside the object, the hand goes back up to travel height
CLEAR_M = 0.04  # nearer than that, it corrects sideways no lower than this above the top
STALL_M = 0.0015  # coming down less than this over STALL_STEPS steps, the hand rests on something
AT_TOP_M = 0.01  # and it counts as resting on the object only this near the object's top or lower
GRIP_TOL_M = 0.007  # at the grip height within this, the hand closes (the script's tolerance)
LATCH_M = 0.015  # once told to close, the hand keeps closing unless moved this far away
FINGERS_SHUT_M = 0.012  # a finger opening below this holds nothing
FINGERS_OPEN_M = 0.074  # and one above this is open (about 0.078-0.080 wide open)
SETTLE_STEPS = 8  # steps the fingers keep squeezing before the hand lifts what they hold
LIFTED_M = 0.02  # the object counts as lifted once this above where it was grasped
ABOVE_GOAL_M = 0.015  # a carried object is lowered once the hand is this near above the goal
DROP_TOL_M = 0.012  # and let go once this near the drop point
TIPPED = np.cos(np.radians(30.0))  # an object leaning more than this lies outside the task
FALLING_M_S = 0.1  # an unheld object moving faster than this is still coming to rest


class ReactiveSortExpert(SortExpert):
    """Sort's expert as a function of the state: ``act()`` is the action for the state now.

    It keeps only what the state cannot show at one instant: how the hand has been coming
    down, where it was told to close, how long the fingers have been closed on the object,
    and where the object was when they closed on it.
    """

    def __init__(self, task_env: TaskEnv) -> None:
        # From a policy's state, a turn the grasp does not need is one no camera can explain.
        super().__init__(task_env, grasp_turn="needed")
        self.squeezed = 0
        self.grasped_at_z: float | None = None
        self.descent: list[float] = []  # distances to the grip point while coming down
        # The yaw the hand comes down and closes at, fixed as the descent begins, as the script
        # fixes it for each attempt: touched, the object turns, and a grasp yaw that followed
        # it would have the closing hand twist.
        self.descent_yaw: float | None = None
        # Where the hand was when the expert first said close: closing and squeezing hold
        # that point, as the script holds the pose it closed at.
        self.close_at: np.ndarray | None = None
        self.imitate = True

    # -- state ----------------------------------------------------------------------------
    def opening(self) -> float:
        """The finger opening in metres (about 0.08 open, under 0.01 shut on nothing)."""
        return float(np.abs(self.task_env.last_obs["robot0_gripper_qpos"]).sum())

    def touching(self) -> bool:
        """Any part of the gripper touches the object."""
        return bool(self.env.check_contact(self.gripper, self.obj))

    def upright(self) -> bool:
        """The object stands as the task lays it out (a fallen carton has no grasp here)."""
        rotation = np.array(self.env.sim.data.geom_xmat[self.geom_id]).reshape(3, 3)
        return bool(abs(rotation[2, 2]) >= TIPPED or self.grasping(self.obj))

    def object_speed(self) -> float:
        """Linear speed of the object in m/s."""
        body = self.env.obj_body_id[self.obj.name]
        return float(np.linalg.norm(self.env.sim.data.cvel[body][3:]))

    def turn_target(self) -> float:
        """The grasp yaw nearest the hand's yaw now.

        A two-finger grasp repeats every half turn, a square carton's every quarter, and a
        round can's at any yaw. The script takes the one nearest home, which on its own path
        is also the nearest to the hand; from a policy's state, the nearest asks for no
        more turn than the grasp needs.
        """
        return self.grasp_yaw(near=self._current_yaw())

    # -- the policy -----------------------------------------------------------------------
    def act(self) -> Action:
        """The expert's action for the current state; sets ``imitate`` to whether to learn it."""
        held = self.grasping(self.obj)
        self.imitate = self.upright() and (held or self.object_speed() < FALLING_M_S)
        if held:
            return self._holding()
        self.squeezed = 0
        self.grasped_at_z = None
        if self.env.in_compartment(self.target, self.target):
            # Dropped in place: the task is done once the open hand is clear of it.
            self.grip = OPEN
            self.close_at = None
            goal = self.within_reach(self.env.target_bin_pos())
            return self.action_towards(np.array([goal[0], goal[1], SAFE_Z]), self._current_yaw())
        return self._reaching()

    def _holding(self) -> Action:
        pos = self.env.object_pos(self.target)
        if self.grasped_at_z is None:
            self.grasped_at_z = float(pos[2])
        self.squeezed += 1
        self.descent.clear()
        self.descent_yaw = None
        yaw = self._current_yaw()
        hand = self.eef_pos()
        lifted = pos[2] > self.grasped_at_z + LIFTED_M
        self.grip = CLOSED
        if self.squeezed < SETTLE_STEPS and not lifted:
            return self.action_towards(self.close_at if self.close_at is not None else hand, yaw)
        self.close_at = None
        goal = self.within_reach(self.env.target_bin_pos())
        offset = float(np.linalg.norm(goal[:2] - hand[:2]))
        if offset > ABOVE_GOAL_M:
            if hand[2] < SAFE_Z - 0.02 and offset > FAR_M:
                # Rise first: carried low, the object would sweep the others over.
                return self.action_towards(np.array([hand[0], hand[1], SAFE_Z]), yaw)
            return self.action_towards(np.array([goal[0], goal[1], SAFE_Z]), yaw)
        drop_z = self.drop_height(goal, hand[2] - pos[2])
        drop = np.array([goal[0], goal[1], drop_z])
        if np.linalg.norm(drop - hand) < DROP_TOL_M or hand[2] < drop_z:
            self.grip = OPEN
            return self.action_towards(hand, yaw)
        return self.action_towards(drop, yaw)

    def _reaching(self) -> Action:
        pos = self.env.object_pos(self.target)
        hand = self.eef_pos()
        yaw = self.descent_yaw if self.descent_yaw is not None else self.turn_target()
        top = pos[2] + self.extents[2]
        grip_z = self.grip_height(pos)
        self.grip = OPEN
        opening = self.opening()
        if opening < FINGERS_SHUT_M:
            # Shut on nothing: open where it is before moving, as after a missed grasp; the
            # next attempt aims afresh.
            self.close_at = None
            self.descent_yaw = None
            return self.action_towards(hand, yaw)
        offset = float(np.linalg.norm(pos[:2] - hand[:2]))
        if self.close_at is not None and np.linalg.norm(hand - self.close_at) < LATCH_M:
            # A close takes some steps to show in the fingers; the decision stands meanwhile.
            self.grip = CLOSED
            return self.action_towards(self.close_at, yaw)
        if opening < FINGERS_OPEN_M and offset < DESCEND_M and self.touching():
            # Closing on the object, not yet gripping it: keep closing, keep still.
            self.grip = CLOSED
            return self.action_towards(self.close_at if self.close_at is not None else hand, yaw)
        turned = abs(wrap_half(self._current_yaw() - yaw)) < ALIGNED_YAW
        if offset > DESCEND_M or not turned:
            self.descent.clear()
            self.descent_yaw = None
            self.close_at = None
            if offset > FAR_M:
                return self.action_towards(np.array([pos[0], pos[1], SAFE_Z]), yaw)
            height = min(SAFE_Z, max(hand[2], top + CLEAR_M))
            return self.action_towards(np.array([pos[0], pos[1], height]), yaw)
        self.descent_yaw = yaw
        bottom = np.array([pos[0], pos[1], grip_z])
        distance = float(np.linalg.norm(bottom - hand))
        self.descent.append(distance)
        stalled = (
            len(self.descent) > STALL_STEPS
            and self.descent[-1 - STALL_STEPS] - distance < STALL_M
            and hand[2] < top + AT_TOP_M
        )
        if (stalled or distance < GRIP_TOL_M) and offset < ALIGNED_M:
            # Down on the object (or at the grip height): close where the hand is, as the
            # scripted expert closes where its descent stops.
            self.grip = CLOSED
            if self.close_at is None:
                self.close_at = hand
            return self.action_towards(self.close_at, yaw)
        self.close_at = None
        return self.action_towards(bottom, yaw)

    def plan(self) -> Iterator[Action]:
        """Act on the state every step until the object is in its bin."""
        while not self.task_env.success():
            yield self.act()
