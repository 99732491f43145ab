"""Add a `labels/grasp_yaw` field to a dataset: the yaw at which the hand will next close.

Usage: python experiments/table2/grasp_yaw.py IN.hdf5 OUT.hdf5

The label is taken from the recorded robot data alone: at each step, the hand's yaw (the
world-plane heading of its x axis) at the next step where the demonstrated gripper action
closes; after the last close, the yaw of that close. It is stored as
(cos 2(yaw - y0), sin 2(yaw - y0)), y0 the hand's yaw at the first step, because a
parallel gripper closes the same way at yaw and yaw + 180 degrees. A hierarchy reads it
with `field(grasp_yaw)`, as a module that must tell from the image how the named object
lies. OUT is written beside itself and renamed into place; IN is not changed.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from label_field import add_label
from scipy.spatial.transform import Rotation

POSE_KEY = "obs/robot0_eef_pose"  # position, rotation vector, finger opening
CLOSED = 0.0  # a gripper action above this closes the hand


def hand_yaw(pose: np.ndarray) -> np.ndarray:
    """(T,) world yaw of the hand's closing (x) axis, from (T, 7) hand poses."""
    heading = Rotation.from_rotvec(pose[:, 3:6]).apply([1.0, 0.0, 0.0])
    return np.arctan2(heading[:, 1], heading[:, 0])


def next_close_yaw(actions: np.ndarray, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(hand yaw, its yaw at the next close) at every step, from actions and hand poses."""
    yaw = hand_yaw(pose)
    closing = actions[:, 6] > CLOSED
    # A close starts where the gripper action turns to closed.
    starts = np.flatnonzero(closing & ~np.concatenate([[False], closing[:-1]]))
    if starts.size == 0:
        target = np.full(len(yaw), yaw[-1])
    else:
        following = np.searchsorted(starts, np.arange(len(yaw)))
        target = yaw[starts[np.minimum(following, starts.size - 1)]]
    return yaw, target


def grasp_yaw(actions: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """(T, 2) label for one demo from its (T, 7) actions and (T, 7) hand poses."""
    yaw, target = next_close_yaw(actions, pose)
    relative = 2.0 * (target - yaw[0])
    return np.stack([np.cos(relative), np.sin(relative)], axis=1).astype(np.float32)


def main(source: Path, out: Path) -> None:
    """Copy ``source`` to ``out`` with `labels/grasp_yaw` in every demo."""
    add_label(
        source, out, "grasp_yaw", lambda demo: grasp_yaw(demo["actions"][:], demo[POSE_KEY][:])
    )


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit("usage: grasp_yaw.py IN.hdf5 OUT.hdf5")
    main(Path(sys.argv[1]), Path(sys.argv[2]))
