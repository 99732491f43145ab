"""Memory of loading a robot dataset for training: peak RSS against the images' own bytes.

Three arms load the same dataset, each in a fresh process, one after the other:
  glibc:    the C allocator's defaults (its mmap threshold grows to the first freed block);
  returned: `automa_robot.memory.returning_freed_memory`, which training uses;
  disk:     the same, with the images in mapped temporary files (`data.images = "disk"`).
Each reports the peak resident set (`ru_maxrss`), the resident set once loaded, the peak of
its anonymous memory (what the kernel cannot page out to a file; sampled every 5 ms), and
the bytes of the image arrays it holds; the ratios to those bytes compare the arms. Each also
times gathering random batches of 64 images, as training does, against the memory arm.

    .venv/bin/python bench/bench_loading.py [--data DATASET] [--hierarchy HIER] [--demos 60]

Without --data it collects `--demos` Lift demos at 128 px into a temporary directory.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import tempfile
import threading
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from child import run_child  # noqa: E402

from automa_dsl.files import atomic_write_text  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RESULTS = Path(__file__).parent / "results" / "loading.json"
ARMS = ("glibc", "returned", "disk")


def _resident_gb(field: str = "VmRSS") -> float:
    with open("/proc/self/status", encoding="ascii") as status:
        for line in status:
            if line.startswith(f"{field}:"):
                return int(line.split()[1]) / 1e6
    return float("nan")


class _AnonymousPeak:
    """The largest RssAnon seen while active, polled from a thread."""

    def __init__(self) -> None:
        self.peak = 0.0
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._poll, daemon=True)

    def _poll(self) -> None:
        while not self._done.wait(0.005):
            self.peak = max(self.peak, _resident_gb("RssAnon"))

    def __enter__(self) -> _AnonymousPeak:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._done.set()
        self._thread.join()
        self.peak = max(self.peak, _resident_gb("RssAnon"))


def _batch_ms(images: object, batches: int = 200, size: int = 64) -> float:
    """Milliseconds to gather one random batch of images, as training does."""
    import numpy as np

    array = np.asarray(images)
    rng = np.random.default_rng(0)
    started = time.perf_counter()
    for _ in range(batches):
        np.ascontiguousarray(array[np.sort(rng.integers(0, len(array), size))])
    return (time.perf_counter() - started) / batches * 1e3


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
    before_anonymous = _resident_gb("RssAnon")
    started = time.perf_counter()
    images_at = "disk" if arm == "disk" else "memory"
    with _AnonymousPeak() as anonymous:
        source = policy_data.RobotSource(
            data,
            hierarchy,
            lower(hierarchy),
            val_fraction=0.1,
            max_demos=max_demos,
            images=images_at,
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
        "before_anonymous_gb": before_anonymous,
        "peak_anonymous_gb": anonymous.peak,
        "batch_ms": _batch_ms(source.training().observations["Image"]),
    }


def measure(data: str, hierarchy: str, arm: str, max_demos: int | None) -> dict[str, float]:
    """`load_once` in a fresh process, so that neither arm inherits the other's heap."""
    limit = [] if max_demos is None else ["--max-demos", str(max_demos)]
    return run_child(__file__, ["--child", arm, "--data", data, "--hierarchy", hierarchy, *limit])


def main() -> None:
    """Run both arms, print a table and write the JSON results."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", help="a dataset written by `automa collect`")
    parser.add_argument("--hierarchy", default=str(ROOT / "hierarchies" / "lift.hier"))
    parser.add_argument("--demos", type=int, default=60, help="Lift demos to collect")
    parser.add_argument("--max-demos", type=int, help="load only the first N demos of --data")
    parser.add_argument("--child", choices=ARMS, help=argparse.SUPPRESS)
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
        rows = {arm: measure(data, args.hierarchy, arm, args.max_demos) for arm in ARMS}
    print(
        f"{'arm':<10}{'images GB':>11}{'peak GB':>9}{'loaded GB':>11}{'peak/images':>13}"
        f"{'anon/images':>13}{'batch ms':>10}{'s':>7}"
    )
    for arm, row in rows.items():
        held = row["peak_gb"] - row["before_gb"]
        row["peak_over_images"] = round(held / row["images_gb"], 2)
        row["anonymous_over_images"] = round(
            (row["peak_anonymous_gb"] - row["before_anonymous_gb"]) / row["images_gb"], 2
        )
        print(
            f"{arm:<10}{row['images_gb']:>11.2f}{row['peak_gb']:>9.2f}{row['loaded_gb']:>11.2f}"
            f"{row['peak_over_images']:>13.2f}{row['anonymous_over_images']:>13.2f}"
            f"{row['batch_ms']:>10.2f}{row['seconds']:>7.1f}"
        )
    ratio = rows["glibc"]["peak_over_images"] / rows["returned"]["peak_over_images"]
    print(f"peak above the start, glibc against returned: {ratio:.2f}x")
    batches = rows["disk"]["batch_ms"] / rows["returned"]["batch_ms"]
    print(
        "anonymous peak above the start, in the images' bytes: "
        f"{rows['returned']['anonymous_over_images']:.2f} in memory, "
        f"{rows['disk']['anonymous_over_images']:.2f} on disk; batch time, disk/memory: "
        f"{batches:.2f}x"
    )
    payload = {
        "data": args.data or f"{args.demos} Lift demos, 128 px",
        "max_demos": args.max_demos,
        "hierarchy": args.hierarchy,
        "cpus": os.cpu_count(),
        "machine": platform.machine(),
        "rows": rows,
        "peak_ratio": round(ratio, 2),
        "batch_time_ratio_disk_over_memory": round(batches, 2),
    }
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(RESULTS, json.dumps(payload, indent=2) + "\n")
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
