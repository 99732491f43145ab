"""Where an evaluation's trials failed, per named object: the stage and whether it tipped.

    python experiments/table2/failures.py logs/eval_sort_RUN.jsonl [MORE.jsonl ...]

Reads `automa eval`'s per-trial logs (all of them together) and prints, for each object the
instructions name, how many trials it had, how many succeeded, and the failures by the
furthest stage they got to, each split into those where the named object was knocked over
(tilted past 45 degrees while down: `tilt_deg`) and the rest. Logs written before the tilt
was measured count their failures as not measured.
"""

from __future__ import annotations

import json
import sys
from collections import Counter
from pathlib import Path

from automa_robot.stages import TIPPED_DEG

FAILED_AT = ("none", "reached", "lifted", "carried")


def named_object(instruction: str) -> str:
    """The object an instruction of the form "put the X in its bin" names."""
    words = instruction.split()
    return words[2] if len(words) > 2 else instruction


def tally(paths: list[Path]) -> dict[str, Counter]:
    """Per object: trials, successes and failures keyed (stage, tipped / upright / unmeasured)."""
    found: dict[str, Counter] = {}
    for path in paths:
        for line in path.read_text().splitlines():
            if not line.strip():
                continue
            trial = json.loads(line)
            counts = found.setdefault(named_object(trial["instruction"]), Counter())
            counts["trials"] += 1
            if trial["success"]:
                counts["success"] += 1
                continue
            tilt = trial.get("tilt_deg")
            pose = "unmeasured" if tilt is None else "tipped" if tilt > TIPPED_DEG else "upright"
            counts[(trial.get("stage") or "none", pose)] += 1
    return found


def table(found: dict[str, Counter]) -> str:
    """A markdown table: one row per object and one for all; failures say how many tipped."""
    header = "| object | trials | success | " + " | ".join(f"failed {s}" for s in FAILED_AT) + " |"
    rows = [header, "|---" * (3 + len(FAILED_AT)) + "|"]
    total: Counter = Counter()
    for counts in found.values():
        total.update(counts)
    for name, counts in [*sorted(found.items()), ("all", total)]:
        cells = []
        for stage in FAILED_AT:
            tipped = counts[(stage, "tipped")]
            measured = tipped + counts[(stage, "upright")]
            failed = measured + counts[(stage, "unmeasured")]
            cells.append(f"{failed} ({tipped} tipped)" if measured else str(failed))
        rows.append(
            f"| {name} | {counts['trials']} | {counts['success']} | " + " | ".join(cells) + " |"
        )
    return "\n".join(rows)


def main() -> None:
    if len(sys.argv) < 2:
        sys.exit("usage: failures.py EVAL_LOG.jsonl [MORE.jsonl ...]")
    print(table(tally([Path(arg) for arg in sys.argv[1:]])))


if __name__ == "__main__":
    main()
