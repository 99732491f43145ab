"""DAgger episodes: a trained policy drives, a state-reactive expert labels every state it visits.

Behaviour cloning learns the expert's actions on the expert's own states; a policy's small
errors take it to states the demos never show, where it has nothing to imitate. DAgger
(Ross et al., 2011) records the states the policy itself reaches and labels each with what
the expert would do there, so the next training run learns the way back. That needs an
expert that can act from any state (``automa_robot.reactive``), not a waypoint script.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from automa_robot.episode import Demo, EpisodeRecorder
from automa_robot.reactive import ReactiveSortExpert
from automa_robot.tasks import TASKS, TaskEnv

DAGGER_STREAM = 0x6461  # keeps the expert-share draws independent of the scene's
# After this many steps in a row with no expert label (the object lies tipped over, or out
# of the task), the rest of the rollout has nothing to teach.
LOST_STEPS = 20
# The state-reactive expert knows the Sort scene only.
REACTIVE_TASKS = tuple(name for name, spec in TASKS.items() if spec.family == "sort")


class DaggerError(ValueError):
    """A task without a state-reactive expert, or a policy that does not fit the dataset."""


def reactive_expert(task_env: TaskEnv) -> ReactiveSortExpert:
    """The state-reactive expert for ``task_env``'s task, set up for its current episode."""
    if task_env.spec.name not in REACTIVE_TASKS:
        raise DaggerError(
            f"no state-reactive expert for {task_env.spec.name!r} (DAgger labels need one); "
            f"use one of: {', '.join(REACTIVE_TASKS)}"
        )
    return ReactiveSortExpert(task_env)


def run_dagger_episode(
    task_env: TaskEnv, policy: Any, seed: int, expert_share: float = 0.0
) -> Demo:
    """Reset to ``seed`` and let ``policy`` drive while the expert labels every state.

    ``actions`` holds the expert's label for each recorded state and ``executed_actions``
    what the simulator stepped: the policy's action, or with probability ``expert_share``
    per step the expert's own (DAgger's beta). ``labels/imitate`` is 0 where the expert has
    no answer (the object tipped over or still falling). The episode ends on success, at
    the step limit, or once the expert has had no answer for ``LOST_STEPS`` steps.
    """
    episode = task_env.reset(seed)
    policy.reset()
    recorder = EpisodeRecorder(task_env)
    expert = reactive_expert(task_env)
    rng = np.random.default_rng([seed, DAGGER_STREAM])
    obs = task_env.last_obs
    unlabelled = 0
    for _ in range(task_env.spec.max_steps):
        recorder.observe(obs)
        label = expert.act()
        # The policy acts every step, even when the expert's action is the one stepped, so
        # its action-chunk ensemble sees the episode as it would when driving alone.
        action, _ = policy.act(obs, episode.instruction, task_env)
        executed = label if rng.random() < expert_share else action
        obs, reward = task_env.step(executed)
        recorder.act(label, reward)
        recorder.executed(executed)
        recorder.imitate(expert.imitate)
        if task_env.success():
            break
        unlabelled = 0 if expert.imitate else unlabelled + 1
        if unlabelled >= LOST_STEPS:
            break
    success = task_env.success()
    episode.extra.update(policy=str(policy.path), policy_success=success)
    return Demo(episode=episode, success=success, arrays=recorder.arrays())


def relabel_episode(
    task_env: TaskEnv, seed: int, states: np.ndarray, gripper_qpos: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The expert's (actions, imitate) for a recorded episode, from its stored states alone.

    The policy does not run again: each step's simulator state is restored and the expert,
    which keeps its memory from step to step as it did when the episode was recorded, is
    asked what it would do there. An expert improved after collection relabels the states
    its predecessor saw.
    """
    task_env.reset(seed)
    sim = task_env.env.sim
    actions, imitate = [], []
    expert: ReactiveSortExpert | None = None
    for step, state in enumerate(states):
        sim.set_state_from_flattened(state)
        sim.forward()
        task_env.last_obs = {**task_env.last_obs, "robot0_gripper_qpos": gripper_qpos[step]}
        if expert is None:
            # Built on the first recorded state, as it was when the episode began.
            expert = reactive_expert(task_env)
        actions.append(expert.act())
        imitate.append(expert.imitate)
    return np.asarray(actions, dtype=np.float32), np.asarray(imitate, dtype=np.uint8)
