"""Add five labels of the grasp to a Sort dataset, from what every step recorded.

Usage: python experiments/table2/grasp_state.py IN.hdf5 OUT.hdf5 [--workers N]

`automa collect` now records `labels/held` itself; this pass gives it to the datasets
collected before, along with the end point below.

- `labels/held` (T,) int64: 1 where both finger pads touch the named object, else 0. After
  a close the demos rise to the travel height either way, and then carry the object or,
  where the close missed, open and grasp again; the hand's pose alone tells these apart
  only by the last few millimetres of finger opening. A hierarchy reads it with
  `category(empty, held) ~ field(held)`.
- `labels/object_end_uv` (T, 2) float32, pixels of the dataset's camera: the middle of the
  named object's short end that lies further left in the image, for an object whose long
  side is 1.5 times its short side or more (the cereal box); the object's centre (as
  `labels/object_uv`) for the others, which the gripper closes on at any yaw. With the
  object's centre it gives the way the object lies, which is what the hand must turn to.

- `labels/turn` (T, 2) float32: the turn the hand has left before its next close,
  (cos 2d, sin 2d) for d its yaw at that close less its yaw now (after the last close, that
  close's), from the recorded actions and hand poses; doubled because a parallel gripper
  closes the same at d and d + 180 degrees. It is the feedback a controller turns by, so a
  hierarchy can supervise it as `vector(2) ~ field(turn)`.
- `labels/object_yaw` (T, 2) float32: how the named object lies now, (cos 2a, sin 2a) for a
  the world yaw of its narrow horizontal axis (the axis the expert closes across, chosen as
  the expert chooses it), doubled for the same reason. Unlike the turn it reads only the
  scene, so it stays true in states the expert never visited.
- `labels/object_yaw_in_hand` (T, 2) float32: the same narrow side against the hand's own
  closing axis now (from the recorded hand pose), (cos 2d, sin 2d): (1, 0) where the hand
  would close across the narrow side. It is how the object lies in the wrist camera's view,
  and the turn the hand still needs, in whatever state the hand is.

Each demo's episode is reset from its seed and then set to every stored state, as
`automa data add-camera` does; a demo whose reset names another object is refused. OUT is
written beside itself and renamed into place; IN is not changed.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from automa_robot.dataset import demo_names, open_dataset, read_meta, temp_beside

LONG_SIDE_RATIO = 1.5

_worker: dict[str, Any] = {}


def _init(task: str, robot: str, size: int, camera: str) -> None:
    from automa_robot.tasks import TaskEnv

    _worker["env"] = TaskEnv(task, robot, size, camera)


def end_point(centre: np.ndarray, box: Any, project: Any) -> np.ndarray:
    """Pixel of the left short end of a long object, or of ``centre`` for the others."""
    half = np.asarray(box.half_extents[:2], dtype=np.float64)
    if half.max() < LONG_SIDE_RATIO * half.min():
        return project(centre[None])[0]
    axis = box.rotation[:, int(np.argmax(half))] * half.max()
    ends = project(np.stack([centre + axis, centre - axis]))
    return ends[int(np.argmin(ends[:, 0]))]


def doubled_yaw(box: Any) -> np.ndarray:
    """(cos 2a, sin 2a) for a the world yaw of ``box``'s narrow horizontal axis."""
    half = np.asarray(box.half_extents[:2], dtype=np.float64)
    # The expert's tie-break (experts.SortExpert.grasp_yaw): the x axis unless y is narrower.
    narrow = box.rotation[:, 0 if half[0] <= half[1] else 1]
    doubled = 2.0 * np.arctan2(narrow[1], narrow[0])
    return np.array([np.cos(doubled), np.sin(doubled)], np.float32)


def _label(job: tuple[str, str]) -> tuple[str, np.ndarray, np.ndarray, np.ndarray]:
    from automa_robot.projection import CameraProjector

    path, name = job
    task_env = _worker["env"]
    with open_dataset(Path(path)) as handle:
        group = handle["data"][name]
        states = group["states"][:]
        seed = int(group.attrs["seed"])
        named = json.loads(group.attrs["object_names"])[0]
    episode = task_env.reset(seed)
    if episode.object_names[0] != named:
        raise SystemExit(
            f"{path}: {name}'s seed resets to the {episode.object_names[0]}, not the {named}"
        )
    size = task_env.image_size
    projector = CameraProjector(task_env.env, task_env.camera, size, size)
    sim = task_env.env.sim
    held = np.zeros(len(states), np.int64)
    end_uv = np.zeros((len(states), 2), np.float32)
    object_yaw = np.zeros((len(states), 2), np.float32)
    for step, state in enumerate(states):
        sim.set_state_from_flattened(state)
        sim.forward()
        held[step] = task_env.named_object_held()
        centre = task_env.object_points()[0]
        box = task_env.named_object_box()
        end_uv[step] = end_point(centre, box, projector.project)
        object_yaw[step] = doubled_yaw(box)
    return name, held, end_uv, object_yaw


def turn_left(actions: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """(T, 2) (cos 2d, sin 2d) of the turn d the hand makes before its next close."""
    from grasp_yaw import next_close_yaw

    yaw, target = next_close_yaw(actions, pose)
    doubled = 2.0 * (target - yaw)
    return np.stack([np.cos(doubled), np.sin(doubled)], axis=1).astype(np.float32)


def in_hand(object_yaw: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """(T, 2) doubled yaw of the narrow side less the hand's, from (T, 7) hand poses."""
    from grasp_yaw import hand_yaw

    doubled = np.arctan2(object_yaw[:, 1], object_yaw[:, 0]) - 2.0 * hand_yaw(pose)
    return np.stack([np.cos(doubled), np.sin(doubled)], axis=1).astype(np.float32)


def main(argv: list[str] | None = None) -> int:
    """Copy IN to OUT with the five labels in every demo."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("source", type=Path)
    parser.add_argument("out", type=Path)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args(argv)
    with open_dataset(args.source) as handle:
        meta = read_meta(handle)
        names = demo_names(handle)
    if not meta.task.startswith("sort"):
        raise SystemExit(f"{args.source}: a {meta.task} dataset; these labels are Sort's")
    temp = temp_beside(args.out, ".tmp")
    jobs = [(str(args.source), name) for name in names]
    initargs = (meta.task, meta.robot, meta.image_size, meta.camera)
    try:
        shutil.copyfile(args.source, temp)
        with (
            h5py.File(temp, "r+") as handle,
            ProcessPoolExecutor(args.workers, initializer=_init, initargs=initargs) as pool,
        ):
            held_steps = total = 0
            for done, (name, held, end_uv, object_yaw) in enumerate(
                pool.map(_label, jobs), start=1
            ):
                group = handle["data"][name]
                pose = group["obs/robot0_eef_pose"][:]
                turn = turn_left(group["actions"][:], pose)
                labels = (
                    ("labels/held", held),
                    ("labels/object_end_uv", end_uv),
                    ("labels/turn", turn),
                    ("labels/object_yaw", object_yaw),
                    ("labels/object_yaw_in_hand", in_hand(object_yaw, pose)),
                )
                for key, value in labels:
                    if key in group:
                        del group[key]
                    group.create_dataset(key, data=value)
                held_steps += int(held.sum())
                total += len(held)
                if done % 25 == 0:
                    print(f"{done}/{len(jobs)} demos", flush=True)
        os.replace(temp, args.out)
    finally:
        temp.unlink(missing_ok=True)
    print(f"wrote {args.out}: {len(jobs)} demos, held in {held_steps} of {total} steps")
    return 0


if __name__ == "__main__":
    sys.exit(main())
