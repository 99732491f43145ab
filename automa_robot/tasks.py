"""The automa tasks: scene, per-episode instruction and slots, and success check."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from automa_robot.palette import PALETTE, TARGET_COLOURS, rgba
from automa_robot.sim import apply_fast_render, configure_runtime, controller_config
from automa_robot.stages import Box

DEFAULT_ROBOT = "Panda"
DEFAULT_CAMERA = "agentview"
SORT_OBJECTS = ("milk", "bread", "cereal", "can")
# "cubes": robosuite-style cubes on a table (Lift, Stack); "sort": PickPlace's objects and bins.
# Each family's scene is one robosuite env class, registered by importing automa_robot.envs.
FAMILY_ENV_CLASSES = {"cubes": "CubeTable", "sort": "SortBins"}
TASK_FAMILIES = tuple(FAMILY_ENV_CLASSES)
# What a family's instructions may name: a cube by its colour, or a PickPlace object.
FAMILY_OBJECTS: dict[str, tuple[str, ...]] = {"cubes": tuple(PALETTE), "sort": SORT_OBJECTS}


def _cube_scene_distractors(scene: dict[str, Any], slots: tuple[str, ...]) -> int | None:
    if "half_sizes" not in scene:
        return None
    return len(scene["half_sizes"]) - len(slots)


def _sort_scene_distractors(scene: dict[str, Any], slots: tuple[str, ...]) -> int | None:
    if "distractors" not in scene:
        return None
    # SortBins keeps the other three PickPlace objects on the table, or none of them.
    return len(SORT_OBJECTS) - len(slots) if scene["distractors"] else 0


# How many distractors a family's scene kwargs put on the table (None: the kwargs leave it
# to the env class's default), so a spec's count and its scene cannot say two things.
FAMILY_SCENE_DISTRACTORS: dict[str, Callable[[dict[str, Any], tuple[str, ...]], int | None]] = {
    "cubes": _cube_scene_distractors,
    "sort": _sort_scene_distractors,
}


@dataclass(frozen=True)
class TaskSpec:
    """Static description of a task, as listed by ``automa tasks``."""

    name: str
    instruction: str
    slots: tuple[str, ...]
    distractors: int
    success: str
    paper_demos: int
    paper_steps: int
    max_steps: int
    goal: str = ""  # where the named object must go; empty where lifting it is the task
    # The scene, episode sampler and experts the task shares with its family.
    family: str = field(kw_only=True)
    # The objects every reset names, in slot order; empty where each reset draws them.
    fixed_objects: tuple[str, ...] = field(default=(), kw_only=True)
    # Keyword arguments of the family's env class that set this task's scene.
    scene: dict[str, Any] = field(default_factory=dict, kw_only=True, hash=False)

    def __post_init__(self) -> None:
        if self.family not in TASK_FAMILIES:
            raise ValueError(
                f"task {self.name!r}: family must be one of {', '.join(TASK_FAMILIES)}, "
                f"got {self.family!r}"
            )
        if self.fixed_objects and len(self.fixed_objects) != len(self.slots):
            raise ValueError(
                f"task {self.name!r}: fixed objects fill the slots {', '.join(self.slots)} "
                f"one each; got {len(self.fixed_objects)} ({', '.join(self.fixed_objects)})"
            )
        in_scene = FAMILY_SCENE_DISTRACTORS[self.family](self.scene, self.slots)
        if in_scene is not None and in_scene != self.distractors:
            raise ValueError(
                f"task {self.name!r}: says {self.distractors} distractors but its scene "
                f"{self.scene} puts {in_scene} on the table; make the count and the scene agree"
            )
        known = FAMILY_OBJECTS[self.family]
        unknown = [name for name in self.fixed_objects if name not in known]
        if unknown:
            raise ValueError(
                f"task {self.name!r}: fixed object {unknown[0]!r} is not one the {self.family} "
                f"family has; use one of: {', '.join(known)}"
            )


TASKS: dict[str, TaskSpec] = {
    spec.name: spec
    for spec in (
        TaskSpec(
            "lift",
            "lift the {object} block",
            ("object",),
            0,
            "the cube's centre is more than 4 cm above the table top",
            300,
            64,
            200,
            family="cubes",
            fixed_objects=("red",),
            scene={"half_sizes": (0.02,), "success_mode": "lift", "placement_range": 0.08},
        ),
        TaskSpec(
            "stack",
            "stack the {top} block on the {bottom} block",
            ("top", "bottom"),
            0,
            "the top cube rests on the bottom cube (touching, centred within its footprint, "
            "height gap = sum of half sizes within 1.2 cm) and the gripper has let go",
            300,
            88,
            300,
            goal="the bottom cube",
            family="cubes",
            fixed_objects=("red", "green"),
            scene={
                "half_sizes": (0.02, 0.025),
                "success_mode": "stack",
                "placement_range": 0.08,
            },
        ),
        TaskSpec(
            "stack_dist",
            "stack the {top} block on the {bottom} block",
            ("top", "bottom"),
            3,
            "as stack; the three distractor cubes do not matter",
            1800,
            97,
            300,
            goal="the bottom cube",
            family="cubes",
            scene={
                "half_sizes": (0.02, 0.025, 0.02, 0.02, 0.02),
                "success_mode": "stack",
                "placement_range": 0.15,
            },
        ),
        TaskSpec(
            "sort",
            "put the {object} in its bin",
            ("object",),
            0,
            "the object's origin is inside its bin-2 compartment, 0-10 cm above the bin floor, "
            "with the gripper more than 4.24 cm away",
            300,
            221,
            500,
            goal="its bin-2 compartment",
            family="sort",
            scene={"distractors": False},
        ),
        TaskSpec(
            "sort_can",
            "put the {object} in its bin",
            ("object",),
            0,
            "as sort; the object is the can on every reset (robosuite's PickPlaceCan, the "
            "single-object reading of the paper's Sort)",
            300,
            221,
            500,
            goal="its bin-2 compartment",
            family="sort",
            fixed_objects=("can",),
            scene={"distractors": False},
        ),
        TaskSpec(
            "sort_dist",
            "put the {object} in its bin",
            ("object",),
            3,
            "as sort, and none of the other three objects is inside any compartment",
            1800,
            193,
            500,
            goal="its bin-2 compartment",
            family="sort",
            scene={"distractors": True},
        ),
    )
}


@dataclass
class Episode:
    """What one reset drew: the instruction, its slot values and the labelled objects."""

    seed: int
    instruction: str
    slots: dict[str, str]
    object_names: list[str]
    extra: dict[str, Any] = field(default_factory=dict)
    goal: str | None = None  # the labelled object the named one must go to (None: Lift)


def task_spec(name: str) -> TaskSpec:
    """The spec of task ``name``; KeyError lists the known names."""
    if name not in TASKS:
        raise KeyError(f"unknown task {name!r}; known tasks: {', '.join(TASKS)}")
    return TASKS[name]


class TaskEnv:
    """One task's robosuite env with per-episode sampling of instruction, slots and layout."""

    def __init__(
        self,
        task: str,
        robot: str = DEFAULT_ROBOT,
        image_size: int = 128,
        camera: str = DEFAULT_CAMERA,
        fast_render: bool = True,
        extra_cameras: tuple[str, ...] = (),
    ) -> None:
        configure_runtime()
        self.spec = task_spec(task)
        self.robot = robot
        self.camera = camera
        self.extra_cameras = tuple(c for c in dict.fromkeys(extra_cameras) if c != camera)
        self.image_size = image_size
        self.env_kwargs = build_env_kwargs(
            self.spec.name, robot, image_size, camera, fast_render, self.extra_cameras
        )
        self.env = _make_env(self.spec.name, self.env_kwargs)
        if fast_render:
            apply_fast_render(self.env)
        self.episode: Episode | None = None
        self.last_obs: dict[str, Any] = {}

    def reset(self, seed: int) -> Episode:
        """Start the episode for ``seed``: draw the slots, set up the objects, lay out the scene."""
        rng = np.random.default_rng(seed)
        episode = _SAMPLERS[self.spec.family](self, rng, seed)
        self.env.episode_rng = rng
        # robosuite draws its own variation (PickPlace's arm start-pose jitter) from env.rng,
        # which it seeds once per process; a child of the episode's generator ties that to
        # the seed too (spawning leaves the generator's own draws, and so the layout, as is).
        self.env.rng = rng.spawn(1)[0]
        self.last_obs = self.env.reset()
        # PickPlace objects are placed in the air and drop; let them come to rest.
        if self.spec.family == "sort":
            self._settle()
        self.episode = episode
        return episode

    def _settle(self, steps: int = 10) -> None:
        hold = np.zeros(self.env.action_spec[0].shape)
        hold[-1] = -1.0
        for _ in range(steps):
            self.last_obs, *_ = self.env.step(hold)
        self.env.timestep = 0

    def step(self, action: np.ndarray) -> tuple[dict[str, Any], float]:
        """Apply one action; return the new observation and reward."""
        self.last_obs, reward, _, _ = self.env.step(action)
        return self.last_obs, float(reward)

    def success(self) -> bool:
        """The task's success check (see ``TaskSpec.success``) on the current simulator state."""
        return bool(self.env._check_success())

    def object_points(self) -> np.ndarray:
        """World positions (K, 3) of the episode's labelled objects, in ``object_names`` order."""
        assert self.episode is not None, "reset first"
        return np.stack([self._point(name) for name in self.episode.object_names])

    def goal_point(self) -> np.ndarray | None:
        """Where the named object must go (Stack's bottom cube, Sort's bin); None for Lift."""
        goal = self._episode().goal
        return None if goal is None else self._point(goal)

    def named_object_box(self) -> Box:
        """The collision box of the object the instruction names, where it is now."""
        name = self._episode().object_names[0]
        data, model = self.env.sim.data, self.env.sim.model
        if self.spec.family == "sort":
            obj = self.env.objects[SORT_OBJECTS.index(name)]
            geom = model.geom_name2id(obj.contact_geoms[0])
            rotation = np.array(data.geom_xmat[geom]).reshape(3, 3)
            # A mesh's box is offset inside the geom's own frame.
            offset, half_extents = np.array(model.geom_aabb[geom][:3]), model.geom_aabb[geom][3:]
            centre = np.array(data.geom_xpos[geom]) + rotation @ offset
            return Box(centre, rotation, np.array(half_extents))
        cube = self._episode().extra["cube_of"][name]
        body = self.env.cube_body_ids[cube]
        rotation = np.array(data.body_xmat[body]).reshape(3, 3)
        half_size = self.env.half_sizes[cube]
        return Box(self.env.cube_pos(cube), rotation, np.full(3, half_size))

    def named_object_held(self) -> bool:
        """Both finger pads touch the object the instruction names (robosuite's grasp test)."""
        name = self._episode().object_names[0]
        if self.spec.family == "sort":
            obj = self.env.objects[SORT_OBJECTS.index(name)]
        else:
            obj = self.env.cubes[self._episode().extra["cube_of"][name]]
        robot = self.env.robots[0]
        return bool(self.env._check_grasp(gripper=robot.gripper[robot.arms[0]], object_geoms=obj))

    def object_root_bodies(self) -> list[int | None]:
        """Body id of each labelled object (bin 2's body for the target compartment)."""
        assert self.episode is not None, "reset first"
        return [self._root_body(name) for name in self.episode.object_names]

    def _point(self, name: str) -> np.ndarray:
        if self.spec.family == "sort":
            if name == "bin":
                return self.env.target_bin_pos()
            return self.env.object_pos(SORT_OBJECTS.index(name))
        return self.env.cube_pos(self._episode().extra["cube_of"][name])

    def _root_body(self, name: str) -> int | None:
        if self.spec.family == "sort":
            if name == "bin":
                # The compartment point sits on the floor geom of bin 2; that does not hide it.
                return int(self.env.sim.model.body_name2id("bin2"))
            obj = self.env.objects[SORT_OBJECTS.index(name)]
            return int(self.env.obj_body_id[obj.name])
        return int(self.env.cube_body_ids[self._episode().extra["cube_of"][name]])

    def _episode(self) -> Episode:
        if self.episode is None:
            raise RuntimeError("reset() the task before asking where its objects are")
        return self.episode

    def close(self) -> None:
        """Free the simulator and its GL context."""
        self.env.close()


def build_env_kwargs(
    task: str,
    robot: str,
    image_size: int,
    camera: str = DEFAULT_CAMERA,
    fast_render: bool = True,
    extra_cameras: tuple[str, ...] = (),
) -> dict[str, Any]:
    """The keyword arguments the task's robosuite env class is constructed with.

    ``camera`` is the one pixel labels are projected into; ``extra_cameras`` (the wrist
    camera, say) are rendered at the same size beside it.
    """
    uses_camera = image_size > 0
    return {
        "robots": robot,
        "controller_configs": controller_config(robot),
        "has_renderer": False,
        "has_offscreen_renderer": uses_camera,
        "use_camera_obs": uses_camera,
        "camera_names": [camera, *extra_cameras] if extra_cameras else camera,
        "camera_heights": max(image_size, 1),
        "camera_widths": max(image_size, 1),
        "ignore_done": True,
        # A hard reset rebuilds the model and the GL context (about 1.5 s) and drops the
        # fast render settings; per-episode variation is set on the live model instead.
        "hard_reset": not fast_render,
        **task_spec(task).scene,
    }


def env_class_name(task: str) -> str:
    """The robosuite env class behind ``task`` (registered by importing automa_robot.envs)."""
    return FAMILY_ENV_CLASSES[task_spec(task).family]


def _make_env(task: str, kwargs: dict[str, Any]) -> Any:
    from automa_robot.envs.cubes import CubeTable
    from automa_robot.envs.sort import SortBins

    classes = {cls.__name__: cls for cls in (CubeTable, SortBins)}
    return classes[env_class_name(task)](**kwargs)


def _sample_cubes(task_env: TaskEnv, rng: np.random.Generator, seed: int) -> Episode:
    """Colours for each cube; cube 0 is the one to move, cube 1 the one to stack on."""
    n_cubes = len(task_env.env.half_sizes)
    name = task_env.spec.name
    # lift and stack keep robosuite's fixed colours (a red cube; red on green), which the
    # growth chain lift -> stack -> stack_dist reuses; stack_dist draws them per episode.
    if task_env.spec.fixed_objects:
        colours = list(task_env.spec.fixed_objects)
    else:
        colours = [str(c) for c in rng.choice(TARGET_COLOURS, size=2, replace=False)]
        rest = [c for c in PALETTE if c not in colours]
        colours += [str(c) for c in rng.choice(rest, size=n_cubes - 2, replace=False)]
    task_env.env.next_rgba = [rgba(c) for c in colours]
    if name == "lift":
        slots = {"task": "lift", "object": colours[0]}
    else:
        slots = {"task": "stack", "top": colours[0], "bottom": colours[1]}
    return Episode(
        seed=seed,
        instruction=task_env.spec.instruction.format(**slots),
        slots=slots,
        object_names=colours,
        extra={"cube_of": {c: i for i, c in enumerate(colours)}},
        goal=None if name == "lift" else colours[1],
    )


def _sample_sort(task_env: TaskEnv, rng: np.random.Generator, seed: int) -> Episode:
    """The named object; with distractors the other three stay on the table."""
    target = int(rng.integers(len(SORT_OBJECTS)))
    # The draw is made either way, so a fixed-object task keeps sort's later draws for a seed.
    if task_env.spec.fixed_objects:
        target = SORT_OBJECTS.index(task_env.spec.fixed_objects[0])
    task_env.env.target_index = target
    slots = {"object": SORT_OBJECTS[target]}
    # Three distractors are the other three PickPlace objects, always all on the table.
    if task_env.spec.distractors:
        names = [SORT_OBJECTS[target]] + [o for o in SORT_OBJECTS if o != SORT_OBJECTS[target]]
    else:
        names = [SORT_OBJECTS[target]]
    return Episode(
        seed=seed,
        instruction=task_env.spec.instruction.format(**slots),
        slots={"task": "sort", **slots},
        object_names=names + ["bin"],
        goal="bin",
    )


_SAMPLERS: dict[str, Callable[[TaskEnv, np.random.Generator, int], Episode]] = {
    "cubes": _sample_cubes,
    "sort": _sample_sort,
}
