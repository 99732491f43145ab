"""The automa robot dataset: robomimic's HDF5 layout plus per-step labels, written atomically.

Layout (robomimic-compatible):
  data/                         attrs: env_args (JSON), total, automa_format, task, robot,
                                       camera, image_size, uv_convention
  data/demo_<i>/                attrs: num_samples, instruction, slots (JSON),
                                       object_names (JSON), seed, episode
  data/demo_<i>/obs/<key>       (T, ...) e.g. agentview_image (T, H, W, 3) uint8, and
                                robot0_eef_pose (T, 7): eef site position, axis-angle, opening
  data/demo_<i>/actions         (T, A)   states (T, S)   rewards (T,)   dones (T,)
  data/demo_<i>/labels/object_uv      (T, K, 2) float32, (u, v) = (column, row) pixels
  data/demo_<i>/labels/object_visible (T, K) bool, in frame and not occluded
  data/demo_<i>/labels/object_pos     (T, K, 3) world metres
  data/demo_<i>/labels/eef_pos, eef_quat (x, y, z, w), eef_uv, eef_visible: the eef site
  data/demo_<i>/labels/held           (T,) int64, 1 while both finger pads touch the named
                                      object (read as `category(empty, held) ~ field(held)`)
Object k of a demo is ``object_names[k]``; slot values name objects (e.g. top = "red").
"""

from __future__ import annotations

import json
import os
import re
import tempfile
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from automa_robot.episode import Demo

FORMAT = "automa-robot-dataset/1"
UV_CONVENTION = "u=column,v=row; pixels; pixel centres at integers; row 0 at the top"
DEMO_NAME = re.compile(r"^demo_(\d+)$")


class DatasetError(Exception):
    """A file that is missing, unreadable or not an automa dataset."""


@dataclass(frozen=True)
class DatasetMeta:
    """The dataset-wide settings every demo in a file shares."""

    task: str
    robot: str
    camera: str
    image_size: int
    env_args: dict[str, Any]
    action_noise: float = 0.0  # the drift executed actions carried; ``actions`` are the expert's
    mistakes: float = 0.0  # share of episodes with a deliberate miss (``labels/imitate``)
    grasp_turn: str = "mesh"  # Sort's expert's rule for the yaw it grasps at
    turn_mistakes: float = 0.0  # share of Sort episodes whose first approach turns short
    turn_first: bool = False  # Sort's expert turned to its grasp yaw in place before moving
    top_mistakes: float = 0.0  # share of Sort episodes whose first descent lands on the top
    open_low: bool = False  # Sort's deliberate miss opened where it closed, before rising
    grasp_jitter: float = 0.0  # share of Sort episodes whose first grasp closed off-centre

    def as_attrs(self) -> dict[str, Any]:
        """The ``data`` group's attributes for this meta."""
        return {
            "env_args": json.dumps(self.env_args),
            "automa_format": FORMAT,
            "task": self.task,
            "robot": self.robot,
            "camera": self.camera,
            "image_size": self.image_size,
            "uv_convention": UV_CONVENTION,
            "action_noise": self.action_noise,
            "mistakes": self.mistakes,
            "grasp_turn": self.grasp_turn,
            "turn_mistakes": self.turn_mistakes,
            "turn_first": self.turn_first,
            "top_mistakes": self.top_mistakes,
            "open_low": self.open_low,
            "grasp_jitter": self.grasp_jitter,
        }


def fsync_path(path: Path) -> None:
    """Flush ``path``'s contents to disk, so a rename after it cannot expose a torn file."""
    with open(path, "rb") as handle:
        os.fsync(handle.fileno())


def temp_beside(path: Path, suffix: str) -> Path:
    """A new empty file beside ``path`` to build a replacement in, with plain-open permissions."""
    handle, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
    os.close(handle)
    # mkstemp makes the file private; give it the permissions a plain open() would.
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(name, 0o666 & ~umask)
    return Path(name)


def _write_demo_group(group: Any, demo: Demo) -> None:
    for key, array in demo.arrays.items():
        image = array.ndim == 4 and array.dtype == np.uint8
        # Flat-shaded renders compress several-fold; chunk per frame so readers can seek.
        options = {"compression": "gzip", "compression_opts": 4, "chunks": (1, *array.shape[1:])}
        group.create_dataset(key, data=array, **(options if image else {}))
    group.attrs["num_samples"] = demo.num_samples
    group.attrs["instruction"] = demo.episode.instruction
    group.attrs["slots"] = json.dumps(demo.episode.slots)
    group.attrs["object_names"] = json.dumps(demo.episode.object_names)
    group.attrs["seed"] = demo.episode.seed
    group.attrs["episode"] = int(demo.episode.extra.get("episode", demo.episode.seed))
    # A DAgger episode names the policy that drove it and whether that policy succeeded.
    for key in ("policy", "policy_success"):
        if key in demo.episode.extra:
            group.attrs[key] = demo.episode.extra[key]


def write_demo_file(path: Path, demo: Demo, meta: DatasetMeta) -> None:
    """Write one demo as a complete single-demo dataset at ``path``, atomically."""
    import h5py

    temp = temp_beside(path, ".tmp")
    try:
        with h5py.File(temp, "w") as handle:
            data = handle.create_group("data")
            data.attrs.update(meta.as_attrs())
            data.attrs["total"] = demo.num_samples
            _write_demo_group(data.create_group("demo_0"), demo)
        fsync_path(temp)
        os.replace(temp, path)
    finally:
        temp.unlink(missing_ok=True)


def open_dataset(path: Path, mode: str = "r") -> Any:
    """Open ``path`` as an automa dataset; DatasetError (one line) if it is not one."""
    import h5py

    if not path.exists():
        raise DatasetError(f"{path}: no such file")
    try:
        handle = h5py.File(path, mode)
    except OSError as error:
        raise DatasetError(f"{path}: not a readable HDF5 file ({_short(error)})") from None
    try:
        data = handle["data"]
        if data.attrs.get("automa_format") != FORMAT:
            raise KeyError
    except KeyError:
        handle.close()
        raise DatasetError(
            f"{path}: not an automa dataset (no data/ group with automa_format={FORMAT!r})"
        ) from None
    return handle


def _short(error: Exception) -> str:
    return str(error).split("(")[0].strip().rstrip(",") or type(error).__name__


def read_meta(handle: Any) -> DatasetMeta:
    """The dataset-wide settings of an open dataset."""
    attrs = handle["data"].attrs
    return DatasetMeta(
        task=str(attrs["task"]),
        robot=str(attrs["robot"]),
        camera=str(attrs["camera"]),
        image_size=int(attrs["image_size"]),
        env_args=json.loads(attrs["env_args"]),
        # Files written before the setting existed were collected without noise.
        action_noise=float(attrs.get("action_noise", 0.0)),
        mistakes=float(attrs.get("mistakes", 0.0)),
        grasp_turn=str(attrs.get("grasp_turn", "mesh")),
        turn_mistakes=float(attrs.get("turn_mistakes", 0.0)),
        turn_first=bool(attrs.get("turn_first", False)),
        top_mistakes=float(attrs.get("top_mistakes", 0.0)),
        open_low=bool(attrs.get("open_low", False)),
        grasp_jitter=float(attrs.get("grasp_jitter", 0.0)),
    )


def demo_names(handle: Any) -> list[str]:
    """The demo group names in index order (demo_0, demo_1, ... demo_10)."""
    names = [n for n in handle["data"] if DEMO_NAME.match(n)]
    return sorted(names, key=lambda n: int(n.rsplit("_", 1)[1]))


def stored_episodes(path: Path) -> set[int]:
    """Episode indices already in the dataset at ``path`` (empty if it does not exist)."""
    if not path.exists():
        return set()
    with open_dataset(path) as handle:
        data = handle["data"]
        return {int(data[name].attrs["episode"]) for name in demo_names(handle)}


def merge_parts(out: Path, parts: Iterable[Path], meta: DatasetMeta, limit: int) -> int:
    """Append single-demo files to ``out`` (up to ``limit`` demos in all), atomically.

    The new file is built beside ``out`` and renamed over it, so ``out`` is always either
    the old or the new complete file. Parts whose episode is already present are skipped,
    which makes a merge interrupted after the rename safe to repeat. Returns the demo count.
    """
    import shutil

    import h5py

    parts = list(parts)
    temp = temp_beside(out, ".merge")
    try:
        if out.exists():
            shutil.copyfile(out, temp)
            mode = "r+"
        else:
            mode = "w"
        with h5py.File(temp, mode) as handle:
            if mode == "w":
                handle.create_group("data").attrs.update(meta.as_attrs())
            data = handle["data"]
            names = demo_names(handle)
            present = {int(data[n].attrs["episode"]) for n in names}
            count = len(names)
            total = sum(int(data[n].attrs["num_samples"]) for n in names)
            for part in sorted(parts, key=_episode_of_part):
                if count >= limit:
                    break
                with h5py.File(part, "r") as source:
                    group = source["data/demo_0"]
                    if int(group.attrs["episode"]) in present:
                        continue
                    source.copy(group, data, name=f"demo_{count}")
                    present.add(int(group.attrs["episode"]))
                    total += int(group.attrs["num_samples"])
                    count += 1
            data.attrs["total"] = total
        fsync_path(temp)
        os.replace(temp, out)
    finally:
        temp.unlink(missing_ok=True)
    return count


def _episode_of_part(path: Path) -> int:
    match = re.search(r"(\d+)", path.stem)
    return int(match.group(1)) if match else 0


def summarise(path: Path) -> dict[str, Any]:
    """A JSON-able summary: settings, demo count, steps, keys, instructions and slot values."""
    try:
        return _summarise(path)
    except (OSError, KeyError, ValueError, RuntimeError) as error:
        raise DatasetError(f"{path}: damaged or incomplete dataset ({_short(error)})") from None


def _summarise(path: Path) -> dict[str, Any]:
    with open_dataset(path) as handle:
        meta = read_meta(handle)
        data = handle["data"]
        names = demo_names(handle)
        lengths = [int(data[n].attrs["num_samples"]) for n in names]
        instructions: dict[str, int] = {}
        slot_values: dict[str, set[str]] = {}
        driven: dict[str, list[bool]] = {}  # DAgger demos: policy -> whether each succeeded
        for name in names:
            attrs = data[name].attrs
            if "policy" in attrs:
                driven.setdefault(str(attrs["policy"]), []).append(bool(attrs["policy_success"]))
            text = str(attrs["instruction"])
            instructions[text] = instructions.get(text, 0) + 1
            for slot, value in json.loads(attrs["slots"]).items():
                slot_values.setdefault(slot, set()).add(str(value))
        keys: dict[str, dict[str, Any]] = {}
        if names:
            first = data[names[0]]
            first.visititems(
                lambda key, item: (
                    keys.__setitem__(key, {"shape": list(item.shape[1:]), "dtype": str(item.dtype)})
                    if hasattr(item, "shape")
                    else None
                )
            )
        return {
            "path": str(path),
            "task": meta.task,
            "robot": meta.robot,
            "camera": meta.camera,
            "image_size": meta.image_size,
            "action_noise": meta.action_noise,
            "mistakes": meta.mistakes,
            "grasp_turn": meta.grasp_turn,
            "turn_mistakes": meta.turn_mistakes,
            "turn_first": meta.turn_first,
            "top_mistakes": meta.top_mistakes,
            "open_low": meta.open_low,
            "grasp_jitter": meta.grasp_jitter,
            "env_name": meta.env_args.get("env_name"),
            "demos": len(names),
            "total_steps": int(data.attrs.get("total", sum(lengths))),
            "steps_per_demo": {
                "mean": float(np.mean(lengths)) if lengths else 0.0,
                "min": min(lengths, default=0),
                "max": max(lengths, default=0),
            },
            "keys": keys,
            "instructions": len(instructions),
            "slot_values": {k: sorted(v) for k, v in sorted(slot_values.items())},
            "uv_convention": str(data.attrs.get("uv_convention", "")),
            "dagger": {
                policy: {"demos": len(outcomes), "policy_successes": sum(outcomes)}
                for policy, outcomes in driven.items()
            },
        }
