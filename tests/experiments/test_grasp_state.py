"""The grasp-label script's scene labels: how the object lies, in the world and in the hand."""

from __future__ import annotations

from types import ModuleType

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from automa_robot.stages import Box
from tests.experiments import load_script


@pytest.fixture()
def labels(monkeypatch: pytest.MonkeyPatch) -> ModuleType:
    return load_script("grasp_state", monkeypatch)


def _box(yaw_degrees: float, half: tuple[float, float, float]) -> Box:
    rotation = Rotation.from_euler("z", yaw_degrees, degrees=True).as_matrix()
    return Box(np.zeros(3), rotation, np.array(half))


def _pose(hand_yaw_degrees: float) -> np.ndarray:
    """A top-down hand pose (position, rotation vector, opening) closing along that yaw."""
    yaw = np.radians(hand_yaw_degrees)
    rotation = np.array(
        [[np.cos(yaw), np.sin(yaw), 0.0], [np.sin(yaw), -np.cos(yaw), 0.0], [0.0, 0.0, -1.0]]
    )
    return np.concatenate([[0.0, 0.0, 1.0], Rotation.from_matrix(rotation).as_rotvec(), [0.04]])


def test_object_yaw_is_the_narrow_side_doubled(labels: ModuleType) -> None:
    # Narrow along its own y axis, turned 30 degrees: the narrow side lies at 120 (= -60).
    label = labels.doubled_yaw(_box(30.0, (0.05, 0.015, 0.075)))
    np.testing.assert_allclose(label, [np.cos(np.radians(240)), np.sin(np.radians(240))], atol=1e-6)
    # Narrow along x: the x axis itself.
    label = labels.doubled_yaw(_box(30.0, (0.015, 0.05, 0.075)))
    np.testing.assert_allclose(label, [np.cos(np.radians(60)), np.sin(np.radians(60))], atol=1e-6)


def test_in_hand_is_one_zero_where_the_hand_closes_across_the_narrow_side(
    labels: ModuleType,
) -> None:
    object_yaw = np.repeat(labels.doubled_yaw(_box(30.0, (0.05, 0.015, 0.075)))[None], 4, 0)
    # Closing along 120 or -60 degrees is across the narrow side; 30 is along the long one.
    poses = np.stack([_pose(120.0), _pose(-60.0), _pose(30.0), _pose(75.0)])
    in_hand = labels.in_hand(object_yaw, poses)
    np.testing.assert_allclose(in_hand[0], [1.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(in_hand[1], [1.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(in_hand[2], [-1.0, 0.0], atol=1e-6)
    # 45 degrees short of the narrow side: the doubled angle is a quarter turn.
    np.testing.assert_allclose(in_hand[3], [0.0, 1.0], atol=1e-6)
