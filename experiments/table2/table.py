"""Print the results table (markdown) from the logs in experiments/table2/logs/.

A run is named `<task>_<method>` in the logs (eval_, train_, log_, config_ files); its
demo count comes from `collect_<task>.json`. Ablations add a suffix to the method, and a
`-100demos` or `-300demos` one to both (`eval_lift_automa-100demos.json`,
`collect_lift-100demos.json`).
"""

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
# Ablations (same steps as the main runs): run suffix -> (method whose paper number
# applies, label). The paper column is that of the method they vary.
VARIANTS = {
    "automa-100demos": ("AutoMA", "AutoMA, 100 demos"),
    "automa-shift4-100demos": ("AutoMA", "AutoMA, 100 demos, ±4 px image shift"),
    "automa-hand-100demos": ("AutoMA", "AutoMA, 100 demos, + HandLoc (lift_hand.hier)"),
    "modattn-shift4-100demos": ("ModAttn", "ModAttn, 100 demos, ±4 px image shift"),
    "image-bc-100demos": ("Image-BC", "Image-BC, 100 demos"),
    "automa-300demos": ("AutoMA", "AutoMA, 300 demos"),
    "automa-6k-300demos": ("AutoMA", "AutoMA, 300 demos, 6,000 steps"),
    "automa-occluded-300demos": ("AutoMA", "AutoMA, 300 demos, occluded_points (occluded.toml)"),
    "automa-chunk10": ("AutoMA", "AutoMA, action chunks of 10"),
    "automa-chunk10-300demos": ("AutoMA", "AutoMA, 300 demos, action chunks of 10"),
    "automa-chunk20-300demos": ("AutoMA", "AutoMA, 300 demos, action chunks of 20"),
    "modattn-chunk10": ("ModAttn", "ModAttn, action chunks of 10"),
}
TASKS = ("lift", "stack", "stack_dist", "sort", "sort_dist")


def _read(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _row(task: str, run: str, label: str, paper: int) -> str | None:
    evaluation = _read(LOGS / f"eval_{task}_{run}.json")
    train = _read(LOGS / f"train_{task}_{run}.json")
    if evaluation is None or train is None:
        return None
    suffix = next((s for s in ("-100demos", "-300demos") if run.endswith(s)), "")
    collect = _read(LOGS / f"collect_{task}{suffix}.json")
    low, high = evaluation["wilson_95"]
    return (
        f"| {label} | {task} | {evaluation['success_rate']:.0%} ({low:.0%}-{high:.0%}) | "
        f"{evaluation['trials']} | {paper}% | {collect['demos'] if collect else '?'} | "
        f"{train['steps']} | {train['seconds'] / 60:.1f} min | 128 px | "
        f"{evaluation['policy_ms_per_step']:.1f} |"
    )


def main() -> None:
    rows = [
        "| method | task | ours: success (95% Wilson) | trials | paper | demos | steps | "
        "train wall time (2 cores) | image | policy ms/step |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    ablations = []
    for task in TASKS:
        for method, name in METHODS.items():
            row = _row(task, method, name, PAPER[name][task])
            if row is not None:
                rows.append(row)
        for run, (name, label) in VARIANTS.items():
            row = _row(task, run, label, PAPER[name][task])
            if row is not None:
                ablations.append(row)
    print("\n".join(rows + ablations))


if __name__ == "__main__":
    main()
