"""Shared fixtures for the design tests: the library, recorded transcripts, a CLI runner."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import pytest

import automa_dsl.commands._common  # noqa: F401
from automa_dsl.cli import main

# `use_color(stream=sys.stdout)` binds its default stream at import: import it here, before a
# test swaps sys.stdout for a capture that it closes afterwards.

ROOT = Path(__file__).resolve().parents[2]
LIBRARY = ROOT / "hierarchies"
TRANSCRIPTS = Path(__file__).resolve().parent / "transcripts"
STACK = str(LIBRARY / "stack.hier")


def recorded_answers(name: str) -> list[str]:
    """The answers of a recorded transcript, in order."""
    data = json.loads((TRANSCRIPTS / name).read_text(encoding="utf-8"))
    return [entry["answer"] for entry in data["rounds"]]


@pytest.fixture
def run_cli(capsys: pytest.CaptureFixture[str]) -> Callable[..., tuple[int, str, str]]:
    """Run `automa ARGS...` in-process; return (exit status, stdout, stderr)."""

    def run(*args: str) -> tuple[int, str, str]:
        capsys.readouterr()
        status = main(list(args))
        out, err = capsys.readouterr()
        return status, out, err

    return run


@pytest.fixture(autouse=True)
def _no_llm_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    # A developer's own server settings must not leak into the tests.
    for name in ("AUTOMA_LLM_URL", "AUTOMA_LLM_MODEL", "AUTOMA_LLM_KEY"):
        monkeypatch.delenv(name, raising=False)
