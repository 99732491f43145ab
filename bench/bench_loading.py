"""Memory of loading a robot dataset for training: peak RSS against the images' own bytes.

Two arms load the same dataset, each in a fresh process, one after the other:
  glibc:    the C allocator's defaults (its mmap threshold grows to the first freed block);
  returned: `automa_robot.memory.returning_freed_memory`, which training uses.
Each reports the peak resident set (`ru_maxrss`), the resident set once loaded, and the
bytes of the image arrays it holds; the ratios to those bytes compare the arms.

    .venv/bin/python bench/bench_loading.py [--data DATASET] [--hierarchy HIER] [--demos 60]

Without --data it collects `--demos` Lift demos at 128 px into a temporary directory.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from automa_dsl.files import atomic_write_text  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RESULTS = Path(__file__).parent / "results" / "loading.json"


def _resident_gb() -> float:
    with open("/proc/self/status", encoding="ascii") as status:
        for line in status:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1e6
    return float("nan")


def load_once(data: str, hierarchy_path: str, arm: str, max_demos: int | None) -> dict[str, float]:
    """Load `data` for the hierarchy's plan in this process; memory and seconds."""
    import automa_robot.memory as memory
    import automa_robot.policy_data as policy_data
    from automa_dsl.loader import load
    from compiler.lower import lower

    if arm == "glibc":
        memory._glibc = lambda: None  # type: ignore[assignment]  # the rule then does nothing
    hierarchy = load(hierarchy_path)
    before = _resident_gb()
    started = time.perf_counter()
    source = policy_data.RobotSource(
        data, hierarchy, lower(hierarchy), val_fraction=0.1, max_demos=max_demos
    )
    seconds = time.perf_counter() - started
    images = sum(
        value.nbytes
        for demos in (source.training(), source.held_out())
        for value in demos.observations.values()
        if value.dtype.name == "uint8"
    )
    return {
        "seconds": seconds,
        "images_gb": images / 1e9,
        "before_gb": before,
        "peak_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6,
        "loaded_gb": _resident_gb(),
    }


def measure(data: str, hierarchy: str, arm: str, max_demos: int | None) -> dict[str, float]:
    """`load_once` in a fresh process, so that neither arm inherits the other's heap."""
    limit = [] if max_demos is None else ["--max-demos", str(max_demos)]
    done = subprocess.run(
        [sys.executable, __file__, "--child", arm, "--data", data, "--hierarchy", hierarchy]
        + limit,
        capture_output=True,
        text=True,
        check=True,
        cwd=ROOT,
    )
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    """Run both arms, print a table and write the JSON results."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", help="a dataset written by `automa collect`")
    parser.add_argument("--hierarchy", default=str(ROOT / "hierarchies" / "lift.hier"))
    parser.add_argument("--demos", type=int, default=60, help="Lift demos to collect")
    parser.add_argument("--max-demos", type=int, help="load only the first N demos of --data")
    parser.add_argument("--child", choices=["glibc", "returned"], help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(load_once(args.data, args.hierarchy, args.child, args.max_demos)))
        return
    with tempfile.TemporaryDirectory() as scratch:
        data = args.data
        if data is None:
            from automa_robot.collect import CollectConfig, collect

            data = str(Path(scratch) / "lift.hdf5")
            collect(CollectConfig(task="lift", out=Path(data), demos=args.demos, image_size=128))
        rows = {
            arm: measure(data, args.hierarchy, arm, args.max_demos) for arm in ("glibc", "returned")
        }
    print(f"{'arm':<10}{'images GB':>11}{'peak GB':>9}{'loaded GB':>11}{'peak/images':>13}{'s':>7}")
    for arm, row in rows.items():
        held = row["peak_gb"] - row["before_gb"]
        row["peak_over_images"] = round(held / row["images_gb"], 2)
        print(
            f"{arm:<10}{row['images_gb']:>11.2f}{row['peak_gb']:>9.2f}{row['loaded_gb']:>11.2f}"
            f"{row['peak_over_images']:>13.2f}{row['seconds']:>7.1f}"
        )
    ratio = rows["glibc"]["peak_over_images"] / rows["returned"]["peak_over_images"]
    print(f"peak above the start, glibc against returned: {ratio:.2f}x")
    payload = {
        "data": args.data or f"{args.demos} Lift demos, 128 px",
        "max_demos": args.max_demos,
        "hierarchy": args.hierarchy,
        "cpus": os.cpu_count(),
        "machine": platform.machine(),
        "rows": rows,
        "peak_ratio": round(ratio, 2),
    }
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(RESULTS, json.dumps(payload, indent=2) + "\n")
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
