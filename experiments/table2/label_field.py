"""Copy a dataset with one more per-step label in every demo, for `field(KEY)` to read."""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable
from pathlib import Path

import h5py
import numpy as np

from automa_robot.dataset import temp_beside


def add_label(
    source: Path, out: Path, key: str, label_of: Callable[[h5py.Group], np.ndarray]
) -> None:
    """Copy ``source`` to ``out`` with `labels/<key>` = ``label_of(demo)`` in every demo.

    OUT is built beside itself and renamed into place, so a failure leaves no half-written
    file; IN is not changed, and OUT may be IN's own path (the label is then replaced).
    """
    temp = temp_beside(out, ".tmp")
    try:
        shutil.copyfile(source, temp)
        with h5py.File(temp, "r+") as data_file:
            for demo in data_file["data"].values():
                label = label_of(demo)
                if f"labels/{key}" in demo:
                    del demo[f"labels/{key}"]
                demo.create_dataset(f"labels/{key}", data=label)
        os.replace(temp, out)
    finally:
        temp.unlink(missing_ok=True)
