"""The synthetic task: AutoMA's losses and masks against the ModAttn-style baseline.

Every variant trains the same model on the same fixed, small training set (held-out
layouts for evaluation, 3 distractors), with the same step budget and seed. Prints a
table and writes bench/results/synthetic.json.

    .venv/bin/python bench/bench_synthetic.py                 # 300 steps, seeds 0 1 2
    .venv/bin/python bench/bench_synthetic.py --steps 1000 --seeds 0
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
from dataclasses import asdict, replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from automa_dsl.files import atomic_write_text  # noqa: E402
from compiler.synthetic import SyntheticRun, train_and_evaluate  # noqa: E402

VARIANTS: dict[str, dict[str, object]] = {
    "AutoMA hard (L_h + L_sub)": {"mask_mode": "hard"},
    "AutoMA soft (L_h + L_sub)": {"mask_mode": "soft"},
    "hard, L_sub only": {"mask_mode": "hard", "hierarchy_loss": False},
    "ModAttn none (action only)": {
        "mask_mode": "none",
        "hierarchy_loss": False,
        "subtask_loss": False,
    },
}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--train-size", type=int, default=512)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--variants", nargs="+", choices=list(VARIANTS), default=list(VARIANTS))
    parser.add_argument("--out", default=str(ROOT / "bench" / "results" / "synthetic.json"))
    args = parser.parse_args()

    rows = []
    for name in args.variants:
        for seed in args.seeds:
            run = replace(
                SyntheticRun(),
                steps=args.steps,
                train_size=args.train_size,
                seed=seed,
                threads=args.threads,
                **VARIANTS[name],  # type: ignore[arg-type]
            )
            metrics = train_and_evaluate(run)
            rows.append({"variant": name, "seed": seed, "run": asdict(run), "metrics": metrics})
            print(_row(name, seed, metrics), flush=True)

    print()
    print(f"{'variant':<28} {'action px':>14} {'within 3 px':>12} {'attn on target':>15}")
    summary = {}
    for name in args.variants:
        runs = [r["metrics"] for r in rows if r["variant"] == name]
        px = [m["action_px"] for m in runs]
        within = [m["action_within_3px"] for m in runs]
        attention = [m["attention_on_target/ObjLoc"] for m in runs]
        summary[name] = {
            "action_px_mean": statistics.mean(px),
            "action_px_min": min(px),
            "action_px_max": max(px),
            "within_3px_mean": statistics.mean(within),
            "attention_on_target_mean": statistics.mean(attention),
        }
        spread = f"{min(px):.1f}-{max(px):.1f}" if len(px) > 1 else f"{px[0]:.2f}"
        print(
            f"{name:<28} {spread:>14} {statistics.mean(within):>11.0%} "
            f"{statistics.mean(attention):>15.2f}"
        )
    report = {
        "benchmark": "synthetic",
        "machine": {"python": platform.python_version(), "processor": platform.machine()},
        "steps": args.steps,
        "train_size": args.train_size,
        "seeds": args.seeds,
        "summary": summary,
        "runs": rows,
    }
    atomic_write_text(args.out, json.dumps(report, indent=2) + "\n")
    print(f"\nwrote {args.out}")
    return 0


def _row(name: str, seed: int, metrics: dict[str, float]) -> str:
    return (
        f"{name:<28} seed {seed}: action {metrics['action_px']:6.2f} px "
        f"({metrics['action_within_3px']:4.0%} within 3 px), "
        f"ObjLoc {metrics['pixel_error/ObjLoc']:6.2f} px, "
        f"attention on target {metrics['attention_on_target/ObjLoc']:.2f}, "
        f"Object {metrics['accuracy/Object']:.0%}, {metrics['seconds']:.0f} s"
    )


if __name__ == "__main__":
    sys.exit(main())
