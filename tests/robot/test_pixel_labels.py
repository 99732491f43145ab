"""Pixel labels land on their objects in the rendered frames."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from automa_robot.dataset import demo_names
from automa_robot.palette import PALETTE

CUBE_TASKS = ("lift", "stack", "stack_dist")


def nearest_palette_colour(pixel: np.ndarray) -> str:
    """The palette colour whose chromaticity (shading removed) is closest to ``pixel``."""
    chroma = pixel.astype(float) / max(float(pixel.sum()), 1.0)
    best, best_distance = "", np.inf
    for name, rgb in PALETTE.items():
        reference = np.array(rgb) / sum(rgb)
        distance = float(np.linalg.norm(chroma - reference))
        if distance < best_distance:
            best, best_distance = name, distance
    return best


@pytest.mark.parametrize("task", CUBE_TASKS)
def test_cube_label_pixel_has_the_cube_colour(datasets, task):
    hits = misses = 0
    with h5py.File(datasets[task], "r") as handle:
        for name in demo_names(handle):
            demo = handle["data"][name]
            images = demo["obs/agentview_image"][:]
            uv = demo["labels/object_uv"][:]
            visible = demo["labels/object_visible"][:]
            objects = json.loads(demo.attrs["object_names"])  # cubes are named by colour
            assert visible[0].all(), "every cube is in view at the start"
            for t in range(len(images)):
                for k, colour in enumerate(objects):
                    if not visible[t, k]:
                        continue
                    u, v = uv[t, k]
                    pixel = images[t, int(round(v)), int(round(u))]  # (u, v) = (column, row)
                    if nearest_palette_colour(pixel) == colour:
                        hits += 1
                    else:
                        misses += 1
    # Only a label on a cube edge during motion may pick up the neighbouring pixel.
    assert hits / (hits + misses) > 0.97, (hits, misses)


def test_swapped_axes_would_miss(datasets):
    """The check above can fail: reading (u, v) as (row, column) lands off the cubes."""
    with h5py.File(datasets["stack_dist"], "r") as handle:
        demo = handle["data"][demo_names(handle)[0]]
        image = demo["obs/agentview_image"][0]
        objects = json.loads(demo.attrs["object_names"])
        uv = demo["labels/object_uv"][0]
        swapped = sum(
            nearest_palette_colour(image[int(round(u)), int(round(v))]) == colour
            for (u, v), colour in zip(uv, objects, strict=True)
        )
    assert swapped < len(objects)


@pytest.mark.parametrize("task", ("sort", "sort_dist"))
def test_sort_label_pixel_shows_the_object(datasets, task):
    """Restore the recorded state and ask MuJoCo's segmentation which body the pixel shows."""
    from automa_robot.tasks import SORT_OBJECTS, TaskEnv

    with h5py.File(datasets[task], "r") as handle:
        demo = handle["data"][demo_names(handle)[0]]
        states = demo["states"][:]
        uv = demo["labels/object_uv"][:]
        visible = demo["labels/object_visible"][:]
        objects = json.loads(demo.attrs["object_names"])
        size = int(handle["data"].attrs["image_size"])
    task_env = TaskEnv(task, image_size=size)
    env = task_env.env
    model = env.sim.model
    # Segmentation draws sites too (the gripper's invisible grip markers); the camera does not.
    env.sim._render_context_offscreen.vopt.sitegroup[:] = 0
    exact = beside = 0
    for t in range(0, len(states), 10):
        env.sim.set_state_from_flattened(states[t])
        env.sim.forward()
        segmentation = env.sim.render(
            camera_name="agentview", height=size, width=size, segmentation=True
        )[::-1]  # robosuite renders bottom row first; labels are top row first
        for k, name in enumerate(objects):
            if not visible[t, k]:
                continue
            u, v = uv[t, k]
            row, col = int(round(v)), int(round(u))
            if name == "bin":
                body = model.body_name2id("bin2")
            else:
                body = env.obj_body_id[env.objects[SORT_OBJECTS.index(name)].name]
            if model.geom_bodyid[int(segmentation[row, col, 1])] == body:
                exact += 1
                continue
            # Visibility is a ray to the exact point; the rounded pixel's centre can fall just
            # past an occluder's edge (a finger passing the object), so allow one pixel there.
            around = segmentation[max(row - 1, 0) : row + 2, max(col - 1, 0) : col + 2, 1]
            assert (model.geom_bodyid[around.ravel().astype(int)] == body).any(), (t, name)
            beside += 1
    task_env.close()
    assert exact >= 5
    assert beside / (exact + beside) < 0.03, (exact, beside)
