"""Training speed with glibc's trim threshold kept (the default) against left at 128 KiB.

`automa_robot.memory.returning_freed_memory` sets glibc's mmap threshold by hand, which
also stops glibc from raising its trim threshold. Left at 128 KiB, every large block freed
at the top of the heap goes back to the system and faults in again on the next
allocation; the rule therefore sets the trim threshold to twice the mmap threshold on
leaving. Two arms train the same hierarchy on the same demos for the same steps, each in
a fresh process, alternating `--repeats` times:
  kept:    the rule as training uses it;
  128k:    the rule without its trim-threshold line (what it did before).
Each reports steps/s and the minor page faults of the process; the ratio of the medians
compares the arms.

    .venv/bin/python bench/bench_allocator.py --data DATASET [--hierarchy HIER] [--demos 100]
        [--steps 300] [--repeats 2]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import tempfile
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from child import run_child  # noqa: E402

from automa_dsl.files import atomic_write_text  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RESULTS = Path(__file__).parent / "results" / "allocator.json"
ARMS = ("kept", "128k")


def train_once(arm: str, data: str, hierarchy: str, demos: int, steps: int) -> dict[str, float]:
    """Train in this process; steps/s and page faults."""
    import automa_robot.memory as memory
    from automa_dsl.loader import load
    from automa_robot.policy_train import RunConfig, config_from_dict, train_policy

    if arm == "128k":
        # The second mallopt call then sets the mmap threshold again, as before the fix.
        memory.M_TRIM_THRESHOLD = memory.M_MMAP_THRESHOLD  # type: ignore[misc]
    config: RunConfig = config_from_dict(
        {
            "data": {"max_demos": demos},
            "train": {"steps": steps, "threads": 2},
            "eval_every": 0,
            "save_every": 0,
        }
    )
    with tempfile.TemporaryDirectory() as out:
        faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        run = train_policy(load(hierarchy), data, config, Path(out) / "run", progress=False)
        faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt - faults
    return {"steps_per_second": run.steps_per_second, "minor_faults": faults}


def measure(arm: str, data: str, hierarchy: str, demos: int, steps: int) -> dict[str, float]:
    """`train_once` in a fresh process, so that neither arm inherits the other's heap."""
    child = ["--child", arm, "--data", data, "--hierarchy", hierarchy]
    return run_child(__file__, [*child, "--demos", str(demos), "--steps", str(steps)])


def main() -> None:
    """Run both arms in turn, print a table and write the JSON results."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True, help="a dataset written by `automa collect`")
    parser.add_argument("--hierarchy", default=str(ROOT / "hierarchies" / "lift.hier"))
    parser.add_argument("--demos", type=int, default=100, help="load only the first N demos")
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--child", choices=ARMS, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        result = train_once(args.child, args.data, args.hierarchy, args.demos, args.steps)
        print(json.dumps(result))
        return
    runs: dict[str, list[dict[str, float]]] = {arm: [] for arm in ARMS}
    for _ in range(args.repeats):
        for arm in ARMS:
            runs[arm].append(measure(arm, args.data, args.hierarchy, args.demos, args.steps))
    print(f"{'arm':<8}{'steps/s (each run)':>26}{'median':>9}{'minor faults (median)':>24}")
    medians = {}
    for arm, rows in runs.items():
        speeds = [row["steps_per_second"] for row in rows]
        medians[arm] = statistics.median(speeds)
        faults = statistics.median(row["minor_faults"] for row in rows)
        listed = ", ".join(f"{speed:.1f}" for speed in speeds)
        print(f"{arm:<8}{listed:>26}{medians[arm]:>9.2f}{faults:>24,.0f}")
    ratio = medians["kept"] / medians["128k"]
    print(f"training speed, kept against 128k: {ratio:.2f}x")
    payload = {
        "data": args.data,
        "hierarchy": args.hierarchy,
        "demos": args.demos,
        "steps": args.steps,
        "cpus": os.cpu_count(),
        "machine": platform.machine(),
        "runs": runs,
        "speed_ratio_kept_over_128k": round(ratio, 2),
    }
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(RESULTS, json.dumps(payload, indent=2) + "\n")
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
