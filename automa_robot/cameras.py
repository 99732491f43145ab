"""Render another camera's images into a recorded dataset from its stored simulator states.

robomimic's ``dataset_states_to_obs`` does this for its own files: every demo keeps the
simulator state of each step (``states``), so a camera that was not recorded can be rendered
afterwards without running the expert again. The labelled objects are projected into the new
camera as well (``labels/<camera>/object_uv`` and ``object_visible``, laid out as the dataset
camera's own labels, except that the robot's gripper hides nothing), so a ``point2d`` module
that attends to the new image gets its ``detect(...)`` label in that image's pixels; a wrist
camera moves with the hand, so the projection is taken again at every step.

Each demo's episode is reset from its seed first, since a few things an episode draws (cube
colours) live in the model, not the state; the dataset's own camera is rendered again at a
few steps and compared with the stored frames, so a state that does not reproduce its scene is
refused instead of written.

The new file is built beside the output and renamed over it, so the source is never touched
and a kill leaves no half-written dataset.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from automa_robot.dataset import (
    DatasetError,
    DatasetMeta,
    demo_names,
    fsync_path,
    open_dataset,
    read_meta,
    temp_beside,
)

# Mean absolute difference (0-255 scale) above which a re-rendered stored frame counts as a
# different scene. Re-rendering a stored state differs from the recorded frame by < 0.5.
MAX_FRAME_DIFFERENCE = 2.0


@dataclass(frozen=True)
class CameraJob:
    """One demo to render: where it is and the episode seed its scene came from."""

    path: str
    demo: str
    seed: int
    render: bool = True  # False: the frames are there; project the labels only


@dataclass
class AddCameraReport:
    """What ``add_camera`` wrote."""

    source: str
    out: str
    camera: str
    key: str
    demos: int
    frames: int
    rendered: bool  # False: the frames were there and only the labels were added
    largest_difference: float  # over the stored frames re-rendered as a check

    def as_json(self) -> dict[str, Any]:
        """The report as JSON-able data."""
        return dict(self.__dict__)


def camera_key(camera: str) -> str:
    """The observation key robosuite (and the dataset) give ``camera``'s images."""
    return f"{camera}_image"


class SceneRenderer:
    """Renders a task's cameras at stored simulator states (one env, reused across demos)."""

    def __init__(self, meta: DatasetMeta, camera: str) -> None:
        from automa_robot.tasks import TaskEnv

        self.meta = meta
        self.camera = camera
        self.task_env = TaskEnv(meta.task, meta.robot, meta.image_size, meta.camera)
        names = self.task_env.env.sim.model.camera_names
        if camera not in names:
            self.task_env.close()
            raise DatasetError(
                f"the {meta.task} scene has no camera {camera!r}; its cameras are "
                f"{', '.join(names)}"
            )

    def render(self, camera: str) -> np.ndarray:
        """``camera``'s image of the current state, row 0 at the top like the stored frames."""
        size = self.meta.image_size
        image = self.task_env.env.sim.render(
            camera_name=camera, width=size, height=size, depth=False
        )
        return np.ascontiguousarray(image[::-1])

    def demo_frames(
        self, states: np.ndarray, seed: int, stored: dict[int, np.ndarray], render: bool = True
    ) -> RenderedDemo:
        """The new camera's frames and labels at each state; ``stored`` is step -> frame."""
        from automa_robot.projection import CameraProjector

        sim = self.task_env.env.sim
        self.task_env.reset(seed)
        bodies = self.task_env.object_root_bodies()
        # The hand's own gripper does not hide an object here: a wrist camera sees it between
        # the fingers at the grasp, the moment a label in its pixels matters most.
        robot = self.task_env.env.robots[0]
        gripper = sim.model.body_name2id(robot.gripper[robot.arms[0]].root_body)
        steps = len(states)
        size = self.meta.image_size
        frames = np.empty((steps, size, size, 3), np.uint8) if render else None
        uv = np.empty((steps, len(bodies), 2), np.float32)
        visible = np.empty((steps, len(bodies)), bool)
        worst = 0.0
        for step in range(steps):
            sim.set_state_from_flattened(states[step])
            sim.forward()
            if frames is not None:
                frames[step] = self.render(self.camera)
            # A camera on the hand moves every step, so its projection is taken each time.
            projector = CameraProjector(self.task_env.env, self.camera, size, size)
            points = self.task_env.object_points()
            uv[step] = projector.project(points)
            visible[step] = projector.visible(points, bodies, see_through=gripper)
            if step in stored:
                again = self.render(self.meta.camera).astype(np.int16)
                worst = max(worst, float(np.abs(again - stored[step]).mean()))
        return RenderedDemo(frames, uv, visible, worst)

    def close(self) -> None:
        """Free the simulator."""
        self.task_env.close()


@dataclass
class RenderedDemo:
    """One demo seen from the new camera."""

    frames: np.ndarray | None  # (T, H, W, 3) uint8; None when only labels were asked for
    object_uv: np.ndarray  # (T, K, 2) pixels, as labels/object_uv
    object_visible: np.ndarray  # (T, K) in frame and not occluded
    difference: float  # the largest of the stored frames' differences from a fresh render


_worker: dict[str, Any] = {}


def _init_worker(meta: DatasetMeta, camera: str) -> None:
    _worker["renderer"] = SceneRenderer(meta, camera)


def _render_job(job: CameraJob) -> tuple[str, RenderedDemo]:
    renderer: SceneRenderer = _worker["renderer"]
    with open_dataset(Path(job.path)) as handle:
        group = handle["data"][job.demo]
        states = group["states"][:]
        stored = group[f"obs/{camera_key(renderer.meta.camera)}"]
        # The first, middle and last frames: a scene that drifts from its state shows in one.
        checked = {0, len(states) // 2, len(states) - 1}
        stored_frames = {step: stored[step].astype(np.int16) for step in checked}
    return job.demo, renderer.demo_frames(states, job.seed, stored_frames, job.render)


def _rendered(
    jobs: list[CameraJob], renderer: SceneRenderer, workers: int
) -> Iterator[tuple[str, RenderedDemo]]:
    if workers <= 1:
        _worker["renderer"] = renderer
        try:
            yield from map(_render_job, jobs)
        finally:
            _worker.pop("renderer")
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    from automa_robot.pools import CRASH_CAUSE, WorkerCrashError, stop_pool, terminate_on_sigterm

    context = multiprocessing.get_context("spawn")
    with terminate_on_sigterm():
        pool = ProcessPoolExecutor(
            workers,
            mp_context=context,
            initializer=_init_worker,
            initargs=(renderer.meta, renderer.camera),
        )
        try:
            yield from pool.map(_render_job, jobs)
        except BrokenProcessPool:
            raise WorkerCrashError(
                f"a rendering worker crashed ({CRASH_CAUSE}); the output was not written; "
                "run the same command again"
            ) from None
        finally:
            stop_pool(pool)


def label_keys(camera: str) -> tuple[str, str]:
    """Where a demo keeps the labelled objects' pixels and visibility in ``camera``."""
    return f"labels/{camera}/object_uv", f"labels/{camera}/object_visible"


def add_camera(
    source: Path,
    camera: str,
    out: Path | None = None,
    workers: int = 1,
    on_demo: Callable[[int, int], None] | None = None,
    relabel: bool = False,
) -> AddCameraReport:
    """Write ``source`` plus ``camera``'s frames and object labels to ``out`` (default: in place).

    A dataset that has the frames already (from `collect` or an earlier add) gets the labels
    alone; with ``relabel`` labels it holds are projected again and replaced, frames kept.
    Raises DatasetError (one line) for a file that is not a dataset, lacks states or the
    dataset camera's frames, holds both already (without ``relabel``) or lacks the frames
    (with it), or whose states do not reproduce it.
    """
    out = out or source
    key = camera_key(camera)
    uv_key, visible_key = label_keys(camera)
    with open_dataset(source) as handle:
        meta = read_meta(handle)
        data = handle["data"]
        names = demo_names(handle)
        if not names:
            raise DatasetError(f"{source}: holds no demos; collect some first")
        if meta.image_size <= 0:
            raise DatasetError(f"{source}: was collected without a camera (--image 0)")
        if camera == meta.camera:
            raise DatasetError(f"{source}: {camera} is the dataset's own camera; nothing to add")
        stored_key = camera_key(meta.camera)
        jobs = []
        for name in names:
            group = data[name]
            if "states" not in group or f"obs/{stored_key}" not in group:
                raise DatasetError(
                    f"{source}: {name} has no simulator states or no obs/{stored_key}; "
                    "only datasets from `automa collect --image N` can be rendered again"
                )
            if relabel and f"obs/{key}" not in group:
                raise DatasetError(
                    f"{source}: {name} has no obs/{key} to label again; "
                    "run add-camera without --relabel to render it"
                )
            if f"obs/{key}" in group and uv_key in group and not relabel:
                raise DatasetError(
                    f"{source}: {name} already holds obs/{key} and its labels; nothing to add "
                    "(--relabel projects the labels again)"
                )
            render = f"obs/{key}" not in group
            jobs.append(CameraJob(str(source), name, int(group.attrs["seed"]), render))
    # Built before the copy, so an unknown camera is reported at once, not after gigabytes.
    renderer = SceneRenderer(meta, camera)
    temp = temp_beside(out, ".camera")
    frames_written = 0
    worst = 0.0
    try:
        shutil.copyfile(source, temp)
        import h5py

        with h5py.File(temp, "r+") as handle:
            data = handle["data"]
            for done, (name, seen) in enumerate(_rendered(jobs, renderer, workers), start=1):
                if seen.difference > MAX_FRAME_DIFFERENCE:
                    raise DatasetError(
                        f"{source}: {name}'s stored states do not reproduce its frames "
                        f"({seen.difference:.1f} grey levels apart); was it collected with "
                        "another robosuite or automa version? Collect it again with the camera"
                    )
                worst = max(worst, seen.difference)
                group = data[name]
                if seen.frames is not None:
                    group["obs"].create_dataset(
                        key,
                        data=seen.frames,
                        compression="gzip",
                        compression_opts=4,
                        chunks=(1, *seen.frames.shape[1:]),
                    )
                    frames_written += len(seen.frames)
                for path, array in ((uv_key, seen.object_uv), (visible_key, seen.object_visible)):
                    if path in group:
                        del group[path]
                    group.create_dataset(path, data=array)
                if on_demo is not None:
                    on_demo(done, len(jobs))
            cameras = json.loads(data.attrs.get("extra_cameras", "[]"))
            if camera not in cameras:
                data.attrs["extra_cameras"] = json.dumps([*cameras, camera])
        fsync_path(temp)
        os.replace(temp, out)
    finally:
        renderer.close()
        temp.unlink(missing_ok=True)
    return AddCameraReport(
        str(source),
        str(out),
        camera,
        key,
        len(jobs),
        frames_written,
        any(job.render for job in jobs),
        round(worst, 3),
    )
