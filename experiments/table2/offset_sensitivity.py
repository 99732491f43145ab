"""What a Sort policy's Offset reads on held lifts, and how it moves with the hand's inputs.

    python experiments/table2/offset_sensitivity.py CKPT DATASET OUT.json
        [--split val|all] [--split-of CKPT] [--episodes demos|policy|both] [--demos N]
        [--after N]

In closed loop Sort-dist's Offset (`field(target_offset)`, target_offset.py) reads a held,
rising object sinking below the hand (`carry_trace.py --window`); on held-out demos it does
not (`offset_lift.py`), and the same stored states read alike live (`live_inputs.py`). This
scores it offline on states the policy drove to: `collect --dagger` stores the policy's own
episodes (attr `policy`) with the true labels, lifts included. For each step from the lift
(the named object 3 cm above where it lay) to N after it, over the episodes whose hand still
holds the object, it gives Offset's vertical error (cm; negative reads the object below
where it is), apart for the holds more than 0.5 cm off the object's centre and those within
it (the demos' holds; the milk carton left out, see UNCENTRED), and two probes of what the
reading keys on, by finite difference on the EE input: the change of the vertical reading
when the hand's height in EE is raised 1 cm (a held object moves with the hand, so the truth
is 0; -1 is a reading of the object left on the table), and when the finger opening in EE is
widened 0.5 cm. `--split-of` takes the validation demos of another run: the DAgger run's
held-out policy episodes, say, to score a policy that never trained on them beside one that
trained on the rest.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import h5py
import numpy as np
from offset_lift import CM_PER_DM, held_after_lift

from automa_robot.inspect import SplitDemos
from automa_robot.policy_data import read_demos, records_to_samples, z_parameters

HAND_RAISE_M = 0.01
OPENING_WIDEN_M = 0.005
# The expert's demos hold the bread, the can and the cereal box a median 0.1-0.4 cm off their
# centre; the milk carton's grasp point lies some 1.2 cm off its body's, so it is left out of
# the split by hold.
OFF_CENTRE_CM = 0.5
UNCENTRED = {"milk"}
Z, OPENING = 2, 6  # where the EE input (robot0_eef_pose) holds the hand's height, the opening


def _episodes(dataset: str, kind: str, among: set[str] | None) -> list[str]:
    """Names of the dataset's demos of `kind`: expert demos, the policy's own, or both."""
    from automa_robot.dataset import demo_names

    with h5py.File(dataset, "r") as handle:
        names = demo_names(handle)  # in index order, so that --demos takes the first
        is_policy = {name: "policy" in handle["data"][name].attrs for name in names}
    wanted = [n for n in names if among is None or n in among]
    if kind == "both":
        return wanted
    return [n for n in wanted if is_policy[n] == (kind == "policy")]


def load(
    checkpoint: str, dataset: str, split: str, kind: str, demos: int | None, split_of: str | None
) -> SplitDemos:
    """The policy and the chosen episodes of `dataset`, normalised as the run was trained."""
    from automa_robot.rollout import Policy
    from compiler.checkpoint import read_checkpoint

    policy = Policy.load(checkpoint)
    among = None
    if split == "val":
        owner = policy if split_of is None else Policy.load(split_of)
        among = set(owner.details.get("val_demos", []))
    names = _episodes(dataset, kind, among)[:demos]
    if not names:
        raise SystemExit(f"offset_sensitivity.py: {dataset} has no {kind} episodes in {split}")
    hierarchy = read_checkpoint(checkpoint).hierarchy
    records, _, _ = read_demos(Path(dataset), hierarchy, policy.plan, None, None, names=names)
    samples = records_to_samples(records, policy.plan, policy.stats)
    return SplitDemos(policy, policy.plan, records, samples, split)


def _offset_readings(
    loaded: SplitDemos, module: str, rows: list[int], ee_shifts: list[np.ndarray]
) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
    """The vertical Offset reading (cm) of `rows` with each of `ee_shifts` (z-units) added to
    EE, the true vertical offset (cm), and its horizontal length: how far off the centre the
    hand holds."""
    import torch

    from compiler.batch import make_batch

    mean, std = z_parameters(loaded.policy.stats["field/target_offset"])
    batch = make_batch(loaded.plan, loaded.demos, rows)
    ee_name = next(i.name for i in loaded.plan.inputs if i.type.kind == "vector")
    ee = batch.inputs[ee_name]
    assert isinstance(ee, torch.Tensor)
    readings = []
    for shift in ee_shifts:
        inputs = {**batch.inputs, ee_name: ee + torch.from_numpy(shift.astype(np.float32))}
        with torch.no_grad():
            read = loaded.policy.model(inputs).predictions[module].numpy()
        readings.append((read[:, Z] * std[Z] + mean[Z]) * CM_PER_DM)
    true = (batch.labels[module].numpy() * std + mean) * CM_PER_DM
    return readings, true[:, Z], np.hypot(*true[:, :2].T)


def _median(values: np.ndarray) -> float | None:
    return float(np.median(values)) if values.size else None


def report(loaded: SplitDemos, dataset: str, after: int) -> dict[str, Any]:
    """Per step after the lift: Offset's vertical error and its change with hand height and
    finger opening, over the episodes still holding."""
    from offset_trace import offset_module

    policy = loaded.policy
    module = offset_module(policy)
    ee_name = next(i.name for i in loaded.plan.inputs if i.type.kind == "vector")
    _, ee_std = z_parameters(policy.stats[f"obs/{ee_name}"])
    width = len(ee_std)
    raise_shift, widen_shift = np.zeros(width), np.zeros(width)
    raise_shift[Z] = HAND_RAISE_M / ee_std[Z]
    widen_shift[OPENING] = OPENING_WIDEN_M / ee_std[OPENING]
    held = held_after_lift(loaded, dataset, after)
    rows: dict[str, Any] = {}
    for k, held_rows in held.items():
        chosen = [row for row, _ in held_rows]
        if not chosen:
            rows[str(k)] = {"episodes": 0}
            continue
        shifts = [np.zeros(width), raise_shift, widen_shift]
        (read, raised, widened), true, off_centre = _offset_readings(loaded, module, chosen, shifts)
        error = read - true
        centred_kind = ~np.isin([named for _, named in held_rows], list(UNCENTRED))
        gripped_off = centred_kind & (off_centre > OFF_CENTRE_CM)
        centred = centred_kind & (off_centre <= OFF_CENTRE_CM)
        rows[str(k)] = {
            "episodes": len(chosen),
            "z_error_cm_median": float(np.median(error)),
            "off_centre_episodes": int(gripped_off.sum()),
            "z_error_cm_median_off_centre": _median(error[gripped_off]),
            "centred_episodes": int(centred.sum()),
            "z_error_cm_median_centred": _median(error[centred]),
            "z_error_cm_p10": float(np.percentile(error, 10)),
            "over_1cm_low": int(np.sum(error < -1.0)),
            "per_cm_hand_raise_median": float(np.median(raised - read) / (HAND_RAISE_M * 100)),
            "per_cm_opening_median": float(np.median(widened - read) / (OPENING_WIDEN_M * 100)),
        }
    return {"steps_after_lift": rows}


def _fmt(value: float | None) -> str:
    return "-" if value is None else f"{value:+.2f}"


def main() -> None:
    """Write OUT.json atomically and print one line per step after the lift."""
    from automa_dsl.files import atomic_write_text

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint")
    parser.add_argument("dataset")
    parser.add_argument("out")
    parser.add_argument("--split", choices=("val", "all"), default="all")
    parser.add_argument("--split-of", help="with --split val: that run's validation demos")
    parser.add_argument("--episodes", choices=("demos", "policy", "both"), default="policy")
    parser.add_argument("--demos", type=int, default=None, help="at most this many episodes")
    parser.add_argument("--after", type=int, default=12)
    args = parser.parse_args()
    if args.split_of and args.split != "val":
        parser.error("--split-of goes with --split val")
    loaded = load(
        args.checkpoint, args.dataset, args.split, args.episodes, args.demos, args.split_of
    )
    result = {
        "checkpoint": args.checkpoint,
        "dataset": args.dataset,
        "split": args.split,
        "split_of": args.split_of,
        "episodes": args.episodes,
        "episode_count": len(loaded.records),
        **report(loaded, args.dataset, args.after),
    }
    atomic_write_text(args.out, json.dumps(result, indent=1))
    print(f"{len(loaded.records)} {args.episodes} episodes ({args.split})")
    for k, row in result["steps_after_lift"].items():
        if not row["episodes"]:
            continue
        print(
            f"lift+{k:>2}: {row['episodes']:3d} holding, Offset z error median "
            f"{row['z_error_cm_median']:+.2f} cm (p10 {row['z_error_cm_p10']:+.2f}, "
            f"{row['over_1cm_low']} over 1 cm low; {row['off_centre_episodes']} held over "
            f"{OFF_CENTRE_CM} cm off the centre: {_fmt(row['z_error_cm_median_off_centre'])}, "
            f"{row['centred_episodes']} within: {_fmt(row['z_error_cm_median_centred'])}); "
            "per cm of hand raise "
            f"{row['per_cm_hand_raise_median']:+.2f}, per cm of opening "
            f"{row['per_cm_opening_median']:+.2f}"
        )


if __name__ == "__main__":
    main()
