"""How long a dataset's demos wait before they close the gripper on the object they pick.

    python experiments/table2/close_wait.py data/stack_dist300.hdf5 data/stack_dist300-noise.hdf5

For each demo, two waits before the expert's first learnt close command (a deliberate miss's
close, with `labels/imitate` 0, does not count):
- *near*: the steps from the hand's first pass within 2 cm of the centre of the object it
  picks (object 0) to the close;
- *still*: the steps just before the close in which the hand moved less than 1 mm, open and
  at rest. Its camera frames hardly differ, so the moment to close is not in them.
A long wait is what a policy learns to copy. With several kinds of object picked (Sort), each
kind gets its own line too.
"""

from __future__ import annotations

import json
import sys
from collections import defaultdict

import h5py
import numpy as np

NEAR_M = 0.02
STILL_M = 0.001


def _first_learnt_close(group: h5py.Group) -> int:
    closing = group["actions"][:, -1] > 0
    if "labels/imitate" in group:
        closing &= group["labels/imitate"][:].astype(bool)
    return int(np.argmax(closing))


def waits(path: str) -> dict[str, list[tuple[int, int]]]:
    """Per object picked, each demo's (near, still) open steps before the first learnt close."""
    found: dict[str, list[tuple[int, int]]] = defaultdict(list)
    with h5py.File(path, "r") as handle:
        for name in handle["data"]:
            if not name.startswith("demo_"):
                continue
            group = handle["data"][name]
            hand = group["labels/eef_pos"][:]
            cube = group["labels/object_pos"][:, 0]
            first_close = _first_learnt_close(group)
            near = np.flatnonzero(np.linalg.norm(hand - cube, axis=1)[:first_close] < NEAR_M)
            near_wait = first_close - int(near[0]) if len(near) else 0
            moves = np.linalg.norm(np.diff(hand[: first_close + 1], axis=0), axis=1)
            moving = np.flatnonzero(moves >= STILL_M)
            still_wait = len(moves) - 1 - int(moving[-1]) if len(moving) else len(moves)
            picked = json.loads(group.attrs["object_names"])[0]
            found[picked].append((near_wait, still_wait))
    return found


def main(paths: list[str]) -> None:
    """Print each dataset's median and mean waits."""
    for path in paths:
        by_object = waits(path)
        every = [wait for object_waits in by_object.values() for wait in object_waits]
        print(f"{path}: {_summary(every)}")
        if len(by_object) > 1:
            for picked, object_waits in sorted(by_object.items()):
                print(f"  {picked}: {_summary(object_waits)}")


def _summary(demo_waits: list[tuple[int, int]]) -> str:
    near, still = np.array(demo_waits).T
    return (
        f"{len(near)} demos, near wait median {np.median(near):.1f}, mean {np.mean(near):.1f}; "
        f"still wait median {np.median(still):.1f}, mean {np.mean(still):.1f}"
    )


if __name__ == "__main__":
    main(sys.argv[1:])
