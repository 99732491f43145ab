"""A table with N flat-coloured cubes: the scene for lift, stack and stack_dist."""

from __future__ import annotations

from collections import OrderedDict
from typing import Any

import numpy as np
from robosuite.environments.manipulation.manipulation_env import ManipulationEnv
from robosuite.models.arenas import TableArena
from robosuite.models.objects import BoxObject
from robosuite.models.tasks import ManipulationTask
from robosuite.utils.observables import Observable, sensor
from robosuite.utils.transform_utils import convert_quat

TABLE_OFFSET = np.array((0.0, 0.0, 0.8))
LIFT_MARGIN = 0.04
STACK_TOLERANCE = 0.012


class CubeTable(ManipulationEnv):
    """Cubes on a table; cube 0 is the one to move, cube 1 (if any) the one to stack on.

    success_mode "lift": cube 0's centre is more than 4 cm above the table top.
    success_mode "stack": cube 0 rests on cube 1 (in contact, centre within cube 1's
    footprint, height gap equal to the two half sizes within 1.2 cm) and the gripper no
    longer touches cube 0.
    """

    def __init__(
        self,
        robots: Any,
        half_sizes: tuple[float, ...] = (0.02,),
        success_mode: str = "lift",
        placement_range: float = 0.08,
        table_full_size: tuple[float, float, float] = (0.8, 0.8, 0.05),
        use_object_obs: bool = True,
        **kwargs: Any,
    ) -> None:
        if success_mode not in ("lift", "stack"):
            raise ValueError(f"unknown success_mode {success_mode!r}")
        if success_mode == "stack" and len(half_sizes) < 2:
            raise ValueError("stacking needs at least two cubes")
        self.half_sizes = tuple(float(h) for h in half_sizes)
        self.success_mode = success_mode
        self.placement_range = float(placement_range)
        self.table_full_size = table_full_size
        self.table_offset = TABLE_OFFSET
        self.use_object_obs = use_object_obs
        self.episode_rng = np.random.default_rng(0)
        # Colours for the next reset; the task layer sets them before each reset.
        self.next_rgba: list[tuple[float, float, float, float]] = [
            (0.5, 0.5, 0.5, 1.0) for _ in self.half_sizes
        ]
        super().__init__(robots=robots, **kwargs)

    def _load_model(self) -> None:
        super()._load_model()
        robot_model = self.robots[0].robot_model
        robot_model.set_base_xpos(robot_model.base_xpos_offset["table"](self.table_full_size[0]))
        arena = TableArena(table_full_size=self.table_full_size, table_offset=self.table_offset)
        arena.set_origin([0, 0, 0])
        # No material: a texture would modulate the colour the labels are checked against.
        self.cubes = [
            BoxObject(name=f"cube{i}", size=[h, h, h], rgba=[0.5, 0.5, 0.5, 1.0], material=None)
            for i, h in enumerate(self.half_sizes)
        ]
        self.model = ManipulationTask(
            mujoco_arena=arena,
            mujoco_robots=[robot.robot_model for robot in self.robots],
            mujoco_objects=self.cubes,
        )

    def _setup_references(self) -> None:
        super()._setup_references()
        model = self.sim.model
        self.cube_body_ids = [model.body_name2id(c.root_body) for c in self.cubes]
        self.cube_visual_geom_ids = [
            [model.geom_name2id(g) for g in c.visual_geoms] for c in self.cubes
        ]

    def _setup_observables(self) -> OrderedDict:
        observables = super()._setup_observables()
        if not self.use_object_obs:
            return observables

        @sensor(modality="object")
        def cubes_pos(obs_cache: dict) -> np.ndarray:
            return np.array(self.sim.data.body_xpos[self.cube_body_ids]).reshape(-1)

        @sensor(modality="object")
        def cubes_quat(obs_cache: dict) -> np.ndarray:
            quats = [
                convert_quat(self.sim.data.body_xquat[b], to="xyzw") for b in self.cube_body_ids
            ]
            return np.concatenate(quats)

        for s in (cubes_pos, cubes_quat):
            observables[s.__name__] = Observable(
                name=s.__name__, sensor=s, sampling_rate=self.control_freq
            )
        return observables

    def _reset_internal(self) -> None:
        super()._reset_internal()
        for geoms, rgba in zip(self.cube_visual_geom_ids, self.next_rgba, strict=True):
            self.sim.model.geom_rgba[geoms] = rgba
        if self.deterministic_reset:
            return
        for cube, pose in zip(self.cubes, self._sample_layout(), strict=True):
            self.sim.data.set_joint_qpos(cube.joints[0], pose)

    def _sample_layout(self) -> list[np.ndarray]:
        """Free-joint poses with every pair of cubes clear of each other (rejection sampling)."""
        rng = self.episode_rng
        for _ in range(1000):
            xy = rng.uniform(-self.placement_range, self.placement_range, (len(self.half_sizes), 2))
            if self._well_separated(xy):
                break
        poses = []
        for (x, y), h in zip(xy, self.half_sizes, strict=True):
            yaw = rng.uniform(-np.pi / 4, np.pi / 4)
            quat_wxyz = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
            pos = self.table_offset + np.array([x, y, h + 0.001])
            poses.append(np.concatenate([pos, quat_wxyz]))
        return poses

    def _well_separated(self, xy: np.ndarray) -> bool:
        # Room for the open gripper's fingers between neighbours, not just no overlap.
        for i in range(len(xy)):
            for j in range(i + 1, len(xy)):
                need = (self.half_sizes[i] + self.half_sizes[j]) * np.sqrt(2) + 0.05
                if np.linalg.norm(xy[i] - xy[j]) < need:
                    return False
        return True

    def reward(self, action: Any = None) -> float:
        """Sparse: 1 on success."""
        return float(self._check_success())

    def cube_pos(self, index: int) -> np.ndarray:
        """World position of cube ``index``'s centre."""
        return np.array(self.sim.data.body_xpos[self.cube_body_ids[index]])

    def _check_success(self) -> bool:
        top = self.cube_pos(0)
        if self.success_mode == "lift":
            return bool(top[2] > self.table_offset[2] + LIFT_MARGIN)
        bottom = self.cube_pos(1)
        gap = top[2] - bottom[2]
        on_footprint = np.all(np.abs(top[:2] - bottom[:2]) < self.half_sizes[1])
        stacked = abs(gap - self.half_sizes[0] - self.half_sizes[1]) < STACK_TOLERANCE
        touching = self.check_contact(self.cubes[0], self.cubes[1])
        released = not self.check_contact(self.robots[0].gripper["right"], self.cubes[0])
        return bool(on_footprint and stacked and touching and released)
