"""How far a trial got: the stage tracker on made-up poses and on the real simulator."""

from __future__ import annotations

import numpy as np
import pytest

from automa_robot.stages import (
    LIFT_M,
    OVER_GOAL_M,
    REACH_M,
    STAGES,
    TIPPED_DEG,
    Box,
    StageTracker,
    stage_counts,
    tipped_count,
)

START = np.array([0.0, 0.0, 0.82])
GOAL = START + [0.20, 0.0, 0.0]
UP = np.array([0.0, 0.0, LIFT_M * 2])


def test_stages_follow_the_furthest_step() -> None:
    tracker = StageTracker(START)
    tracker.observe(START + [0.0, 0.0, 0.20], Box.point(START))
    assert tracker.stage == "none"
    tracker.observe(START + [0.0, 0.0, REACH_M * 0.5], Box.point(START))
    assert tracker.stage == "reached"
    # Going away again does not undo a stage.
    tracker.observe(START + [0.0, 0.0, 0.20], Box.point(START))
    assert tracker.stage == "reached"
    tracker.observe(START + UP, Box.point(START + UP), GOAL)
    assert tracker.stage == "lifted"
    # Dropped back onto the table: it was lifted all the same.
    tracker.observe(START + [0.0, 0.0, 0.05], Box.point(START), GOAL)
    assert tracker.stage == "lifted"
    assert tracker.highest_lift_m == pytest.approx(LIFT_M * 2)
    # Over the goal on the table does not count: only a lifted object is carried.
    tracker.observe(GOAL + [0.0, 0.0, 0.05], Box.point(GOAL), GOAL)
    assert tracker.stage == "lifted"
    tracker.observe(GOAL + UP, Box.point(GOAL + UP + [OVER_GOAL_M * 0.5, 0, 0]), GOAL)
    assert tracker.stage == "carried"
    assert tracker.nearest_goal_m == pytest.approx(OVER_GOAL_M * 0.5)
    tracker.observe(GOAL, Box.point(GOAL + UP), GOAL, success=True)
    assert tracker.stage == "success" and tracker.closest_m == pytest.approx(0.0)


def test_without_a_goal_a_lift_is_as_far_as_a_failure_gets() -> None:
    tracker = StageTracker(START, has_goal=False)
    tracker.observe(START + UP, Box.point(START + UP), None)
    assert tracker.stage == "lifted"


def test_a_push_along_the_table_is_not_a_lift() -> None:
    tracker = StageTracker(START)
    tracker.observe(START + [0.05, 0.0, 0.0], Box.point(START + [0.10, 0.0, 0.005]))
    assert tracker.stage == "none"


def _about_x(degrees: float) -> np.ndarray:
    angle = np.radians(degrees)
    return np.array(
        [[1, 0, 0], [0, np.cos(angle), -np.sin(angle)], [0, np.sin(angle), np.cos(angle)]]
    )


def test_the_tilt_is_measured_from_the_start_pose_while_the_object_is_down() -> None:
    # An object that started on its side (the can lying down) is not tilted by lying so.
    lying = _about_x(90)
    tracker = StageTracker(START, start_rotation=lying)
    half = np.full(3, 0.02)
    tracker.observe(START + [0, 0, 0.2], Box(START, lying @ _about_x(30), half))
    assert tracker.down_tilt_deg == pytest.approx(30.0)
    # Swinging in the hand, lifted, does not count as knocked over.
    tracker.observe(START + UP, Box(START + UP, lying @ _about_x(80), half))
    assert tracker.down_tilt_deg == pytest.approx(30.0)
    tracker.observe(START + [0, 0, 0.2], Box(START, lying @ _about_x(-90), half))
    assert tracker.down_tilt_deg == pytest.approx(90.0)
    # Without a start rotation nothing is measured.
    untracked = StageTracker(START)
    untracked.observe(START, Box(START, _about_x(90), half))
    assert untracked.down_tilt_deg == 0.0
    assert tipped_count([None, 10.0, TIPPED_DEG + 1, 90.0]) == 2
    assert tipped_count([None, None]) is None


def test_the_gap_is_to_the_box_surface_along_its_own_axes() -> None:
    # A 2 x 10 x 30 cm box turned a quarter turn about z: its long side lies along world x.
    quarter = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    box = Box(START, quarter, np.array([0.01, 0.05, 0.15]))
    assert box.gap(START + [0.04, 0.0, 0.10]) == 0.0
    assert box.gap(START + [0.0, 0.04, 0.0]) == pytest.approx(0.03)
    assert box.gap(START + [0.08, 0.0, 0.19]) == pytest.approx(np.hypot(0.03, 0.04))
    assert Box.point(START).gap(START + [0.0, 0.03, 0.04]) == pytest.approx(0.05)


def test_a_hand_near_the_box_but_far_from_the_centre_has_reached_it() -> None:
    tracker = StageTracker(START)
    tall = Box(START, np.eye(3), np.array([0.02, 0.02, 0.07]))
    tracker.observe(START + [0.0, 0.0, 0.05], tall)
    assert tracker.stage == "reached" and tracker.closest_m == pytest.approx(0.05)
    small = Box(START, np.eye(3), np.full(3, 0.01))
    far = StageTracker(START)
    far.observe(START + [0.0, 0.0, 0.035], small)
    assert far.stage == "none"


def test_counts_are_cumulative_and_skip_unscored_trials() -> None:
    counts = stage_counts(["success", "lifted", "reached", "none", None, "success"])
    assert counts == {"scored": 5, "reached": 4, "lifted": 3, "carried": 2, "success": 2}
    assert stage_counts([None]) == {"scored": 0, **dict.fromkeys(STAGES, 0)}
    lift = stage_counts(["success", "lifted", "none"], has_goal=False)
    assert lift == {"scored": 3, "reached": 2, "lifted": 2, "success": 1}


def _track(task: str, seed: int, steps_after_lift: int | None) -> StageTracker:
    """Run the task's expert on ``seed`` with a tracker, stopping as told."""
    from automa_robot.experts import make_expert
    from automa_robot.rollout import grip_position
    from automa_robot.tasks import TaskEnv

    task_env = TaskEnv(task, image_size=64)
    try:
        task_env.reset(seed)
        start = task_env.named_object_box()
        tracker = StageTracker(start.centre, start_rotation=start.rotation)
        lifted_at = None
        for step, action in enumerate(make_expert(task_env).actions()):
            task_env.step(action)
            success = task_env.success()
            target = task_env.named_object_box()
            tracker.observe(grip_position(task_env), target, task_env.goal_point(), success)
            if success:
                break
            if lifted_at is None and tracker.highest_lift_m >= LIFT_M:
                lifted_at = step
            if lifted_at is not None and steps_after_lift is not None:
                if step - lifted_at >= steps_after_lift:
                    break
        return tracker
    finally:
        task_env.close()


def test_the_expert_gets_through_every_stage_on_the_simulator() -> None:
    tracker = _track("stack", seed=3, steps_after_lift=None)
    assert tracker.stage == "success"
    assert tracker.nearest_gap_m <= REACH_M and tracker.highest_lift_m >= LIFT_M
    assert tracker.nearest_goal_m <= OVER_GOAL_M


def test_an_expert_stopped_after_the_lift_is_lifted_not_done() -> None:
    tracker = _track("stack", seed=3, steps_after_lift=0)
    assert tracker.stage == "lifted"
    # Stack's goal is the bottom cube, which is where it was carried to.
    assert tracker.nearest_goal_m > OVER_GOAL_M


@pytest.mark.parametrize("task", ["sort", "sort_dist"])
def test_the_sort_expert_carries_its_object_over_the_goal(task: str) -> None:
    # The goal is the named object's own compartment, with or without distractors.
    tracker = _track(task, seed=4, steps_after_lift=None)
    assert tracker.stage == "success" and tracker.nearest_goal_m <= OVER_GOAL_M
    # It picks the object up as it stands and sets it down upright enough.
    assert tracker.down_tilt_deg < TIPPED_DEG


def test_an_object_knocked_onto_its_side_is_tilted_by_a_right_angle() -> None:
    from automa_robot.rollout import grip_position
    from automa_robot.tasks import SORT_OBJECTS, TaskEnv

    task_env = TaskEnv("sort", image_size=64)
    try:
        episode = task_env.reset(11)  # the milk carton, 14 cm tall
        start = task_env.named_object_box()
        tracker = StageTracker(start.centre, start_rotation=start.rotation)
        sim = task_env.env.sim
        obj = task_env.env.objects[SORT_OBJECTS.index(episode.object_names[0])]
        pose = np.array(sim.data.get_joint_qpos(obj.joints[0]))
        # Lay it on its side where it stood: a quarter turn about the world's x axis.
        quarter = np.array([np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0, 0.0])
        w1, x1, y1, z1 = quarter
        w2, x2, y2, z2 = pose[3:]
        pose[3:] = [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
        sim.data.set_joint_qpos(obj.joints[0], pose)
        sim.forward()
        tracker.observe(grip_position(task_env), task_env.named_object_box())
    finally:
        task_env.close()
    assert tracker.down_tilt_deg == pytest.approx(90.0, abs=1.0)


def test_the_sort_expert_grips_a_tall_carton_inside_its_box_far_from_its_centre() -> None:
    # Seed 11 names the milk carton, 14 cm tall: the fingers close 3 cm above its centre,
    # farther than a cube's faces are from the cube's.
    tracker = _track("sort", seed=11, steps_after_lift=0)
    assert tracker.stage == "lifted"
    assert tracker.nearest_gap_m == pytest.approx(0.0, abs=0.002)
    assert tracker.closest_m > 0.025


@pytest.mark.parametrize("task", ["lift", "stack", "stack_dist", "sort", "sort_dist"])
def test_a_task_has_a_goal_point_where_its_spec_names_a_goal(task: str) -> None:
    from automa_robot.tasks import TASKS, TaskEnv

    task_env = TaskEnv(task, image_size=64)
    try:
        task_env.reset(5)
        assert (task_env.goal_point() is None) == (not TASKS[task].goal)
    finally:
        task_env.close()
    assert (task == "lift") == (not TASKS[task].goal)


def test_a_hand_that_never_moves_reaches_nothing() -> None:
    from automa_robot.rollout import grip_position
    from automa_robot.tasks import TaskEnv

    task_env = TaskEnv("sort", image_size=64)
    try:
        task_env.reset(5)
        tracker = StageTracker(task_env.named_object_box().centre)
        for _ in range(10):
            task_env.step(np.zeros(task_env.env.action_spec[0].shape))
            target = task_env.named_object_box()
            tracker.observe(grip_position(task_env), target, task_env.goal_point())
    finally:
        task_env.close()
    assert tracker.stage == "none" and tracker.nearest_gap_m > REACH_M
