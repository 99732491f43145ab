"""`automa --help` and every sub-command's `--help` print without error; crashes say where."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

import pytest

from automa_dsl.cli import build_parser, main, report_native_crashes


def _commands() -> list[str]:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sorted(sub.choices)


def test_top_level_help_lists_every_command(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as stop:
        main(["--help"])
    assert stop.value.code == 0
    out = capsys.readouterr().out
    for name in ("check", "fmt", "compile", "train", "eval", "demo", "design", "lsp"):
        assert name in out


@pytest.mark.parametrize("command", _commands())
def test_command_help(command: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as stop:
        main([command, "--help"])
    assert stop.value.code == 0
    out = capsys.readouterr().out
    assert command in out
    # Descriptions are printed as written, help strings are %-formatted: neither may
    # leave an escaped percent sign behind.
    assert "%%" not in out


def test_a_native_crash_prints_the_python_stack(tmp_path: Path) -> None:
    # A segfault (as a collect once died in libc) must say where the Python code was.
    script = tmp_path / "crash.py"
    script.write_text(
        "import ctypes\n"
        "from automa_dsl.cli import report_native_crashes\n"
        "report_native_crashes()\n"
        "def read_null():\n"
        "    ctypes.string_at(0)\n"
        "read_null()\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "PYTHONFAULTHANDLER"}
    done = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, env=env, timeout=60
    )
    assert done.returncode != 0
    assert "Fatal Python error" in done.stderr
    assert "read_null" in done.stderr


def test_spawned_workers_inherit_the_crash_report(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("PYTHONFAULTHANDLER", raising=False)
    report_native_crashes()
    child = subprocess.run(
        [sys.executable, "-c", "import faulthandler; print(faulthandler.is_enabled())"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert child.stdout.strip() == "True"
