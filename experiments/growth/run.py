"""The growth experiment (the paper's Fig. 9 on the synthetic squares), steps to a fixed accuracy.

    .venv/bin/python experiments/growth/run.py | tee experiments/growth/log.txt   # ~4 min

Trains synthetic_lift from scratch, grows it into synthetic_stack through its reuse plan,
grows that into synthetic_stack_dist, and trains each child from scratch too; as an
ablation, each child is also grown with `Image freeze` (the library's rule) in place of
its `Image finetune`. Every run evaluates on held-out layouts every 25 steps; a parent
trains its whole budget, every other run stops at the threshold. Writes results.json and
results.md into --out (default: next to this file); checkpoints go to a temporary folder.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import platform
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
sys.path.insert(0, str(ROOT))

from compiler.growth import GROWTH_CHAIN, GrowthConfig, StageResult, run_growth  # noqa: E402


def table(results: list[StageResult], config: GrowthConfig) -> str:
    """The README table: steps to the threshold, from scratch against grown."""
    by = {(r.stage, r.start, r.variant): r for r in results}

    def steps(result: StageResult | None) -> str:
        if result is None:
            return "-"
        if result.steps_to_threshold is None:
            return f"not within {result.steps}"
        return str(result.steps_to_threshold)

    lines = [
        "| stage | from scratch | grown from the previous stage | grown, `Image freeze` |",
        "|---|---|---|---|",
    ]
    parent = None
    for stage in GROWTH_CHAIN:
        scratch = by.get((stage, "scratch", "file rules"))
        grown = by.get((stage, parent, "file rules")) if parent else None
        frozen = by.get((stage, parent, "Image freeze")) if parent else None
        lines.append(f"| {stage} | {steps(scratch)} | {steps(grown)} | {steps(frozen)} |")
        parent = stage
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=HERE)
    parser.add_argument("--max-steps", type=int, default=GrowthConfig.max_steps)
    parser.add_argument("--threshold", type=float, default=GrowthConfig.threshold)
    parser.add_argument("--seed", type=int, default=GrowthConfig.seed, help="batch order")
    parser.add_argument("--data-seed", type=int, default=GrowthConfig.data_seed)
    parser.add_argument("--threads", type=int, default=GrowthConfig.threads)
    args = parser.parse_args()
    config = GrowthConfig(
        max_steps=args.max_steps,
        threshold=args.threshold,
        seed=args.seed,
        data_seed=args.data_seed,
        threads=args.threads,
    )
    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="growth-") as workdir:
        results = run_growth(config, ROOT / "hierarchies", Path(workdir), report=print)
    seconds = time.perf_counter() - start
    markdown = table(results, config)
    print()
    print(markdown)
    print(f"total {seconds:.0f} s")
    payload = {
        "config": dataclasses.asdict(config),
        "seconds": round(seconds, 1),
        "machine": {"python": platform.python_version(), "processor": platform.machine()},
        "results": [dataclasses.asdict(r) for r in results],
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "results.json").write_text(json.dumps(payload, indent=2) + "\n")
    (args.out / "results.md").write_text(markdown)
    return 0


if __name__ == "__main__":
    sys.exit(main())
