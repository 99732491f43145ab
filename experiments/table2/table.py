"""Print the results table (markdown) from the logs in experiments/table2/logs/."""

from __future__ import annotations

import json
from pathlib import Path

LOGS = Path(__file__).resolve().parent / "logs"
PAPER = {  # Table II of the paper, success rate in %
    "Image-BC": {"lift": 93, "stack": 81, "stack_dist": 25, "sort": 18, "sort_dist": 56},
    "ModAttn": {"lift": 96, "stack": 92, "stack_dist": 7, "sort": 88, "sort_dist": 15},
    "AutoMA": {"lift": 100, "stack": 97, "stack_dist": 81, "sort": 100, "sort_dist": 88},
}
METHODS = {"automa": "AutoMA", "modattn": "ModAttn", "image-bc": "Image-BC"}
# Lift ablations (same data and steps); the paper column is that of the method they vary.
VARIANTS = {
    "automa-shift4": ("AutoMA", "AutoMA with a ±4 px image shift"),
    "automa-hand": ("AutoMA", "AutoMA + HandLoc (lift_hand.hier)"),
    "modattn-shift4": ("ModAttn", "ModAttn with a ±4 px image shift"),
}
TASKS = ("lift", "stack", "stack_dist", "sort", "sort_dist")


def _read(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def main() -> None:
    rows = [
        "| method | task | ours: success (95% Wilson) | trials | paper | demos | steps | "
        "train wall time (2 cores) | image | policy ms/step |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for task in TASKS:
        collect = _read(LOGS / f"collect_{task}.json")
        runs = [(method, name) for method, name in METHODS.items()]
        runs += [(variant, label) for variant, (_, label) in VARIANTS.items()]
        for method, name in runs:
            paper = PAPER[VARIANTS[method][0] if method in VARIANTS else name][task]
            evaluation = _read(LOGS / f"eval_{task}_{method}.json")
            train = _read(LOGS / f"train_{task}_{method}.json")
            if evaluation is None or train is None:
                continue
            low, high = evaluation["wilson_95"]
            rows.append(
                f"| {name} | {task} | {evaluation['success_rate']:.0%} "
                f"({low:.0%}-{high:.0%}) | {evaluation['trials']} | {paper}% | "
                f"{collect['demos'] if collect else '?'} | {train['steps']} | "
                f"{train['seconds'] / 60:.1f} min | 128 px | "
                f"{evaluation['policy_ms_per_step']:.1f} |"
            )
    print("\n".join(rows))


if __name__ == "__main__":
    main()
