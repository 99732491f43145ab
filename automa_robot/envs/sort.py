"""robosuite's PickPlace arena with one named object to sort into its compartment."""

from __future__ import annotations

from typing import Any

import numpy as np
from robosuite.environments.manipulation.pick_place import PickPlace

OBJECT_NAMES = ("milk", "bread", "cereal", "can")
# Distractors at least this far from the target leave room for the hand (spread layout).
SPREAD = 0.16
# The success rule's gripper clearance: tanh-reach below 0.6 means farther than ~4.24 cm.
RELEASE_DISTANCE = np.arctanh(0.4) / 10.0
BIN_Z_RANGE = (0.0, 0.1)


class SortBins(PickPlace):
    """Milk, bread, cereal and can start in bin 1; the target must reach its bin-2 compartment.

    With ``distractors`` False the other three objects are moved out of the scene.
    Success: the target's origin lies inside its compartment, 0 < z - bin floor < 0.1 m,
    the gripper is more than 4.24 cm from it, and (with distractors) no other object
    lies inside any compartment of bin 2.
    """

    def __init__(self, robots: Any, distractors: bool = False, **kwargs: Any) -> None:
        self.distractors = distractors
        self.target_index = 0
        self.episode_rng = np.random.default_rng(0)
        kwargs.setdefault("single_object_mode", 0)
        super().__init__(robots=robots, **kwargs)

    def _reset_internal(self) -> None:
        super()._reset_internal()
        if self.deterministic_reset:
            return
        placements = self._sample_spread_layout()
        for index, obj in enumerate(self.objects):
            if not self.distractors and index != self.target_index:
                pose = np.array([10.0 + index, 10.0, 10.0, 1.0, 0.0, 0.0, 0.0])
            else:
                pos, quat, _ = placements[obj.name]
                pose = np.concatenate([np.array(pos), np.array(quat)])
            self.sim.data.set_joint_qpos(obj.joints[0], pose)

    def _sample_spread_layout(self) -> dict[str, Any]:
        """robosuite's bin-1 sampler, redrawn until every distractor is SPREAD from the target."""
        # robosuite's sampler draws from self.rng; point it at the episode's generator.
        for sampler in self.placement_initializer.samplers.values():
            sampler.rng = self.episode_rng
        target = self.objects[self.target_index].name
        placements = self.placement_initializer.sample()
        for _ in range(200):
            if not self.distractors:
                break
            target_xy = np.array(placements[target][0][:2])
            others = [
                np.array(p[0][:2])
                for name, p in placements.items()
                if name != target and "Visual" not in name
            ]
            if all(np.linalg.norm(xy - target_xy) >= SPREAD for xy in others):
                break
            placements = self.placement_initializer.sample()
        return placements

    def object_pos(self, index: int) -> np.ndarray:
        """World position of object ``index``'s origin."""
        return np.array(self.sim.data.body_xpos[self.obj_body_id[self.objects[index].name]])

    def target_bin_pos(self) -> np.ndarray:
        """Centre of the target's compartment on the bin floor."""
        return np.array(self.target_bin_placements[self.target_index])

    def in_compartment(self, index: int, compartment: int) -> bool:
        """Whether object ``index``'s origin lies inside bin-2 compartment ``compartment``."""
        return not self.not_in_bin(self.object_pos(index), compartment)

    def reward(self, action: Any = None) -> float:
        """Sparse: 1 on success."""
        return float(self._check_success())

    def _check_success(self) -> bool:
        target = self.target_index
        eef = self.sim.data.site_xpos[self.robots[0].eef_site_id[self.robots[0].arms[0]]]
        released = np.linalg.norm(eef - self.object_pos(target)) > RELEASE_DISTANCE
        placed = self.in_compartment(target, target) and released
        self.objects_in_bins[:] = 0
        self.objects_in_bins[target] = float(placed)
        if not self.distractors:
            return bool(placed)
        stray = any(
            self.in_compartment(i, c)
            for i in range(len(self.objects))
            if i != target
            for c in range(len(self.objects))
        )
        return bool(placed and not stray)
