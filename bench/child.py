"""Run a bench script again in a fresh process and read the JSON line it prints last."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_child(script: str, arguments: list[str]) -> dict:
    """`script arguments` in a new interpreter (so no arm inherits another's heap); its result."""
    done = subprocess.run(
        [sys.executable, script, *arguments], capture_output=True, text=True, check=True, cwd=ROOT
    )
    return json.loads(done.stdout.strip().splitlines()[-1])
