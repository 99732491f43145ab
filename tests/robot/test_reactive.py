"""The state-reactive Sort expert and the DAgger episodes it labels, on the real simulator."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from automa_robot.dagger import DaggerError, reactive_expert, run_dagger_episode
from automa_robot.experts import CLOSED, SortExpert
from automa_robot.reactive import ReactiveSortExpert
from automa_robot.tasks import TaskEnv


def drive(task_env: TaskEnv, expert: ReactiveSortExpert) -> bool:
    """Step the expert's own actions until success or the step limit."""
    for step, action in enumerate(expert.actions()):
        if step >= task_env.spec.max_steps:
            break
        task_env.step(action)
    return task_env.success()


@pytest.mark.parametrize(("seed", "name"), [(0, "can"), (11, "milk"), (103, "cereal")])
def test_the_reactive_expert_sorts_on_its_own(sort_env, seed: int, name: str) -> None:
    episode = sort_env.reset(seed)
    assert name in episode.instruction
    assert drive(sort_env, ReactiveSortExpert(sort_env))


@pytest.mark.parametrize("seed", [300, 302])
def test_on_the_scripts_own_states_it_labels_as_the_script_acts(sort_env, seed: int) -> None:
    # DAgger adds its labels to the scripted demos; labels that disagreed with the script on
    # the states both see would teach the policy two answers for one state.
    sort_env.reset(seed)
    script, reactive = SortExpert(sort_env), ReactiveSortExpert(sort_env)
    scripted, labelled = [], []
    for action in script.actions():
        labelled.append(reactive.act())
        scripted.append(action)
        sort_env.step(action)
    scripted_actions, labels = np.array(scripted), np.array(labelled)
    grip_agrees = np.sign(scripted_actions[:, -1]) == np.sign(labels[:, -1])
    assert grip_agrees.mean() >= 0.98
    assert np.abs(scripted_actions[:, :3] - labels[:, :3]).mean() < 0.06
    assert (labels[:, -1] == CLOSED).any()


def test_it_takes_over_after_a_missed_grasp_and_finishes(sort_env) -> None:
    # A state no scripted demo ends in: the hand high beside the object, shut on nothing.
    sort_env.reset(5)
    script = SortExpert(sort_env, misgrasp=np.array([0.05, 0.0]))
    for action in script.actions():
        sort_env.step(action)
        if not script.imitate and action[-1] == CLOSED and script.eef_pos()[2] > 1.0:
            break
    reactive = ReactiveSortExpert(sort_env)
    assert reactive.opening() < 0.03  # the fingers are shut
    first = reactive.act()
    assert first[-1] < 0  # its first word is to open them
    assert drive(sort_env, reactive)


class StillPolicy:
    """A stand-in policy that only ever holds the hand still and open."""

    path = "still.ckpt"

    def __init__(self) -> None:
        self.resets = 0

    def reset(self) -> None:
        self.resets += 1

    def act(self, obs, instruction, task_env, attention=False):  # noqa: ANN001, ANN201
        action = np.zeros(task_env.env.action_spec[0].shape, dtype=np.float32)
        action[-1] = -1.0
        return action, {}


def test_a_dagger_episode_labels_the_policys_own_states(sort_env) -> None:
    policy = StillPolicy()
    demo = run_dagger_episode(sort_env, policy, seed=21)
    arrays = demo.arrays
    steps = demo.num_samples
    assert policy.resets == 1 and not demo.success
    assert steps == sort_env.spec.max_steps  # it never moved, so it never finished
    assert np.allclose(arrays["executed_actions"][:, :6], 0.0)
    # The hand never left its start: every label is the expert's first move towards the object.
    assert np.abs(arrays["actions"][:, :3]).max(axis=1).min() > 0.3
    assert arrays["labels/imitate"].all()
    assert len(arrays["obs/agentview_image"]) == steps
    assert demo.episode.extra == {"policy": "still.ckpt", "policy_success": False}


def test_with_an_expert_share_of_one_the_expert_drives_and_finishes(sort_env) -> None:
    demo = run_dagger_episode(sort_env, StillPolicy(), seed=21, expert_share=1.0)
    assert demo.success and demo.num_samples < sort_env.spec.max_steps
    assert np.array_equal(demo.arrays["executed_actions"], demo.arrays["actions"])


def test_only_sort_tasks_have_a_reactive_expert() -> None:
    task_env = TaskEnv("lift", image_size=32)
    try:
        task_env.reset(0)
        with pytest.raises(DaggerError, match="no state-reactive expert for 'lift'"):
            reactive_expert(task_env)
    finally:
        task_env.close()


def test_collect_refuses_dagger_where_it_cannot_label(tmp_path: Path) -> None:
    from tests.robot.test_cli_errors import assert_one_line_error, run

    out = str(tmp_path / "d.hdf5")
    assert_one_line_error(
        run("collect", "lift", "--demos", "1", "--out", out, "--dagger", "x.ckpt"),
        "--dagger needs a state-reactive expert",
    )
    assert_one_line_error(
        run("collect", "sort", "--demos", "1", "--out", out, "--dagger", str(tmp_path / "no")),
        "no such checkpoint",
    )
    assert_one_line_error(
        run("collect", "sort", "--demos", "1", "--dagger", "x", "--expert-share", "2"),
        "expert share is a share of steps in [0, 1]",
    )
    assert not Path(out).exists()


def test_relabelling_a_dagger_episode_from_its_states_gives_its_labels(sort_env) -> None:
    from automa_robot.dagger import relabel_episode

    # Half the steps the expert's, half the still policy's: the hand goes through the
    # phases, haltingly, as under a policy.
    demo = run_dagger_episode(sort_env, StillPolicy(), seed=8, expert_share=0.5)
    arrays = demo.arrays
    assert (arrays["actions"][:, -1] == CLOSED).any()
    actions, imitate = relabel_episode(
        sort_env, 8, arrays["states"], arrays["obs/robot0_gripper_qpos"]
    )
    # Recorded, the hand's site lags its joints by one physics step (robosuite reads the
    # observation before integrating); restored, it does not. That moves a label by a
    # fraction of a millimetre, and a threshold decision on a step or two.
    assert np.abs(actions - arrays["actions"]).mean() < 0.01
    assert (actions[:, -1] == arrays["actions"][:, -1]).mean() >= 0.99
    assert (imitate == arrays["labels/imitate"]).mean() >= 0.99


@pytest.mark.parametrize(("seed", "name", "most"), [(0, "can", 0.0), (11, "milk", np.pi / 4)])
def test_it_asks_for_no_more_turn_than_the_grasp_needs(sort_env, seed, name, most) -> None:
    # A round can grasps the same at any yaw and a square carton every quarter turn; asking a
    # policy for a turn to a mesh axis it cannot see would teach it noise.
    from automa_robot.experts import wrap_half

    episode = sort_env.reset(seed)
    assert name in episode.instruction
    expert = ReactiveSortExpert(sort_env)
    for yaw_offset in np.linspace(-1.5, 1.5, 7):
        turn = wrap_half(expert.turn_target() - expert._current_yaw())
        assert abs(turn) <= most + 1e-9
        # The same holds wherever the hand is turned to: spin it and ask again.
        target = expert._current_yaw() + yaw_offset
        for _ in range(15):
            sort_env.step(expert.action_towards(expert.eef_pos(), target))


def test_the_cereal_box_is_still_taken_across_its_narrow_side(sort_env) -> None:
    sort_env.reset(103)
    expert = ReactiveSortExpert(sort_env)
    assert expert.name == "cereal"
    turn = expert.turn_target() - expert._current_yaw()
    assert abs(turn) <= np.pi / 2 + 1e-9
    assert np.isclose(np.cos(2 * expert.turn_target()), np.cos(2 * expert.grasp_yaw()))
