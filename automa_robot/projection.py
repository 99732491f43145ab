"""World-to-pixel projection through a fixed robosuite camera, with occlusion-aware visibility.

Pixel coordinates are (u, v) = (column, row) in pixels of the top-row-first (OpenCV) image;
pixel centres are at integers, so the pixel holding (u, v) is (row, col) = (round(v), round(u)).
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

# A hit closer than the point by more than this counts as an occluder.
OCCLUSION_SLACK = 0.005


def in_frame(uv: np.ndarray, width: int, height: int) -> np.ndarray:
    """Whether each (u, v) falls on a pixel of a ``width`` x ``height`` image."""
    u, v = uv[..., 0], uv[..., 1]
    return (u > -0.5) & (u < width - 0.5) & (v > -0.5) & (v < height - 0.5)


class CameraProjector:
    """Projects world points into one camera's image and tests them for visibility."""

    def __init__(self, env: Any, camera: str, height: int, width: int) -> None:
        from robosuite.utils.camera_utils import get_camera_transform_matrix

        self.sim = env.sim
        self.height = height
        self.width = width
        self.matrix = get_camera_transform_matrix(self.sim, camera, height, width)
        camera_id = self.sim.model.camera_name2id(camera)
        self.camera_pos = np.array(self.sim.data.cam_xpos[camera_id])
        context = self.sim._render_context_offscreen
        # Cast rays only against what the camera renders (visual geoms, not collision ones).
        groups = context.vopt.geomgroup if context is not None else [0, 1, 0, 0, 0, 0]
        self.geomgroup = np.array(groups, dtype=np.uint8)
        model = self.sim.model._model
        self._parent = np.array(model.body_parentid)
        self._geom_body = np.array(model.geom_bodyid)

    def project(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) world points to (..., 2) float (u, v) pixels; unclamped, may lie outside."""
        homogeneous = np.concatenate([points, np.ones(points.shape[:-1] + (1,))], axis=-1)
        camera = homogeneous @ self.matrix.T
        return (camera[..., :2] / camera[..., 2:3]).astype(np.float32)

    def in_frame(self, uv: np.ndarray) -> np.ndarray:
        """Whether each (u, v) falls on a pixel of the image."""
        return in_frame(uv, self.width, self.height)

    def visible(
        self, points: np.ndarray, bodies: list[int | None], see_through: int | None = None
    ) -> np.ndarray:
        """Per point: in frame and not hidden behind a geom of some other body.

        ``bodies[i]`` is the body that point i belongs to (hits on it or its descendants do
        not occlude), or None for a bare place such as a bin floor. Hits on ``see_through``
        and its descendants do not occlude either.
        """
        uv = self.project(points)
        result = self.in_frame(uv)
        for i, (point, body) in enumerate(zip(points, bodies, strict=True)):
            if result[i]:
                result[i] = not self._occluded(point, body, see_through)
        return result

    def _occluded(self, point: np.ndarray, body: int | None, see_through: int | None) -> bool:
        direction = point - self.camera_pos
        distance = float(np.linalg.norm(direction))
        geom = np.array([-1], dtype=np.int32)
        hit = mujoco.mj_ray(
            self.sim.model._model,
            self.sim.data._data,
            self.camera_pos,
            direction / distance,
            self.geomgroup,
            1,
            -1,
            geom,
        )
        if hit < 0 or geom[0] < 0 or hit >= distance - OCCLUSION_SLACK:
            return False
        hit_body = int(self._geom_body[geom[0]])
        if see_through is not None and self._belongs_to(hit_body, see_through):
            return False
        return body is None or not self._belongs_to(hit_body, body)

    def _belongs_to(self, body: int, ancestor: int) -> bool:
        while body > 0:
            if body == ancestor:
                return True
            body = int(self._parent[body])
        return ancestor == 0
