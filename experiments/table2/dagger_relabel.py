"""Relabel a dataset's DAgger demos with the state-reactive expert as it is now.

    python experiments/table2/dagger_relabel.py IN.hdf5 OUT.hdf5

The DAgger demos (those naming a `policy`) get new `actions` and `labels/imitate` from their
stored states (`automa_robot.dagger.relabel_episode`); the expert demos are copied as they
are. OUT is written beside itself and renamed into place.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("source", type=Path)
    parser.add_argument("out", type=Path)
    args = parser.parse_args()
    import h5py
    import numpy as np
    from tqdm import tqdm

    from automa_robot.dagger import relabel_episode
    from automa_robot.dataset import DatasetError, open_dataset, read_meta, temp_beside
    from automa_robot.tasks import TaskEnv

    if args.out.resolve() == args.source.resolve():
        sys.exit("dagger_relabel: OUT must differ from IN; the source is kept as it is")
    try:
        with open_dataset(args.source) as handle:
            meta = read_meta(handle)
    except DatasetError as error:
        sys.exit(f"dagger_relabel: {error}")
    temp = temp_beside(args.out, ".relabel")
    changed = []
    try:
        shutil.copyfile(args.source, temp)
        task_env = TaskEnv(meta.task, meta.robot, meta.image_size, meta.camera)
        with h5py.File(temp, "r+") as handle:
            data = handle["data"]
            names = [n for n in data if "policy" in data[n].attrs]
            for name in tqdm(names, unit="demo"):
                group = data[name]
                actions, imitate = relabel_episode(
                    task_env,
                    int(group.attrs["seed"]),
                    group["states"][:],
                    group["obs/robot0_gripper_qpos"][:],
                )
                changed.append(float(np.abs(actions - group["actions"][:]).mean()))
                group["actions"][...] = actions
                group["labels/imitate"][...] = imitate
        task_env.close()
        os.replace(temp, args.out)
    finally:
        temp.unlink(missing_ok=True)
    print(
        f"{args.out}: relabelled {len(changed)} DAgger demos; mean |change| of an action entry "
        f"{np.mean(changed) if changed else 0.0:.3f}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
