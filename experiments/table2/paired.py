"""Compare two evaluations trial by trial: `python paired.py NEW.jsonl OLD.jsonl`.

Evaluations of policies trained on the same dataset use the same seeds, so each seed is a
pair. Prints the pairs only one of the two solved and the exact (binomial) McNemar p-value
of that split, which is what tells a real difference from seed luck.
"""

from __future__ import annotations

import json
import sys
from math import comb
from pathlib import Path


def outcomes(path: Path) -> dict[int, bool]:
    """Seed -> success, from an `automa eval --log` file."""
    found = {}
    for line in path.read_text().splitlines():
        trial = json.loads(line)
        found[int(trial["seed"])] = bool(trial["success"])
    return found


def mcnemar(only_new: int, only_old: int) -> float:
    """Two-sided exact McNemar p-value for the discordant pairs."""
    pairs = only_new + only_old
    if pairs == 0:
        return 1.0
    tail = sum(comb(pairs, i) for i in range(min(only_new, only_old) + 1))
    return min(1.0, 2 * tail / 2**pairs)


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print("usage: paired.py NEW.jsonl OLD.jsonl", file=sys.stderr)
        return 2
    new, old = outcomes(Path(argv[0])), outcomes(Path(argv[1]))
    seeds = [seed for seed in new if seed in old]
    only_new = sum(new[s] and not old[s] for s in seeds)
    only_old = sum(old[s] and not new[s] for s in seeds)
    print(
        f"{len(seeds)} paired trials: new {sum(new[s] for s in seeds)}, old "
        f"{sum(old[s] for s in seeds)}; only new {only_new}, only old {only_old}; "
        f"exact McNemar p = {mcnemar(only_new, only_old):.3f}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
