"""Add to a dataset one copy of every demo that names another of its objects, for the modules only.

Usage: python experiments/table2/query_copies.py IN.hdf5 OUT.hdf5 --offset named|absent

On Sort with distractors the localiser learned its training demos' layouts rather than the
named object's looks: on held-out demos the 36,000-step run pointed at the cereal box for
"bread" in whole episodes (16% of bread frames more than 10 px off, against 0.2% on its
training demos; `localiser_errors.py`). In a demo the named object is also the one the hand
goes to, so "the object the arm heads for" fits the labels as well as "the object the
instruction names" does.

Each copy has the frames, actions and recorded state of its demo, but its instruction and
`object` slot name another object on the table (the others in turn, demo by demo), and
`labels/imitate` is 0 at every step. Trained with `data.mistake_steps = "modules"`, a step
that is not imitated teaches every module but the controller, so the copies teach Object
and ObjLoc to find an object the arm is not heading for, and the controller learns from the
real demos only. With `--offset named` a copy's `labels/target_offset` is the offset of the
object it names, so Offset learns from the copies too; with `--offset absent` it is NaN,
which leaves Offset to the real demos, where the hand closes in on the object it measures.

The copies keep their demo's episode seed, so a copy falls on the same side of the
validation split as its demo. Their arrays are HDF5 hard links to the demo's, so OUT is
barely larger than IN. OUT is written beside itself and renamed into place; IN is not
changed.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
from pathlib import Path

import h5py
import numpy as np
from target_offset import DECIMETRES_PER_METRE

from automa_robot.dataset import demo_names, temp_beside

# Recomputed or replaced for the object a copy names; every other array is linked as it is.
RENAMED_LABELS = ("labels/imitate", "labels/target_offset")
NOT_AN_OBJECT = {"bin"}
OFFSETS = ("named", "absent")


def linked_arrays(group: h5py.Group, prefix: str = "") -> list[str]:
    """Every dataset path under ``group``, relative to it."""
    paths: list[str] = []
    for key, value in group.items():
        if isinstance(value, h5py.Group):
            paths.extend(linked_arrays(value, f"{prefix}{key}/"))
        else:
            paths.append(f"{prefix}{key}")
    return paths


def add_copy(data: h5py.Group, source: str, name: str, other: str, offset: str) -> None:
    """Write demo ``name``: demo ``source`` naming ``other`` instead, for the modules only."""
    demo = data[source]
    copy = data.create_group(name)
    for path in linked_arrays(demo):
        if path not in RENAMED_LABELS:
            copy[path] = demo[path]  # a hard link: the same array, stored once
    for key, value in demo.attrs.items():
        copy.attrs[key] = value
    slots = json.loads(demo.attrs["slots"])
    named = slots["object"]
    slots["object"] = other
    copy.attrs["slots"] = json.dumps(slots)
    copy.attrs["instruction"] = str(demo.attrs["instruction"]).replace(named, other)
    copy.attrs["query_copy_of"] = source
    names = json.loads(demo.attrs["object_names"])
    distance = demo["labels/object_pos"][:, names.index(other)] - demo["labels/eef_pos"][:]
    if offset == "absent":
        distance = np.full_like(distance, np.nan)
    copy.create_dataset(
        "labels/target_offset", data=(distance * DECIMETRES_PER_METRE).astype(np.float32)
    )
    copy.create_dataset("labels/imitate", data=np.zeros(len(demo["actions"]), dtype=np.uint8))


def main(source: Path, out: Path, offset: str) -> None:
    """Copy ``source`` to ``out`` with one query copy of each of its demos appended."""
    if offset not in OFFSETS:
        sys.exit(f"--offset must be one of {', '.join(OFFSETS)}, got {offset!r}")
    temp = temp_beside(out, ".tmp")
    try:
        shutil.copyfile(source, temp)
        with h5py.File(temp, "r+") as handle:
            data = handle["data"]
            names = demo_names(handle)
            if any("query_copy_of" in data[n].attrs for n in names):
                sys.exit(f"{source} already holds query copies; pass the dataset without them")
            next_index = int(names[-1].rsplit("_", 1)[1]) + 1
            total = int(data.attrs.get("total", 0))
            for index, name in enumerate(names):
                demo = data[name]
                named = json.loads(demo.attrs["slots"])["object"]
                others = [
                    o
                    for o in json.loads(demo.attrs["object_names"])
                    if o != named and o not in NOT_AN_OBJECT
                ]
                other = others[index % len(others)]
                add_copy(data, name, f"demo_{next_index + index}", other, offset)
                total += int(demo.attrs["num_samples"])
            data.attrs["total"] = total
        os.replace(temp, out)
    finally:
        temp.unlink(missing_ok=True)


if __name__ == "__main__":
    if len(sys.argv) != 5 or sys.argv[3] != "--offset":
        sys.exit("usage: query_copies.py IN.hdf5 OUT.hdf5 --offset named|absent")
    main(Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[4])
