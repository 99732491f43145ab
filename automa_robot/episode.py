"""Run the scripted expert for one episode and record observations, actions and labels."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from automa_robot.experts import GraspJitter, TopLanding, make_expert
from automa_robot.projection import CameraProjector
from automa_robot.tasks import Episode, TaskEnv

# Low-dimensional observations kept per step, under robomimic's names.
LOW_DIM_KEYS = (
    "robot0_eef_pos",
    "robot0_eef_quat",
    "robot0_gripper_qpos",
    "robot0_joint_pos",
    "robot0_joint_vel",
    "object-state",
)
# robomimic calls the object-state observation "object".
OBS_RENAME = {"object-state": "object"}


@dataclass
class Demo:
    """One recorded episode: per-step arrays by HDF5 path relative to its demo group."""

    episode: Episode
    success: bool
    arrays: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def num_samples(self) -> int:
        """Number of steps (actions) in the demo."""
        return int(self.arrays["actions"].shape[0])


class EpisodeRecorder:
    """Accumulates one step at a time, then stacks into arrays."""

    def __init__(self, task_env: TaskEnv) -> None:
        self.task_env = task_env
        env = task_env.env
        robot = env.robots[0]
        arm = robot.arms[0]
        self.site_id = robot.eef_site_id[arm]
        self.gripper_body = env.sim.model.body_name2id(robot.gripper[arm].root_body)
        self.image_key = f"{task_env.camera}_image"
        self.projector = None
        if task_env.image_size > 0:
            self.projector = CameraProjector(
                env, task_env.camera, task_env.image_size, task_env.image_size
            )
        self.bodies = task_env.object_root_bodies()
        self.rows: dict[str, list[np.ndarray]] = {}

    def _add(self, key: str, value: Any) -> None:
        self.rows.setdefault(key, []).append(np.asarray(value))

    def observe(self, obs: dict[str, Any]) -> None:
        """Record the observation, simulator state and labels for the current step."""
        sim = self.task_env.env.sim
        for key in LOW_DIM_KEYS:
            if key in obs:
                self._add(f"obs/{OBS_RENAME.get(key, key)}", obs[key].astype(np.float32))
        if self.image_key in obs:
            self._add(f"obs/{self.image_key}", obs[self.image_key].astype(np.uint8))
        self._add("states", sim.get_state().flatten())
        eef_pos = np.array(sim.data.site_xpos[self.site_id])
        eef_rot = np.array(sim.data.site_xmat[self.site_id]).reshape(3, 3)
        rotation = Rotation.from_matrix(eef_rot)
        self._add("labels/eef_pos", eef_pos.astype(np.float32))
        self._add("labels/eef_quat", rotation.as_quat().astype(np.float32))
        # The 7-wide pose hierarchies read through field(robot0_eef_pose): site position,
        # site rotation as axis-angle, and the finger opening in metres.
        opening = float(np.abs(obs["robot0_gripper_qpos"]).sum())
        pose = np.concatenate([eef_pos, rotation.as_rotvec(), [opening]]).astype(np.float32)
        self._add("obs/robot0_eef_pose", pose)
        points = self.task_env.object_points()
        self._add("labels/object_pos", points.astype(np.float32))
        # After a close the hand rises whether or not it holds the object; what it does next
        # (carry, or open and grasp again) turns on this, which the pose shows only faintly.
        self._add("labels/held", np.int64(self.task_env.named_object_held()))
        if self.projector is not None:
            self._add("labels/object_uv", self.projector.project(points))
            self._add("labels/object_visible", self.projector.visible(points, self.bodies))
            self._add("labels/eef_uv", self.projector.project(eef_pos))
            self._add(
                "labels/eef_visible", self.projector.visible(eef_pos[None], [self.gripper_body])[0]
            )

    def act(self, action: np.ndarray, reward: float) -> None:
        """Record the action taken from the last observation and the reward it earned."""
        self._add("actions", action.astype(np.float32))
        self._add("rewards", np.float32(reward))

    def executed(self, action: np.ndarray) -> None:
        """Record the action the simulator stepped, when it differs from the expert's."""
        self._add("executed_actions", action.astype(np.float32))

    def imitate(self, imitate: bool) -> None:
        """Record whether the last action is one to learn (not part of a deliberate miss)."""
        self._add("labels/imitate", np.uint8(imitate))

    def arrays(self) -> dict[str, np.ndarray]:
        """Stack the per-step rows; ``dones`` marks the last step."""
        steps = len(self.rows["actions"])
        out = {key: np.stack(values[:steps]) for key, values in self.rows.items()}
        dones = np.zeros(steps, dtype=np.uint8)
        dones[-1] = 1
        out["dones"] = dones
        return out


# Drift from one step persists into the next, as a policy's errors persist over its action
# chunk: i.i.d. noise would be undone by the expert the step after and show it no real error.
NOISE_CORRELATION = 0.9
NOISE_STREAM = 0x6E6F  # keeps the noise independent of the scene the episode seed draws
MISTAKE_STREAM = 0x6D69  # and the mistakes independent of both
TURN_MISTAKE_STREAM = 0x7475  # and the short turns independent of all three
TOP_MISTAKE_STREAM = 0x746F  # and the landings on the top independent of all four
JITTER_STREAM = 0x6A69  # and the jittered grasps independent of all five
# How far beside its target (the bottom cube, or the object to grasp) a deliberate miss
# goes: the misses trained policies make.
MISS_RANGE_M = (0.03, 0.07)
# The share of its turn a deliberately short first approach makes: the policies that fail
# Sort's cereal box turn too little, some hardly at all.
SHORT_TURN_RANGE = (0.0, 0.6)
# How far inside the object's edge a deliberate landing on its top brings the finger down
# (metres), and, for the half of them that come turned wrong, how wrong (radians): traced in
# closed loop, the policies that knock the milk carton and the cereal box over come down
# 1-3 cm off the centre, and on the cereal box 35-58 degrees short of its turn.
TOP_OVERSHOOT_RANGE_M = (0.003, 0.015)
TOP_TURN_ERROR_RANGE = (np.radians(25.0), np.radians(50.0))
TOP_TURNED_SHARE = 0.5
# How far off the object's centre (metres) and off its grasp yaw (radians) a jittered grasp
# closes: where Sort's policies hold what they lift, in the states they drove to, the hand is
# a median 0.8-1.2 cm off the centre (0.1-0.4 in the expert's demos), up to 2-2.6.
JITTER_OFFSET_RANGE_M = (0.005, 0.02)
JITTER_TURN_MAX = np.radians(12.0)


class ActionNoise:
    """Correlated Gaussian noise on the arm's translation, for DART-style collection.

    The executed action drifts the hand off the expert's path; the expert, which reads the
    state every step, labels how to come back. Gripper and rotation are left exact: noise on
    them knocks objects over rather than showing a recovery.
    """

    def __init__(self, scale: float, seed: int) -> None:
        self.scale = scale
        self.rng = np.random.default_rng([seed, NOISE_STREAM])
        self.state = np.zeros(3)

    def apply(self, action: np.ndarray) -> np.ndarray:
        """``action`` with this step's drift added to its first three (x, y, z) entries."""
        fresh = self.rng.normal(0.0, self.scale, 3)
        self.state = NOISE_CORRELATION * self.state + np.sqrt(1 - NOISE_CORRELATION**2) * fresh
        noisy = np.array(action, dtype=np.float64)
        noisy[:3] = np.clip(noisy[:3] + self.state, -1.0, 1.0)
        return noisy


def draw_miss(seed: int, mistakes: float) -> np.ndarray | None:
    """With probability ``mistakes``, the (x, y) offset of an episode's deliberate miss."""
    rng = np.random.default_rng([seed, MISTAKE_STREAM])
    if mistakes <= 0 or rng.random() >= mistakes:
        return None
    angle = rng.uniform(0.0, 2 * np.pi)
    radius = rng.uniform(*MISS_RANGE_M)
    return radius * np.array([np.cos(angle), np.sin(angle)])


def draw_short_turn(seed: int, turn_mistakes: float) -> float | None:
    """With probability ``turn_mistakes``, the share of its turn an episode's first approach
    makes on purpose."""
    rng = np.random.default_rng([seed, TURN_MISTAKE_STREAM])
    if turn_mistakes <= 0 or rng.random() >= turn_mistakes:
        return None
    return float(rng.uniform(*SHORT_TURN_RANGE))


def draw_top_landing(seed: int, top_mistakes: float) -> TopLanding | None:
    """With probability ``top_mistakes``, how an episode's first descent lands on the top."""
    rng = np.random.default_rng([seed, TOP_MISTAKE_STREAM])
    if top_mistakes <= 0 or rng.random() >= top_mistakes:
        return None
    side = float(rng.choice([-1.0, 1.0]))
    overshoot = float(rng.uniform(*TOP_OVERSHOOT_RANGE_M))
    turned = rng.random() < TOP_TURNED_SHARE
    turn_error = float(rng.choice([-1.0, 1.0]) * rng.uniform(*TOP_TURN_ERROR_RANGE))
    return TopLanding(side, overshoot, turn_error if turned else 0.0)


def draw_grasp_jitter(seed: int, grasp_jitter: float) -> GraspJitter | None:
    """With probability ``grasp_jitter``, how far off an episode's first grasp closes."""
    rng = np.random.default_rng([seed, JITTER_STREAM])
    if grasp_jitter <= 0 or rng.random() >= grasp_jitter:
        return None
    angle = rng.uniform(0.0, 2 * np.pi)
    radius = rng.uniform(*JITTER_OFFSET_RANGE_M)
    offset = (float(radius * np.cos(angle)), float(radius * np.sin(angle)))
    return GraspJitter(offset, float(rng.uniform(-JITTER_TURN_MAX, JITTER_TURN_MAX)))


def run_episode(
    task_env: TaskEnv,
    seed: int,
    action_noise: float = 0.0,
    mistakes: float = 0.0,
    grasp_turn: str = "mesh",
    turn_mistakes: float = 0.0,
    turn_first: bool = False,
    top_mistakes: float = 0.0,
    open_low: bool = False,
    grasp_jitter: float = 0.0,
) -> Demo:
    """Reset to ``seed``, run the expert to its end or the step limit, and record everything.

    With ``action_noise`` (the drift's standard deviation, in action units) the simulator
    steps a perturbed action while ``actions`` keeps the expert's own; ``executed_actions``
    holds what was stepped. With ``mistakes`` (a probability) the expert first lets go
    beside the bottom cube (Stack) or closes on nothing beside the object (Lift, Sort), and
    then recovers; ``labels/imitate`` is 0 on the steps of the miss, which training leaves
    out. ``grasp_turn`` is Sort's rule for the yaw it grasps at (experts.GRASP_TURNS). With
    ``turn_mistakes`` (a probability) Sort's first approach turns the hand short and turns the
    rest above the object; the short approach is left out as a miss is. With ``turn_first``
    Sort's expert turns to its grasp yaw in place before it moves over the object. With
    ``top_mistakes`` (a probability) Sort's first descent comes down off the centre, one
    finger onto the object's top, and rises when it rests there; only the rise is learnt.
    With ``open_low`` Sort's deliberate miss opens the empty hand where it closed, before
    it rises. With ``grasp_jitter`` (a probability) Sort's first grasp closes 0.5-2 cm off
    the object's centre and up to 12 degrees off its yaw; when it holds, the rise and the
    carry are learnt, and its approach is left out as a miss is.
    """
    episode = task_env.reset(seed)
    recorder = EpisodeRecorder(task_env)
    short_turn = draw_short_turn(seed, turn_mistakes)
    expert = make_expert(
        task_env,
        draw_miss(seed, mistakes),
        grasp_turn,
        short_turn,
        turn_first,
        draw_top_landing(seed, top_mistakes),
        open_low,
        draw_grasp_jitter(seed, grasp_jitter),
    )
    noise = ActionNoise(action_noise, seed) if action_noise > 0 else None
    obs = task_env.last_obs
    for step, action in enumerate(expert.actions()):
        if step >= task_env.spec.max_steps:
            break
        recorder.observe(obs)
        executed = action if noise is None else noise.apply(action)
        obs, reward = task_env.step(executed)
        recorder.act(action, reward)
        if noise is not None:
            recorder.executed(executed)
        if mistakes > 0 or turn_mistakes > 0 or top_mistakes > 0 or grasp_jitter > 0:
            recorder.imitate(expert.imitate)
    return Demo(episode=episode, success=task_env.success(), arrays=recorder.arrays())
