"""Scripted waypoint experts on the OSC pose controller, one per task family."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from automa_robot.tasks import SORT_OBJECTS, TaskEnv

OPEN, CLOSED = -1.0, 1.0
POS_SCALE = 0.05  # metres per unit of OSC delta action
ROT_SCALE = 0.5  # radians per unit
Action = np.ndarray


def gripper_down(yaw: float) -> np.ndarray:
    """Rotation of the eef site pointing straight down with its closing (x) axis at ``yaw``."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])


def body_rotation(quat_wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrix of a MuJoCo (w, x, y, z) quaternion."""
    w, x, y, z = quat_wxyz
    return Rotation.from_quat([x, y, z, w]).as_matrix()


def wrap_quarter(angle: float) -> float:
    """``angle`` wrapped into [-pi/4, pi/4): a square's grasp yaws repeat every quarter turn."""
    return (angle + np.pi / 4) % (np.pi / 2) - np.pi / 4


def wrap_half(angle: float) -> float:
    """``angle`` wrapped into [-pi/2, pi/2): a two-finger grasp repeats every half turn."""
    return wrap_period(angle, np.pi)


def wrap_period(angle: float, period: float) -> float:
    """``angle`` wrapped into [-period/2, period/2): the turn to the nearest equivalent yaw."""
    return (angle + period / 2) % period - period / 2


# A move with a stall check ends when the hand has come less than its ``stall_m`` nearer the
# target over this many steps.
STALL_STEPS = 3
TURN_TOL = np.radians(2.0)  # a turn in place ends this near its yaw


class WaypointExpert:
    """Servo the eef site through waypoints; subclasses script the task as a generator."""

    max_speed = 0.6  # cap per axis, in action units; faster knocks objects over

    def __init__(self, task_env: TaskEnv) -> None:
        self.task_env = task_env
        self.env = task_env.env
        robot = self.env.robots[0]
        self.site_id = robot.eef_site_id[robot.arms[0]]
        self.gripper = robot.gripper[robot.arms[0]]
        self.n_action = self.env.action_spec[0].shape[0]
        self.grip = OPEN
        self.home_yaw = self._current_yaw()
        # False while the script makes a deliberate mistake: a policy should learn the way
        # back from it, not the mistake.
        self.imitate = True

    # -- state -------------------------------------------------------------------------------
    def eef_pos(self) -> np.ndarray:
        """World position of the eef site."""
        return np.array(self.env.sim.data.site_xpos[self.site_id])

    def eef_rot(self) -> np.ndarray:
        """World rotation matrix of the eef site."""
        return np.array(self.env.sim.data.site_xmat[self.site_id]).reshape(3, 3)

    def _current_yaw(self) -> float:
        closing = self.eef_rot()[:, 0]
        return float(np.arctan2(closing[1], closing[0]))

    def grasping(self, obj: object) -> bool:
        """Both finger pads touch ``obj`` (a robosuite MujocoObject)."""
        return bool(self.env._check_grasp(gripper=self.gripper, object_geoms=obj))

    # -- motion primitives -------------------------------------------------------------------
    def action_towards(self, target: np.ndarray, yaw: float, gain: float = 1.0) -> Action:
        """One OSC delta action moving the site towards ``target`` at grasp ``yaw``."""
        action = np.zeros(self.n_action)
        delta = (target - self.eef_pos()) / POS_SCALE * gain
        action[:3] = np.clip(delta, -self.max_speed, self.max_speed)
        error = gripper_down(yaw) @ self.eef_rot().T
        axis_angle = Rotation.from_matrix(error).as_rotvec()
        action[3:6] = np.clip(axis_angle / ROT_SCALE, -0.5, 0.5)
        action[-1] = self.grip
        return action

    def move(
        self,
        target: np.ndarray,
        yaw: float,
        tol: float = 0.01,
        max_steps: int = 80,
        stall_m: float | None = None,
    ) -> Iterator[Action]:
        """Servo until within ``tol`` metres of ``target`` (or ``max_steps`` pass).

        With ``stall_m`` it also stops once the hand has come less than that nearer the
        target over the last ``STALL_STEPS`` steps: it rests against something short of it.
        """
        distances: list[float] = []
        for _ in range(max_steps):
            distance = float(np.linalg.norm(target - self.eef_pos()))
            if distance < tol:
                return
            distances.append(distance)
            if stall_m is not None and len(distances) > STALL_STEPS:
                if distances[-1 - STALL_STEPS] - distance < stall_m:
                    return
            yield self.action_towards(target, yaw)

    def hold(self, target: np.ndarray, yaw: float, grip: float, steps: int) -> Iterator[Action]:
        """Keep the pose while the gripper opens or closes for ``steps`` steps."""
        self.grip = grip
        for _ in range(steps):
            yield self.action_towards(target, yaw)

    def turn(
        self, at: np.ndarray, yaw: float, tol: float = TURN_TOL, max_steps: int = 40
    ) -> Iterator[Action]:
        """Turn the hand in place at ``at`` until within ``tol`` radians of ``yaw``."""
        for _ in range(max_steps):
            if abs(wrap_period(yaw - self._current_yaw(), 2 * np.pi)) < tol:
                return
            yield self.action_towards(at, yaw)

    def miss_grasp(
        self,
        beside: np.ndarray,
        low_z: float,
        high_z: float,
        yaw: float,
        close_steps: int,
        open_low: bool = False,
    ) -> Iterator[Action]:
        """Go down at ``beside`` (x, y), close on nothing and rise: a cloned policy's miss.

        The hand goes down only to ``low_z``, above the object's top, so whichever side it
        misses on it closes on air rather than knocking the object over. Only the opening of
        the empty hand that follows is learnt: it is the first step of the recovery. With
        ``open_low`` the hand opens where it closed and does not rise first.
        """
        self.imitate = False
        self.grip = OPEN
        yield from self.move(np.array([beside[0], beside[1], high_z]), yaw, tol=0.015)
        yield from self.move(np.array([beside[0], beside[1], low_z]), yaw, tol=0.007, max_steps=60)
        yield from self.hold(self.eef_pos(), yaw, CLOSED, close_steps)
        if open_low:
            # A closed hand opening at the travel height is what a policy carrying an
            # object imitates when it lets go mid-carry; opening low never shows it.
            self.imitate = True
            yield from self.hold(self.eef_pos(), yaw, OPEN, 8)
            return
        up = self.eef_pos()
        up[2] = high_z
        yield from self.move(up, yaw, tol=0.02, max_steps=60)
        self.imitate = True
        yield from self.hold(self.eef_pos(), yaw, OPEN, 8)

    def plan(self) -> Iterator[Action]:
        """The whole episode as a stream of actions; ends when the script is done."""
        raise NotImplementedError

    def actions(self) -> Iterator[Action]:
        """Actions for the episode; the runner stops early on the step limit."""
        yield from self.plan()


class CubeExpert(WaypointExpert):
    """Lift: grasp cube 0 and raise it. Stack: then carry it above cube 1 and let go."""

    hover = 0.08
    carry_height = 0.12
    attempts = 3

    def __init__(self, task_env: TaskEnv, miss: np.ndarray | None = None) -> None:
        super().__init__(task_env)
        # The (x, y) offset in metres of a deliberate first miss: Lift's grasp goes down that
        # far beside the cube, Stack's placement lets go that far beside the bottom one.
        lifting = self.env.success_mode == "lift"
        self.misgrasp = miss if lifting else None
        self.misplace = None if lifting else miss

    def cube_yaw(self, index: int) -> float:
        """The grasp yaw for cube ``index`` nearest the hand's home yaw."""
        quat = self.env.sim.data.body_xquat[self.env.cube_body_ids[index]]
        cube_x = body_rotation(quat)[:, 0]
        cube_yaw = np.arctan2(cube_x[1], cube_x[0])
        return self.home_yaw + wrap_quarter(cube_yaw - self.home_yaw)

    def pick(self, index: int) -> Iterator[Action]:
        """Grasp cube ``index`` and lift it clear, retrying a missed grasp."""
        cube = self.env.cubes[index]
        for _ in range(self.attempts):
            pos = self.env.cube_pos(index)
            yaw = self.cube_yaw(index)
            self.grip = OPEN
            above = pos + [0, 0, self.hover]
            yield from self.move(above, yaw, tol=0.01)
            yield from self.move(pos + [0, 0, -0.005], yaw, tol=0.006, max_steps=50)
            yield from self.hold(pos + [0, 0, -0.005], yaw, CLOSED, 10)
            lift_to = self.eef_pos() + [0, 0, self.carry_height - 0.02]
            yield from self.move(lift_to, yaw, tol=0.02, max_steps=40)
            if self.grasping(cube) and self.env.cube_pos(index)[2] > pos[2] + 0.03:
                return
            # A dropped or missed cube: open, back off upwards, and aim again.
            yield from self.hold(self.eef_pos() + [0, 0, 0.03], yaw, OPEN, 8)

    def plan(self) -> Iterator[Action]:
        if self.misgrasp is not None:
            pos = self.env.cube_pos(0)
            top = pos[2] + self.env.half_sizes[0]
            beside = pos[:2] + self.misgrasp
            yield from self.miss_grasp(
                beside, top + 0.02, pos[2] + self.hover, self.cube_yaw(0), 10
            )
        yield from self.pick(0)
        if self.env.success_mode == "lift":
            yield from self.hold(self.eef_pos(), self._current_yaw(), CLOSED, 5)
            return
        yaw = self._current_yaw()
        for attempt in range(self.attempts):
            base = self.env.cube_pos(1)
            if attempt == 0 and self.misplace is not None:
                # Aim beside the bottom cube, let go there, then recover as from a real miss.
                self.imitate = False
                base = base + [self.misplace[0], self.misplace[1], 0.0]
            half = self.env.half_sizes[0] + self.env.half_sizes[1]
            yield from self.move(base + [0, 0, half + 0.06], yaw, tol=0.008)
            yield from self.move(base + [0, 0, half + 0.008], yaw, tol=0.004, max_steps=40)
            place = self.eef_pos()
            yield from self.hold(place, yaw, OPEN, 8)
            yield from self.move(place + [0, 0, 0.06], yaw, tol=0.02, max_steps=30)
            self.imitate = True
            if self.task_env.success():
                return
            if not self.grasping(self.env.cubes[0]):
                yield from self.pick(0)
                yaw = self._current_yaw()


SAFE_Z = 1.06  # travel height: above the tallest object standing in a bin
REACH = 0.80  # a goal farther than this from the base is pulled in
# How Sort's expert picks the yaw it grasps at. "mesh": across the collision mesh's narrow
# horizontal side, as every Sort dataset before the setting was collected; for the can, the
# milk carton and the bread that axis is one no camera can see. "needed": only as far as the
# grasp needs, by each object's symmetry (GRASP_SYMMETRY).
GRASP_TURNS = ("mesh", "needed")
# The turn after which each object grasps the same: the can is round, the milk carton square,
# and the bread's two sides (4.0 and 4.8 cm) both fit the open hand; only the cereal box
# (3 by 10 cm) must be taken across its narrow side.
GRASP_SYMMETRY = {"can": 0.0, "milk": np.pi / 2, "bread": np.pi / 2, "cereal": np.pi}
# A turn smaller than this is left whole by a deliberately short turn: too little to show a
# way back from.
MIN_SHORT_TURN = np.radians(20.0)


# Half the open hand's span between its finger pads: a finger comes down on an object's top
# when the hand's centre is farther than this, less the object's half width, from the
# object's centre along the closing axis (and not so far that the finger passes the top).
FINGER_REACH_M = 0.04


@dataclass(frozen=True)
class TopLanding:
    """A deliberate first descent that lands one finger on the object's top."""

    side: float  # +1 or -1: which way along the closing axis the hand is off the centre
    overshoot_m: float  # how far inside the object's edge the finger comes down
    turn_error: float  # radians off the grasp yaw, for an object the grasp must turn for


@dataclass(frozen=True)
class GraspJitter:
    """A deliberately imprecise grasp that still holds: off the object's centre, turned off."""

    offset: tuple[float, float]  # (x, y) metres from the object's centre where the hand closes
    turn_error: float  # radians off the grasp yaw


class SortExpert(WaypointExpert):
    """Pick the named object top-down across its narrow side, carry it high, drop it in place."""

    attempts = 3

    def __init__(
        self,
        task_env: TaskEnv,
        misgrasp: np.ndarray | None = None,
        grasp_turn: str = "mesh",
        short_turn: float | None = None,
        turn_first: bool = False,
        top_landing: TopLanding | None = None,
        open_low: bool = False,
        jitter: GraspJitter | None = None,
    ) -> None:
        super().__init__(task_env)
        if grasp_turn not in GRASP_TURNS:
            choices = ", ".join(GRASP_TURNS)
            raise ValueError(f"grasp turn must be one of {choices}, got {grasp_turn!r}")
        if short_turn is not None and not 0.0 <= short_turn < 1.0:
            raise ValueError(f"a short turn is a share of the turn in [0, 1), got {short_turn}")
        if turn_first and short_turn is not None:
            raise ValueError("a turn made first, in place, cannot also fall short on the approach")
        # The (x, y) offset in metres beside the object of a deliberately missed first grasp.
        self.misgrasp = misgrasp
        self.grasp_turn = grasp_turn
        # The share of its turn the hand makes on a deliberately short first approach.
        self.short_turn = short_turn
        # Turn to the grasp yaw in place before moving over the object, while the camera
        # sees the object whole; otherwise the hand turns while it moves off, and a policy
        # that turns too little there moves on with its turn unfinished.
        self.turn_first = turn_first
        self.top_landing = top_landing
        # Open the empty hand of the deliberate miss where it closed, not at travel height.
        self.open_low = open_low
        # Close the first grasp off the centre and turned off, as cloned policies grip.
        self.jitter = jitter
        self.target = self.env.target_index
        self.name = SORT_OBJECTS[self.target]
        self.obj = self.env.objects[self.target]
        self.base = np.array(self.env.robots[0].base_pos)
        model = self.env.sim.model
        self.geom_id = model.geom_name2id(self.obj.contact_geoms[0])
        # Half extents of the collision mesh's box, in the geom's own frame.
        self.extents = np.array(model.geom_aabb[self.geom_id][3:])

    def grasp_yaw(self, near: float | None = None) -> float:
        """The yaw to close at across the object's narrow side, the one nearest ``near``
        (default: home), by the expert's grasp-turn rule."""
        reference = self.home_yaw if near is None else near
        period = self.grasp_period()
        if period == 0.0:
            return reference
        # The mesh geoms are rotated inside their bodies, so read the geom's own frame.
        rot = np.array(self.env.sim.data.geom_xmat[self.geom_id]).reshape(3, 3)
        ex, ey, _ = self.extents
        narrow_axis = rot[:, 0] if ex <= ey else rot[:, 1]
        yaw = np.arctan2(narrow_axis[1], narrow_axis[0])
        return reference + wrap_period(yaw - reference, period)

    def grasp_period(self) -> float:
        """The turn after which the object grasps the same, by the expert's grasp-turn rule."""
        return np.pi if self.grasp_turn == "mesh" else GRASP_SYMMETRY.get(self.name, np.pi)

    def short_yaw(self) -> float | None:
        """The yaw of a deliberately short first turn, or None when there is none to make."""
        if self.short_turn is None:
            return None
        turn = self.grasp_yaw() - self.home_yaw
        if abs(turn) < MIN_SHORT_TURN:
            return None
        return self.home_yaw + self.short_turn * turn

    def grip_height(self, pos: np.ndarray) -> float:
        """Where the hand closes on the object standing at ``pos``: tall ones below their top,
        so they do not pivot out of the fingers."""
        return float(pos[2] + min(0.0, self.extents[2] - 0.04) * 0.5)

    def drop_height(self, goal: np.ndarray, hanging: float) -> float:
        """The hand's height to let go over ``goal`` with the object ``hanging`` below it."""
        return float(max(goal[2] + self.extents[2] + hanging + 0.03, goal[2] + 0.1))

    def within_reach(self, goal: np.ndarray) -> np.ndarray:
        """``goal`` pulled horizontally towards the base until within REACH."""
        offset = goal[:2] - self.base[:2]
        distance = np.linalg.norm(offset)
        if distance <= REACH:
            return goal
        pulled = goal.copy()
        pulled[:2] = self.base[:2] + offset * REACH / distance
        return pulled

    def land_on_top(self, landing: TopLanding) -> Iterator[Action]:
        """Come down off the centre, one finger onto the object's top, and rise from there.

        A cloned policy that reads the hand as above the object when it is a few centimetres
        beside it, or turned short of the cereal box's narrow side, comes down so and pushes
        on until the object falls over. Only the rise is learnt: the way back from resting
        on the top, which the expert's own grasps never show.
        """
        self.imitate = False
        self.grip = OPEN
        pos = self.env.object_pos(self.target)
        turn_error = landing.turn_error if self.grasp_period() == np.pi else 0.0
        yaw = self.grasp_yaw() + turn_error
        box = self.task_env.named_object_box()
        closing = np.array([np.cos(yaw), np.sin(yaw), 0.0])
        half_width = float(np.abs(box.rotation.T @ closing) @ box.half_extents)
        along = max(FINGER_REACH_M - half_width, 0.0) + landing.overshoot_m
        spot = pos[:2] + landing.side * along * closing[:2]
        if self.turn_first:
            yield from self.turn(self.eef_pos(), yaw)
        yield from self.move(np.array([spot[0], spot[1], SAFE_Z]), yaw, tol=0.015)
        yield from self.move(
            np.array([spot[0], spot[1], self.grip_height(pos)]),
            yaw,
            tol=0.007,
            max_steps=60,
            stall_m=0.0015,
        )
        self.imitate = True
        up = self.eef_pos()
        up[2] = SAFE_Z
        yield from self.move(up, yaw, tol=0.02, max_steps=60)

    def pick(self, short_yaw: float | None = None) -> Iterator[Action]:
        """Grasp the object and raise it to the travel height, retrying a miss.

        With ``short_yaw`` the first approach comes above the object turned only that far,
        as a cloned policy that turned too little does, and there turns the rest. Only the
        turn in place is learnt: the approach shows a turn left short, the way back from
        which is what a policy needs and the expert's own approaches never show.
        """
        jitter = self.jitter
        for _ in range(self.attempts):
            pos = self.env.object_pos(self.target)
            yaw = self.grasp_yaw()
            grip_z = self.grip_height(pos)
            self.grip = OPEN
            if jitter is not None:
                # Only a jittered grasp that holds is learnt from, from its rise on: the
                # carry of an object gripped as a policy grips it. Its approach is not.
                self.imitate = False
                pos = pos + np.array([jitter.offset[0], jitter.offset[1], 0.0])
                yaw += jitter.turn_error
            above = np.array([pos[0], pos[1], SAFE_Z])
            if short_yaw is not None:
                self.imitate = False
                yield from self.move(above, short_yaw, tol=0.015)
                self.imitate = jitter is None
                yield from self.turn(self.eef_pos(), yaw)
                short_yaw = None
            if self.turn_first:
                yield from self.turn(self.eef_pos(), yaw)
            yield from self.move(above, yaw, tol=0.015)
            # The hand comes to rest on a tall object's top (the milk carton's, the cereal
            # box's) short of grip_z. Closing as it stops, not when the move times out some
            # 40 still steps later, leaves a policy a close it can see the cue for.
            yield from self.move(
                np.array([pos[0], pos[1], grip_z]), yaw, tol=0.007, max_steps=60, stall_m=0.0015
            )
            yield from self.hold(self.eef_pos(), yaw, CLOSED, 12)
            if jitter is not None and self.grasping(self.obj):
                self.imitate = True
            up = self.eef_pos()
            up[2] = SAFE_Z
            yield from self.move(up, yaw, tol=0.02, max_steps=60)
            if self.grasping(self.obj) and self.env.object_pos(self.target)[2] > pos[2] + 0.05:
                # A jittered grasp whose pads settled on the object only on the way up still
                # holds it: its carry is learnt, though its rise was not.
                self.imitate = True
                return
            yield from self.hold(self.eef_pos(), yaw, OPEN, 8)
            if jitter is not None:
                # The jittered grasp slipped: its rise and opening stay unlearnt, and the
                # next attempt is the expert's own.
                self.imitate = True
                jitter = None

    def plan(self) -> Iterator[Action]:
        short_yaw = self.short_yaw()
        if self.turn_first:
            yield from self.turn(self.eef_pos(), self.grasp_yaw())
        if self.misgrasp is not None:
            pos = self.env.object_pos(self.target)
            top = pos[2] + self.extents[2]
            miss_yaw = self.grasp_yaw() if short_yaw is None else short_yaw
            yield from self.miss_grasp(
                pos[:2] + self.misgrasp, top + 0.02, SAFE_Z, miss_yaw, 12, self.open_low
            )
            # The approach after the miss turns the rest on its way, and that is learnt.
            short_yaw = None
        if self.top_landing is not None:
            yield from self.land_on_top(self.top_landing)
        yield from self.pick(short_yaw)
        yaw = self._current_yaw()
        goal = self.within_reach(self.env.target_bin_pos())
        hanging = self.eef_pos()[2] - self.env.object_pos(self.target)[2]
        above = np.array([goal[0], goal[1], SAFE_Z])
        yield from self.move(above, yaw, tol=0.015, max_steps=100)
        drop_z = self.drop_height(goal, hanging)
        yield from self.move(np.array([goal[0], goal[1], drop_z]), yaw, tol=0.01, max_steps=40)
        yield from self.hold(self.eef_pos(), yaw, OPEN, 10)
        yield from self.move(above, yaw, tol=0.02, max_steps=40)


def make_expert(
    task_env: TaskEnv,
    miss: np.ndarray | None = None,
    grasp_turn: str = "mesh",
    short_turn: float | None = None,
    turn_first: bool = False,
    top_landing: TopLanding | None = None,
    open_low: bool = False,
    jitter: GraspJitter | None = None,
) -> WaypointExpert:
    """The scripted expert for ``task_env``'s task, set up for its current episode.

    ``miss`` is the (x, y) offset of a deliberate first miss: Stack's expert lets the cube go
    that far beside the bottom one, and Lift's and Sort's go down that far beside the object.
    ``grasp_turn`` is Sort's rule for the yaw it grasps at (GRASP_TURNS); ``short_turn`` the
    share of its turn Sort's first approach makes on purpose (SortExpert.pick); with
    ``turn_first`` Sort's expert turns to its grasp yaw in place before it moves; with
    ``top_landing`` its first descent lands one finger on the object's top (land_on_top);
    with ``open_low`` its deliberate miss opens where it closed (miss_grasp); with ``jitter``
    its first grasp closes off the centre and turned off (SortExpert.pick).
    """
    if task_env.spec.family == "sort":
        return SortExpert(
            task_env, miss, grasp_turn, short_turn, turn_first, top_landing, open_low, jitter
        )
    sort_only = (short_turn, top_landing, jitter)
    if any(item is not None for item in sort_only) or turn_first or open_low:
        raise ValueError(
            "a short turn, a turn first, a landing on the top, an opening low or a jittered "
            "grasp applies to the sort tasks"
        )
    return CubeExpert(task_env, miss)
