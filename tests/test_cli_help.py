"""`automa --help` and every sub-command's `--help` print without error."""

from __future__ import annotations

import argparse

import pytest

from automa_dsl.cli import build_parser, main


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
