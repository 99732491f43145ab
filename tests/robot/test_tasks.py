"""Every task on the real simulator: experts succeed and the dataset has the promised layout."""

from __future__ import annotations

import inspect
import json
from typing import Any

import h5py
import numpy as np
import pytest

from automa_robot.dataset import demo_names
from automa_robot.tasks import TASKS
from tests.robot.conftest import DEMOS_PER_TASK, IMAGE


@pytest.mark.parametrize("task", list(TASKS))
def test_expert_demos_end_in_success(datasets, task):
    with h5py.File(datasets[task], "r") as handle:
        names = demo_names(handle)
        assert len(names) == DEMOS_PER_TASK
        for name in names:
            demo = handle["data"][name]
            # The sparse reward is the task's success check after each action.
            rewards = demo["rewards"][:]
            assert rewards[-1] == 1.0, f"{task}/{name} does not end in success"
            assert rewards[0] == 0.0, f"{task}/{name} starts already solved"
            assert demo.attrs["num_samples"] <= TASKS[task].max_steps


@pytest.mark.parametrize("task", list(TASKS))
def test_robomimic_layout_and_labels(datasets, task):
    with h5py.File(datasets[task], "r") as handle:
        data = handle["data"]
        env_args = json.loads(data.attrs["env_args"])
        assert env_args["type"] == 1 and env_args["env_kwargs"]["camera_heights"] == IMAGE
        names = demo_names(handle)
        assert data.attrs["total"] == sum(data[n].attrs["num_samples"] for n in names)
        demo = data[names[0]]
        steps = demo.attrs["num_samples"]
        objects = json.loads(demo.attrs["object_names"])
        slots = json.loads(demo.attrs["slots"])
        assert slots["task"] == task.split("_")[0]
        # Slot values name labelled objects, so a label expression can resolve them.
        for slot in TASKS[task].slots:
            assert slots[slot] in objects
            assert slots[slot] in demo.attrs["instruction"]
        assert demo["obs/agentview_image"].shape == (steps, IMAGE, IMAGE, 3)
        assert demo["obs/agentview_image"].dtype == np.uint8
        for key in ("actions", "states", "rewards", "dones"):
            assert demo[key].shape[0] == steps
        assert demo["dones"][-1] == 1 and demo["dones"][:-1].sum() == 0
        assert demo["labels/object_uv"].shape == (steps, len(objects), 2)
        assert demo["labels/object_visible"].shape == (steps, len(objects))
        assert demo["labels/eef_quat"].shape == (steps, 4)
        # The labelled eef site is where robosuite's own eef position observation is.
        np.testing.assert_allclose(
            demo["labels/eef_pos"][:], demo["obs/robot0_eef_pos"][:], atol=1e-4
        )
        assert demo["labels/eef_visible"][0]


def test_sort_can_names_the_can_alone_on_every_reset(datasets):
    with h5py.File(datasets["sort_can"], "r") as handle:
        for name in demo_names(handle):
            demo = handle["data"][name]
            assert json.loads(demo.attrs["slots"])["object"] == "can"
            assert json.loads(demo.attrs["object_names"]) == ["can", "bin"]


def test_sort_can_places_the_can_alone_and_keeps_sorts_draws_for_a_seed():
    from automa_robot.tasks import SORT_OBJECTS, TaskEnv

    fixed, varied = TaskEnv("sort_can", image_size=0), TaskEnv("sort", image_size=0)
    try:
        named = set()
        for seed in range(4):
            fixed.reset(seed)
            episode = varied.reset(seed)
            named.add(episode.slots["object"])
            can = fixed.env.object_pos(SORT_OBJECTS.index("can"))
            others = [fixed.env.object_pos(i) for i, o in enumerate(SORT_OBJECTS) if o != "can"]
            assert can[2] < 1.5 and all(other[2] > 5 for other in others)
            # Same seed, same arm start: the task still draws the object, then overrides it.
            np.testing.assert_allclose(
                fixed.env.sim.data.qpos[:7], varied.env.sim.data.qpos[:7], atol=1e-6
            )
        assert len(named) > 1, "sort should name other objects on these seeds"
    finally:
        fixed.close()
        varied.close()


def test_task_family_picks_the_scene_the_experts_and_dagger():
    from automa_robot.dagger import REACTIVE_TASKS
    from automa_robot.tasks import env_class_name

    assert set(REACTIVE_TASKS) == {name for name, spec in TASKS.items() if spec.family == "sort"}
    assert {env_class_name(name) for name in REACTIVE_TASKS} == {"SortBins"}
    assert {env_class_name(name) for name in TASKS if name not in REACTIVE_TASKS} == {"CubeTable"}


def make_spec(family: str, slots: tuple[str, ...], distractors: int = 0, **fields: Any) -> Any:
    """A task spec with nothing but what a check of its family, slots and scene looks at."""
    from automa_robot.tasks import TaskSpec

    return TaskSpec(f"{family}_x", "x", slots, distractors, "", 0, 0, 10, family=family, **fields)


def test_task_spec_rejects_an_unknown_family():
    with pytest.raises(ValueError, match="family must be one of cubes, sort"):
        make_spec("balls", ())


def test_task_spec_checks_its_fixed_objects_against_its_family_and_slots():
    from automa_robot.tasks import FAMILY_OBJECTS

    with pytest.raises(ValueError, match="fixed object 'banana' is not one the sort family"):
        make_spec("sort", ("object",), fixed_objects=("banana",))
    with pytest.raises(ValueError, match="fill the slots top, bottom one each; got 1"):
        make_spec("cubes", ("top", "bottom"), fixed_objects=("red",))
    for spec in TASKS.values():
        assert set(spec.fixed_objects) <= set(FAMILY_OBJECTS[spec.family]), spec.name


def test_each_task_sets_its_scene_on_its_family_env_class():
    from automa_robot.envs.cubes import CubeTable
    from automa_robot.envs.sort import SortBins
    from automa_robot.tasks import build_env_kwargs, env_class_name

    classes = {"CubeTable": CubeTable, "SortBins": SortBins}
    for name, spec in TASKS.items():
        kwargs = build_env_kwargs(name, "Panda", 32)
        assert spec.scene and spec.scene.items() <= kwargs.items(), name
        parameters = inspect.signature(classes[env_class_name(name)].__init__).parameters
        assert set(spec.scene) <= set(parameters), name


def test_collect_config_rejects_an_unknown_task(tmp_path):
    from automa_robot.collect import CollectConfig
    from automa_robot.dataset import DatasetError

    with pytest.raises(DatasetError, match="unknown task 'juggle'; use one of: lift, stack"):
        CollectConfig("juggle", tmp_path / "out.hdf5", demos=1)


def test_task_spec_refuses_a_distractor_count_its_scene_contradicts():
    from automa_robot.tasks import FAMILY_SCENE_DISTRACTORS

    with pytest.raises(ValueError, match="says 3 distractors but its scene .* puts 0"):
        make_spec("sort", ("object",), 3, scene={"distractors": False})
    with pytest.raises(ValueError, match="says 0 distractors but its scene .* puts 3"):
        make_spec("cubes", ("top", "bottom"), scene={"half_sizes": (0.02,) * 5})
    for spec in TASKS.values():
        assert FAMILY_SCENE_DISTRACTORS[spec.family](spec.scene, spec.slots) == spec.distractors
