"""Add a `labels/target_offset` field to a dataset: where the named object is from the hand.

Usage: python experiments/table2/target_offset.py IN.hdf5 OUT.hdf5

The label is taken from the recorded robot data alone: at each step, the named object's
position (`labels/object_pos` of the object the demo's `object` slot names) minus the
hand's (`labels/eef_pos`), in the world frame, in decimetres. Decimetres keep the targets
near 1, so the module's mean squared error weighs a centimetre as 0.01 beside the other
terms; metres would make it 100 times smaller. A hierarchy reads it with
`field(target_offset)`, as a module that must tell from the image how far, and which way,
the hand still has to go: the quantity a grasp that closes a centimetre beside the object
gets wrong. OUT is written beside itself and renamed into place; IN is not changed.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import h5py
import numpy as np
from label_field import add_label

DECIMETRES_PER_METRE = 10.0


def target_offset(demo: h5py.Group) -> np.ndarray:
    """(T, 3) object-minus-hand offset in decimetres for one demo group."""
    names = json.loads(demo.attrs["object_names"])
    named = json.loads(demo.attrs["slots"])["object"]
    objects = demo["labels/object_pos"][:]
    hand = demo["labels/eef_pos"][:]
    offset = objects[:, names.index(named)] - hand
    return (offset * DECIMETRES_PER_METRE).astype(np.float32)


def main(source: Path, out: Path) -> None:
    """Copy ``source`` to ``out`` with `labels/target_offset` in every demo."""
    add_label(source, out, "target_offset", target_offset)


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit("usage: target_offset.py IN.hdf5 OUT.hdf5")
    main(Path(sys.argv[1]), Path(sys.argv[2]))
