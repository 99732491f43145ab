"""How long a dataset's demos wait with the gripper open beside the cube before they close.

    python experiments/table2/close_wait.py data/stack_dist300.hdf5 data/stack_dist300-noise.hdf5

For each demo: the steps from the hand's first pass within 2 cm of the cube it picks (object 0)
to the expert's first close command. A long wait is what a policy learns to copy.
"""

from __future__ import annotations

import sys

import h5py
import numpy as np

NEAR_M = 0.02


def waits(path: str) -> list[int]:
    """Per demo, the open-gripper steps spent within NEAR_M of the cube before the first close."""
    found = []
    with h5py.File(path, "r") as handle:
        for name in handle["data"]:
            if not name.startswith("demo_"):
                continue
            group = handle["data"][name]
            hand = group["labels/eef_pos"][:]
            cube = group["labels/object_pos"][:, 0]
            first_close = int(np.argmax(group["actions"][:, -1] > 0))
            near = np.flatnonzero(np.linalg.norm(hand - cube, axis=1)[:first_close] < NEAR_M)
            found.append(first_close - int(near[0]) if len(near) else 0)
    return found


def main(paths: list[str]) -> None:
    """Print each dataset's median and mean wait."""
    for path in paths:
        steps = waits(path)
        median, mean = np.median(steps), np.mean(steps)
        print(f"{path}: {len(steps)} demos, wait median {median:.1f}, mean {mean:.1f}")


if __name__ == "__main__":
    main(sys.argv[1:])
