"""Print the results table (markdown) from the logs in experiments/table2/logs/.

A run is named `<task>_<method>[-<variant>][-<dataset>]` in the logs (eval_, train_, log_,
config_ files): `eval_stack_image-bc-300demos.json`. The dataset suffix names its collection,
`collect_<task>[-<dataset>].json`, which gives the demo count. The main rows are the three
methods on each task's main dataset (`MAIN_DATA`); every other run follows as a labelled
variant. With `--best` it prints each task's best run of each method beside the paper's
row (runs of 100 trials or more), with `--stages` how far each run's trials got (the runs whose
evaluation logs score stages), and with `--inspect` the paper's Table III: each run's module
accuracy and errors on its held-out demos (`automa inspect`, the `inspect_` files).
`--readme README.md experiments/table2/FINDINGS.md` rewrites all four tables where they
stand in those files.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

LOGS = Path(__file__).resolve().parent / "logs"
PAPER = {  # Table II of the paper, success rate in %
    "Image-BC": {"lift": 93, "stack": 81, "stack_dist": 25, "sort": 18, "sort_dist": 56},
    "ModAttn": {"lift": 96, "stack": 92, "stack_dist": 7, "sort": 88, "sort_dist": 15},
    "AutoMA": {"lift": 100, "stack": 97, "stack_dist": 81, "sort": 100, "sort_dist": 88},
}
# sort_can is the single-object reading of the paper's Sort ("100% with one object"), so
# it is set beside the same column.
for _paper in PAPER.values():
    _paper["sort_can"] = _paper["sort"]
METHODS = {"automa": "AutoMA", "modattn": "ModAttn", "image-bc": "Image-BC"}
TASKS = ("lift", "stack", "stack_dist", "sort", "sort_can", "sort_dist")
# The dataset suffix of each task's main rows: the largest set all three methods ran on.
MAIN_DATA = {
    "lift": "",
    "stack": "-300demos",
    "stack_dist": "-300demos",
    "sort": "-recollected",
    "sort_can": "-300demos-mistakes50-stopclose-needed",  # no baseline ran on it
    "sort_dist": "-recollected",
}
DEMO_SUFFIXES = (
    "-100demos",
    "-300demos",
    "-900demos",
    "-recollected",
    "-300demos-homeyaw",
    "-300demos-noise10",
    "-300demos-mistakes50",
    "-300demos-mistakes50-stopclose",
    "-300demos-mistakes50-stopclose-224px",
    "-300demos-mistakes50-stopclose-dagger1",
    "-300demos-mistakes50-stopclose-dagger1r",
    "-300demos-mistakes50-stopclose-dagger2r",
    "-300demos-mistakes50-stopclose-needed",
    "-300demos-mistakes50-stopclose-needed-dagger1",
    "-600demos-mistakes50-stopclose-needed",
    "-900demos-mistakes50-stopclose-needed",
    "-300demos-mistakes50-stopclose-needed-turnshort",
    "-300demos-mistakes50-stopclose-needed-turnfirst",
    "-600demos-mistakes50-stopclose-needed-turnfirst",
    "-300demos-mistakes50-stopclose-needed-turnfirst-top50",
    "-600demos-mistakes50-stopclose-needed-turnfirst-openlow",
    "-600demos-mistakes50-stopclose-needed-turnfirst-openlow-dagger1",
    "-600demos-mistakes50-stopclose-needed-turnfirst-openlow-jitter50",
    "-600demos-mistakes50",
    "-900demos-mistakes50",
)
# Collections relabelled afterwards (dagger_relabel.py): their demo counts are their source's.
RELABELLED = {
    "-300demos-mistakes50-stopclose-dagger1r": "-300demos-mistakes50-stopclose-dagger1",
    "-300demos-mistakes50-stopclose-dagger2r": "-300demos-mistakes50-stopclose-dagger2",
}
# How a row on another collection of as many demos as the main rows is told apart.
SAME_SIZE = {
    "": "first collection",
    "-recollected": "second collection",
}
# The collection most Sort and Stack rows start from.
STOP_CLOSE = "collected with --mistakes 0.5, expert closes when it stops (69d4f4c)"
# Collections made otherwise than the first one (another expert, or collect options), and how.
EXPERTS = {
    "-300demos-homeyaw": "expert turns only to a narrow side (94a7d29)",
    "-300demos-noise10": "collected with --action-noise 0.1",
    "-300demos-mistakes50": "collected with --mistakes 0.5",
    "-600demos-mistakes50": "collected with --mistakes 0.5",
    "-900demos-mistakes50": "collected with --mistakes 0.5, the 600-demo set's scenes and 300 more",
    "-300demos-mistakes50-stopclose": STOP_CLOSE,
    "-300demos-mistakes50-stopclose-224px": f"{STOP_CLOSE}, 224-px images",
    "-300demos-mistakes50-stopclose-dagger1": (
        f"{STOP_CLOSE}, + 150 DAgger episodes of the training-seed-1 policy"
    ),
    "-300demos-mistakes50-stopclose-dagger1r": (
        f"{STOP_CLOSE}, + the same 150 DAgger episodes relabelled "
        "with no turn the grasp does not need"
    ),
    "-300demos-mistakes50-stopclose-dagger2r": (
        f"{STOP_CLOSE}, + those 150 DAgger episodes and "
        "150 of the policy trained on them, relabelled so"
    ),
    "-300demos-mistakes50-stopclose-needed": f"{STOP_CLOSE}, --grasp-turn needed",
    "-300demos-mistakes50-stopclose-needed-dagger1": (
        f"{STOP_CLOSE}, --grasp-turn needed, + 150 DAgger episodes of the policy trained on them"
    ),
    "-600demos-mistakes50-stopclose-needed": (
        f"{STOP_CLOSE}, --grasp-turn needed, the 300-demo set's scenes and 300 more"
    ),
    "-900demos-mistakes50-stopclose-needed": (
        f"{STOP_CLOSE}, --grasp-turn needed, the 600-demo set's scenes and 300 more"
    ),
    "-300demos-mistakes50-stopclose-needed-turnshort": (
        f"{STOP_CLOSE}, --grasp-turn needed, --turn-mistakes 0.5"
    ),
    "-300demos-mistakes50-stopclose-needed-turnfirst": (
        f"{STOP_CLOSE}, --grasp-turn needed, --turn-first"
    ),
    "-600demos-mistakes50-stopclose-needed-turnfirst": (
        f"{STOP_CLOSE}, --grasp-turn needed, --turn-first, the 300-demo set's scenes and 300 more"
    ),
    "-300demos-mistakes50-stopclose-needed-turnfirst-top50": (
        f"{STOP_CLOSE}, --grasp-turn needed, --turn-first, --top-mistakes 0.5"
    ),
    "-600demos-mistakes50-stopclose-needed-turnfirst-openlow": (
        f"{STOP_CLOSE}, --grasp-turn needed, --turn-first, --open-low (the miss's empty hand "
        "opens where it closed, not at the travel height)"
    ),
    "-600demos-mistakes50-stopclose-needed-turnfirst-openlow-dagger1": (
        f"{STOP_CLOSE}, --grasp-turn needed, --turn-first, --open-low, + 150 DAgger episodes "
        "of the policy trained on them (the copies recipe's, 61/100)"
    ),
    "-600demos-mistakes50-stopclose-needed-turnfirst-openlow-jitter50": (
        f"{STOP_CLOSE}, --grasp-turn needed, --turn-first, --open-low, --grasp-jitter 0.5 "
        "(half the first grasps close 0.5-2 cm off the centre and up to 12 degrees off the yaw)"
    ),
}
# Image size of a collection, where it is not 128 px.
IMAGE_SIZES = {"-300demos-mistakes50-stopclose-224px": 224}
# Variants (same steps as the main runs unless they say so), in the order they are listed.
VARIANTS = {
    "": "",
    "-shift4": "±4 px image shift",
    "-hand": "+ HandLoc (lift_hand.hier)",
    "-6k": "6,000 steps",
    "-2k": "2,000 steps",
    "-occluded": "occluded_points (occluded.toml)",
    "-chunk10": "action chunks of 10",
    "-chunk20": "action chunks of 20",
    "-chunk10-retrained": "action chunks of 10, trained again with the same seeds",
    "-chunk10-seed1": "action chunks of 10, training seed 1",
    "-chunk10-seed2": "action chunks of 10, training seed 2",
    "-6k-chunk10": "6,000 steps, action chunks of 10",
    "-6k-chunk10-seed1": "6,000 steps, action chunks of 10, training seed 1",
    "-12k-chunk10": "12,000 steps, action chunks of 10",
    "-6k-chunk10-conv": "6,000 steps, action chunks of 10, conv image stem (conv_stem.toml)",
    "-6k-chunk10-wrist": "6,000 steps, action chunks of 10, + wrist camera (*_chunk10_wrist.hier)",
    "-6k-chunk10-wristloc": (
        "6,000 steps, action chunks of 10, + wrist camera and a localiser on it "
        "(*_chunk10_wristloc.hier)"
    ),
    "-6k-chunk10-wristloc-seed1": (
        "6,000 steps, action chunks of 10, + wrist camera and a localiser on it "
        "(*_chunk10_wristloc.hier), training seed 1"
    ),
    "-6k-chunk10-held": (
        "6,000 steps, action chunks of 10, + Held, whether the hand holds the object "
        "(*_chunk10_held.hier)"
    ),
    "-6k-chunk10-end": (
        "6,000 steps, action chunks of 10, + EndLoc, the cereal box's end (*_chunk10_end.hier)"
    ),
    "-6k-chunk10-heldimage": (
        "6,000 steps, action chunks of 10, + Held read from the image alone "
        "(*_chunk10_heldimage.hier)"
    ),
    "-6k-chunk10-turn": (
        "6,000 steps, action chunks of 10, + Turn, the turn left before the next close "
        "(*_chunk10_turn.hier)"
    ),
    "-6k-chunk10-openingnoise": (
        "6,000 steps, action chunks of 10, noise on the finger opening (opening_noise.toml)"
    ),
    "-6k-chunk10-yaw": (
        "6,000 steps, action chunks of 10, + Yaw, how the object lies (*_chunk10_yaw.hier)"
    ),
    "-6k-chunk10-wide": "6,000 steps, action chunks of 10, width 256 (wide.toml)",
    "-6k-chunk10-wristyaw": (
        "6,000 steps, action chunks of 10, + wrist camera, WristLoc and InHand, how the object "
        "lies in the hand (*_chunk10_wristyaw.hier)"
    ),
    "-6k-chunk10-held-end": (
        "6,000 steps, action chunks of 10, + Held and EndLoc, the cereal box's end "
        "(*_chunk10_held_end.hier)"
    ),
    "-6k-chunk10-retrained": (
        "6,000 steps, action chunks of 10, trained again with the same seeds on the same "
        "episode seeds collected again"
    ),
    "-6k-chunk10-grasp": (
        "6,000 steps, action chunks of 10, + Grasp, the yaw of the next close "
        "(*_chunk10_grasp.hier, labels from grasp_yaw.py)"
    ),
    "-6k-chunk10-image": (
        "6,000 steps, action chunks of 10, CTRL also reads the image (*_chunk10_image.hier)"
    ),
    "-6k-chunk10-mag1": (
        "6,000 steps, action chunks of 10, action loss weighted by 1 + abs(label) "
        "(action_magnitude.toml)"
    ),
    "-6k-chunk10-mag1-seed1": (
        "6,000 steps, action chunks of 10, action loss weighted by 1 + abs(label) "
        "(action_magnitude.toml), training seed 1"
    ),
    "-6k-chunk10-turnmag1": (
        "6,000 steps, action chunks of 10, the turn's (rz) action loss weighted by 1 + abs(label) "
        "(turn_magnitude.toml)"
    ),
    "-6k-chunk10-offset": (
        "6,000 steps, action chunks of 10, + Offset, the object from the hand in 3-D "
        "(*_chunk10_offset.hier, labels from target_offset.py)"
    ),
    "-6k-chunk10-offset-yaw": (
        "6,000 steps, action chunks of 10, + Offset and Yaw, how the object lies "
        "(*_chunk10_offset_yaw.hier, labels from target_offset.py and grasp_state.py)"
    ),
    "-6k-chunk10-offset-seed1": (
        "6,000 steps, action chunks of 10, + Offset, the object from the hand in 3-D "
        "(*_chunk10_offset.hier, labels from target_offset.py), training seed 1"
    ),
    "-6k-chunk10-offset-mag1": (
        "6,000 steps, action chunks of 10, + Offset, the object from the hand in 3-D "
        "(*_chunk10_offset.hier, labels from target_offset.py), action loss weighted by "
        "1 + abs(label) (action_magnitude.toml)"
    ),
}
# The Offset runs with the misses' steps kept for every module but the controller.
for _seed in ("", "-seed1"):
    VARIANTS[f"-6k-chunk10-offset-missmodules{_seed}"] = (
        f"{VARIANTS['-6k-chunk10-offset']}, the misses' steps kept for the modules "
        "(mistake_modules.toml)" + (", training seed 1" if _seed else "")
    )
# Sort-dist's localiser fixes: each demo copied once naming another object, its actions and
# (with --offset absent) its Offset left unlabelled (query_copies.py); or a ±4 px shift.
_MISSMODULES = VARIANTS["-6k-chunk10-offset-missmodules"]
_COPIES = ", + a copy of every demo naming another object, for the modules only (query_copies.py"
VARIANTS["-6k-chunk10-offset-missmodules-queries"] = f"{_MISSMODULES}{_COPIES} --offset named)"
VARIANTS["-6k-chunk10-offset-missmodules-queries-absent"] = (
    f"{_MISSMODULES}{_COPIES} --offset absent, so not for Offset)"
)
VARIANTS["-6k-chunk10-offset-missmodules-shift4"] = (
    f"{_MISSMODULES}, a ±4 px image shift (mistake_modules_shift4.toml)"
)
VARIANTS["-6k-chunk10-offset-missmodules-shift4modules"] = (
    f"{_MISSMODULES}, a ±4 px image shift of half of each batch's rows, kept from the "
    "controller (mistake_modules_shift4_modules.toml)"
)
# The grown runs are the Offset run started from a trained Sort policy: the 300-demo one
# (training seed 0) or the 600-demo one (training seed 1).
for _grown, _parent in (("-grown", "300-demo"), ("-grown600", "600-demo training-seed-1")):
    VARIANTS[f"-6k-chunk10-offset{_grown}"] = (
        f"{VARIANTS['-6k-chunk10-offset']}, every module fine-tuned from the {_parent} Sort "
        "policy (sort_dist_chunk10_offset_grown.hier, --init-from)"
    )
VARIANTS["-6k-chunk10-offset-grown-seed1"] = (
    f"{VARIANTS['-6k-chunk10-offset-grown']}, training seed 1"
)
# The control for the grown runs' budget (their parent's steps and their own, from scratch),
# and twice and three times that.
for _base in ("-chunk10-offset", "-chunk10-offset-missmodules"):
    for _steps in ("12", "24", "36"):
        VARIANTS[f"-{_steps}k{_base}"] = VARIANTS[f"-6k{_base}"].replace("6,000", f"{_steps},000")
# The controller of the shift-for-modules run learns from half of each batch: twice its steps
# give it as many rows as the 6,000-step runs', four times as many as the 12,000-step ones'.
for _steps in ("12", "24"):
    VARIANTS[f"-{_steps}k-chunk10-offset-missmodules-shift4modules"] = VARIANTS[
        "-6k-chunk10-offset-missmodules-shift4modules"
    ].replace("6,000", f"{_steps},000")
# The same shift with the shifted rows added to each batch as copies (data.shift_copies), so
# that the controller learns from every recorded row.
VARIANTS["-12k-chunk10-offset-missmodules-shift4copies"] = (
    f"{_MISSMODULES.replace('6,000', '12,000')}, a ±4 px shifted copy of half of each "
    "batch's rows added to it, kept from the controller (mistake_modules_shift4_copies.toml)"
)
VARIANTS["-12k-chunk10-offset-missmodules-shift4copies-seed1"] = (
    f"{VARIANTS['-12k-chunk10-offset-missmodules-shift4copies']}, training seed 1"
)
# The copies recipe with the noise on the finger opening of opening_noise.toml.
for _seed in ("", "-seed1"):
    VARIANTS[f"-12k-chunk10-offset-missmodules-shift4copies-opening{_seed}"] = (
        f"{VARIANTS['-12k-chunk10-offset-missmodules-shift4copies']}, noise on the finger "
        "opening (mistake_modules_shift4_copies_opening.toml)"
        + (", training seed 1" if _seed else "")
    )
# The copies recipe with the wrist camera read by Offset alone.
VARIANTS["-12k-chunk10-offsetwrist-missmodules-shift4copies"] = (
    f"{VARIANTS['-12k-chunk10-offset-missmodules-shift4copies']}, + the wrist camera read by "
    "Offset alone (*_chunk10_offset_wrist.hier)"
)
RETRAINED = "-6k-chunk10-retrained"
# Evaluations of a trained run with other eval settings (another `--ensemble-decay`, or
# averaged with other runs, below): the run whose training log they show.
SAME_TRAINING = {f"{RETRAINED}-decay{decay}": RETRAINED for decay in ("-100", "-0.1", "0.1", "0.5")}
for _variant, _trained in SAME_TRAINING.items():
    _decay = _variant.removeprefix(f"{_trained}-decay")
    VARIANTS[_variant] = f"{VARIANTS[_trained]}, eval --ensemble-decay {_decay}"
# An evaluation that averages a run's action chunks with its training-seed-1 twin's
# (`eval --average-with`); the steps and wall time shown are the first run's.
SAME_TRAINING["-6k-chunk10-offset-avg2"] = "-6k-chunk10-offset"
VARIANTS["-6k-chunk10-offset-avg2"] = (
    f"{VARIANTS['-6k-chunk10-offset']}, acting on the mean of its chunks and those of its "
    "training-seed-1 run (eval --average-with; steps and wall time of one run)"
)


def _read(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _split(run: str) -> tuple[str, str, str] | None:
    """Cut a run name into (method, variant, dataset suffix); None if it is not one."""
    method = next((m for m in sorted(METHODS, key=len, reverse=True) if run.startswith(m)), None)
    if method is None:
        return None
    rest = run[len(method) :]
    data = next((s for s in DEMO_SUFFIXES if rest.endswith(s)), "")
    variant = rest[: len(rest) - len(data)]
    return (method, variant, data) if variant in VARIANTS else None


def _trained_as(run: str) -> str:
    """The run whose training an evaluation used: itself, or the one SAME_TRAINING names."""
    parts = _split(run)
    if parts is None or parts[1] not in SAME_TRAINING:
        return run
    method, variant, data = parts
    return f"{method}{SAME_TRAINING[variant]}{data}"


def _demos(task: str, data: str) -> int | None:
    collect = _read(LOGS / f"collect_{task}{RELABELLED.get(data, data)}.json")
    return collect["demos"] if collect else None


def _row(task: str, run: str, label: str, paper: int, demos: int | None) -> str | None:
    evaluation = _read(LOGS / f"eval_{task}_{run}.json")
    train = _read(LOGS / f"train_{task}_{_trained_as(run)}.json")
    if evaluation is None or train is None:
        return None
    low, high = evaluation["wilson_95"]
    parts = _split(run)
    image = IMAGE_SIZES.get(parts[2], 128) if parts else 128
    return (
        f"| {label} | {task} | {evaluation['success_rate']:.0%} ({low:.0%}-{high:.0%}) | "
        f"{evaluation['trials']} | {paper}% | {demos if demos else '?'} | "
        f"{train['steps']} | {train['seconds'] / 60:.1f} min | {image} px | "
        f"{evaluation['policy_ms_per_step']:.1f} |"
    )


def _runs(task: str) -> list[tuple[str, str, str, str]]:
    """Every evaluated run of a task as (run, method, variant, data), in listing order."""
    found = []
    for path in LOGS.glob(f"eval_{task}_*.json"):
        run = path.stem[len(f"eval_{task}_") :]
        parts = _split(run)
        if parts is not None:
            found.append((run, *parts))
    order = list(VARIANTS)
    methods = list(METHODS)
    found.sort(
        key=lambda r: (
            order.index(r[2]),
            DEMO_SUFFIXES.index(r[3]) if r[3] else -1,
            methods.index(r[1]),
        )
    )
    return found


def _labelled_runs() -> list[tuple[str, str, str, str, int | None, bool]]:
    """Every evaluated run as (task, run, method, label, demos, is_main), in listing order."""
    found = []
    for task in TASKS:
        main_demos = _demos(task, MAIN_DATA[task])
        for run, method, variant, data in _runs(task):
            demos = _demos(task, data)
            if demos != main_demos:
                details = [f"{demos} demos"]
            elif data != MAIN_DATA[task] and data not in EXPERTS:
                details = [f"{demos} demos, {SAME_SIZE.get(data, data.lstrip('-'))}"]
            else:
                details = []
            details += [EXPERTS[data]] if data in EXPERTS else []
            details += [VARIANTS[variant]] if variant else []
            label = ", ".join([METHODS[method], *details])
            is_main = variant == "" and data == MAIN_DATA[task]
            found.append((task, run, METHODS[method], label, demos, is_main))
    return found


def results_table() -> str:
    """Table II: every run's success rate beside the paper's, main rows first."""
    rows = [
        "| method | task | ours: success (95% Wilson) | trials | paper | demos | steps | "
        "train wall time (2 cores) | image | policy ms/step |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    variants = []
    for task, run, method, label, demos, is_main in _labelled_runs():
        row = _row(task, run, label, PAPER[method][task], demos)
        if row is not None:
            (rows if is_main else variants).append(row)
    return "\n".join(rows + variants)


# The best-run table counts only runs evaluated over this many trials or more.
BEST_MIN_TRIALS = 100


def best_table() -> str:
    """Each task's best run of each method over 100 trials or more, beside the paper's row."""
    rows = [
        "| task | method | paper | ours: best run (95% Wilson) | runs of 100+ trials | best run |",
        "|---|---|---|---|---|---|",
    ]
    best: dict[tuple[str, str], tuple[float, str, str]] = {}
    counts: dict[tuple[str, str], int] = {}
    for task, run, method, label, _, _ in _labelled_runs():
        evaluation = _read(LOGS / f"eval_{task}_{run}.json")
        if evaluation is None or evaluation["trials"] < BEST_MIN_TRIALS:
            continue
        key = (task, method)
        counts[key] = counts.get(key, 0) + 1
        low, high = evaluation["wilson_95"]
        cell = f"{evaluation['success_rate']:.0%} ({low:.0%}-{high:.0%})"
        # The first listed of equal rates stays: the main rows come first.
        if key not in best or evaluation["success_rate"] > best[key][0]:
            best[key] = (evaluation["success_rate"], cell, label)
    for task in TASKS:
        for method in METHODS.values():
            if (task, method) in best:
                _, cell, label = best[(task, method)]
                rows.append(
                    f"| {task} | {method} | {PAPER[method][task]}% | {cell} | "
                    f"{counts[(task, method)]} | {label} |"
                )
    return "\n".join(rows)


def stages_table() -> str:
    """How far the trials got (`automa eval`'s stages), for the runs whose logs score them."""
    rows = [
        "| method | task | trials | reached | lifted | carried | success | reached by |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for task, run, _, label, _, _ in _labelled_runs():
        evaluation = _read(LOGS / f"eval_{task}_{run}.json")
        stages = (evaluation or {}).get("stages") or {}
        if not stages.get("scored"):
            continue
        cells = [
            str(stages[name]) if name in stages else "-"
            for name in ("reached", "lifted", "carried", "success")
        ]
        cells.append(_reach_rule(LOGS / f"eval_{task}_{run}.jsonl"))
        rows.append(f"| {label} | {task} | {stages['scored']} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def _reach_rule(trial_log: Path) -> str:
    """How the log scored `reached`: near the object's box, or (older logs) its centre."""
    if trial_log.exists():
        for line in trial_log.read_text().splitlines():
            if line.strip() and json.loads(line).get("gap_cm") is not None:
                return "box, 2 cm"
    return "centre, 4 cm"


def _categories(report: dict) -> str:
    cells = []
    for name, score in report["category"].items():
        # One class is right by construction; against several, the majority is the bar.
        # Reports written before `inspect` counted classes give the accuracy alone.
        classes = score.get("classes")
        if classes is None:
            bar = ""
        elif classes == 1:
            bar = " (one class)"
        else:
            bar = f" (majority {score['majority']:.0%})"
        cells.append(f"{name} {score['accuracy']:.0%}{bar}")
    return ", ".join(cells) or "-"


def _errors(scores: dict, unit: str) -> str:
    cells = [
        f"{name} {s[f'mean_{unit}']:.2f} ± {s[f'sd_{unit}']:.2f} {unit}"
        for name, s in scores.items()
    ]
    return ", ".join(cells) or "-"


def _vector_errors(scores: dict) -> str:
    # In the field's own units where the log has them (`mae_field`); older logs and
    # unlabelled vectors only have z-units, marked so, since a z-unit says little alone.
    cells = [
        f"{name} {s['mae_field']:.3f} ({s['field']})"
        if "mae_field" in s
        else f"{name} {s['mae']:.3f} (z)"
        for name, s in scores.items()
    ]
    return ", ".join(cells) or "-"


def inspect_table() -> str:
    """Table III: each run's modules on its held-out demos, from `automa inspect`."""
    rows = [
        "| run | task | language modules (accuracy) | localisers (pixel error) | end-effector | "
        "other modules (mean absolute error) |",
        "|---|---|---|---|---|---|",
    ]
    for task, run, _, label, _, _ in _labelled_runs():
        report = _read(LOGS / f"inspect_{task}_{run}.json")
        if report is None:
            continue
        rows.append(
            f"| {label} | {task} | {_categories(report)} | {_errors(report['point2d'], 'px')} | "
            f"{_errors(report['end_effector'], 'cm')} | {_vector_errors(report.get('other', {}))} |"
        )
    return "\n".join(rows)


TABLES = {"--best": best_table, "--stages": stages_table, "--inspect": inspect_table}


def update_readme(*paths: Path) -> None:
    """Rewrite every table of this script in place, in whichever of ``paths`` holds it."""
    texts = {path: path.read_text().splitlines() for path in paths}
    for make in (best_table, results_table, stages_table, inspect_table):
        table = make().splitlines()
        holder = next((path for path, lines in texts.items() if table[0] in lines), None)
        if holder is None:
            names = ", ".join(str(path) for path in paths)
            sys.exit(
                f"{names}: no table with the header {table[0]!r}; paste `table.py` output once"
            )
        lines = texts[holder]
        start = lines.index(table[0])
        end = start
        while end < len(lines) and lines[end].startswith("|"):
            end += 1
        lines[start:end] = table
    # Every table is found before any file is written, so a missing one changes nothing.
    for path, lines in texts.items():
        temporary = path.with_name(path.name + ".tmp")
        temporary.write_text("\n".join(lines) + "\n")
        temporary.replace(path)


def main() -> None:
    flags = sys.argv[1:]
    if len(flags) >= 2 and flags[0] == "--readme":
        update_readme(*(Path(flag) for flag in flags[1:]))
        return
    if len(flags) > 1 or (flags and flags[0] not in TABLES):
        sys.exit(f"usage: table.py [{' | '.join(TABLES)} | --readme README.md [MORE.md ...]]")
    print(TABLES[flags[0]]() if flags else results_table())


if __name__ == "__main__":
    main()
