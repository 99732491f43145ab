"""Sort successes by how far the expert would turn the hand for each trial's object.

    python experiments/table2/turn_success.py EVAL_LOG [EVAL_LOG ...]

Resets each logged trial's episode from its seed (the logs of one evaluation seed stream
share their seeds) and reads the scripted expert's grasp yaw, the turn from the hand's home
yaw to close across the object's narrow side; prints, for each object, the trials solved
over all the logs with a turn under 30 degrees, 30-60 and beyond. A policy that turns too
little fails more the larger the turn.
"""

from __future__ import annotations

import json
import sys

import numpy as np

BANDS = ((0.0, 30.0), (30.0, 60.0), (60.0, 91.0))


def main(logs: list[str]) -> int:
    """Print the table."""
    from automa_robot.experts import SortExpert
    from automa_robot.tasks import TaskEnv

    trials = [[json.loads(line) for line in open(log) if line.strip()] for log in logs]
    task_env = TaskEnv("sort", "Panda", 128, "agentview")
    turn: dict[int, tuple[str, float]] = {}
    try:
        for trial in (t for log in trials for t in log):
            if trial["seed"] not in turn:
                task_env.reset(trial["seed"])
                expert = SortExpert(task_env)
                degrees = float(np.degrees(expert.grasp_yaw() - expert.home_yaw))
                turn[trial["seed"]] = (expert.name, abs(degrees))
    finally:
        task_env.close()
    print("| object | " + " | ".join(f"turn {lo:.0f}-{hi:.0f}" for lo, hi in BANDS) + " |")
    print("|---" * (len(BANDS) + 1) + "|")
    for name in sorted({name for name, _ in turn.values()}):
        cells = []
        for low, high in BANDS:
            band = [
                t["success"]
                for log in trials
                for t in log
                if turn[t["seed"]][0] == name and low <= turn[t["seed"]][1] < high
            ]
            cells.append(f"{sum(band)}/{len(band)}")
        print(f"| {name} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
