"""`automa label`: targets follow the hierarchy's label expressions; --corrupt corrupts."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np

from automa_robot.dataset import demo_names

AUTOMA = [str(Path(sys.executable).with_name("automa"))]
HIER = Path(__file__).resolve().parents[2] / "hierarchies" / "sort_dist.hier"


def label(dataset: Path, out: Path, *extra: str) -> subprocess.CompletedProcess:
    command = AUTOMA + ["label", str(dataset), "--hierarchy", str(HIER), "-o", str(out), *extra]
    return subprocess.run(command, capture_output=True, text=True, timeout=120)


def test_sim_labels_follow_the_expressions(datasets, tmp_path):
    out = tmp_path / "labels.h5"
    result = label(datasets["sort_dist"], out)
    assert result.returncode == 0, result.stderr
    with h5py.File(datasets["sort_dist"], "r") as data, h5py.File(out, "r") as labels:
        for name in demo_names(data):
            demo = data["data"][name]
            slots = json.loads(demo.attrs["slots"])
            objects = json.loads(demo.attrs["object_names"])
            group = labels[name]
            classes = json.loads(group["Object"].attrs["classes"])
            assert (group["Object/target"][:] == classes.index(slots["object"])).all()
            k = objects.index(slots["object"])
            np.testing.assert_array_equal(group["ObjLoc/target"][:], demo["labels/object_uv"][:, k])
            np.testing.assert_array_equal(
                group["ObjLoc/mask"][:], demo["labels/object_visible"][:, k]
            )
            np.testing.assert_array_equal(group["CTRL/target"][:], demo["actions"][:])
            assert group["Arm/target"].shape[1] == 7
            assert not group["Object/corrupted"][:].any()


def test_corrupt_replaces_or_drops_about_p(datasets, tmp_path):
    out = tmp_path / "noisy.h5"
    result = label(datasets["sort_dist"], out, "--corrupt", "0.4", "--seed", "3")
    assert result.returncode == 0, result.stderr
    with h5py.File(datasets["sort_dist"], "r") as data, h5py.File(out, "r") as labels:
        hit = changed = total = 0
        for name in demo_names(data):
            slots = json.loads(data["data"][name].attrs["slots"])
            group = labels[name]["Object"]
            truth = json.loads(group.attrs["classes"]).index(slots["object"])
            corrupted = group["corrupted"][:]
            wrong = (group["target"][:] != truth) | ~group["mask"][:]
            assert (wrong == corrupted).all(), "exactly the corrupted steps are wrong or dropped"
            hit += int(corrupted.sum())
            changed += int((group["target"][:] != truth).sum())
            total += len(corrupted)
    assert 0.3 < hit / total < 0.5
    assert changed > 0


def test_bad_hierarchy_binding_is_one_line(datasets, tmp_path):
    stack = HIER.with_name("stack.hier")
    command = AUTOMA + [
        "label",
        str(datasets["sort_dist"]),
        "--hierarchy",
        str(stack),
        "-o",
        str(tmp_path / "x.h5"),
    ]
    result = subprocess.run(command, capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1 and "E50" in result.stderr
    assert not (tmp_path / "x.h5").exists()
