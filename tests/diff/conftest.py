"""Shared fixtures: small hierarchies to edit, the CLI in-process, and real git repositories."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from automa_dsl.cli import main

ROOT = Path(__file__).resolve().parents[2]
LIBRARY = ROOT / "hierarchies"

# A hierarchy with a bit of everything, for small edits in diff and merge tests.
BASE = """\
# a header comment
hierarchy pick {
  version 2
  parent lift
  instruction "pick the {object} block"

  input Lang  : text(tokens=8)
  input Image : image(64, patch=16)
  input EE    : vector(7)  # the hand

  module Object : category(red, green) <- Lang@label          ~ slot(object)
  module ObjLoc : point2d              <- Image@label, Object ~ detect(Object)
  module Arm    : vector(7)            <- EE                  ~ field(robot0_eef_pose)
  module CTRL   : action(7)            <- Object, ObjLoc, Arm ~ action
    "Moves the hand to the object."

  output CTRL

  reuse from lift {
    RedLoc -> ObjLoc finetune
    Image            freeze
  }
}
"""


@dataclass
class Result:
    """What one CLI run printed and returned."""

    status: int
    out: str
    err: str


@pytest.fixture
def cli(capsys: pytest.CaptureFixture[str]) -> Callable[..., Result]:
    """Run `automa ARGS...` in this process."""

    def run(*args: str) -> Result:
        capsys.readouterr()
        status = main(list(args))
        captured = capsys.readouterr()
        return Result(status, captured.out, captured.err)

    return run


@dataclass
class Repo:
    """A git repository in a temp folder, with helpers that fail loudly."""

    path: Path

    def git(self, *args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
        """Run git here; raise with its output if it fails and `check`."""
        result = subprocess.run(
            ["git", *args], cwd=self.path, capture_output=True, text=True, timeout=120
        )
        if check and result.returncode != 0:
            raise AssertionError(f"git {' '.join(args)} failed:\n{result.stdout}{result.stderr}")
        return result

    def write(self, name: str, text: str) -> Path:
        """Write a file in the work tree."""
        path = self.path / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
        return path

    def read(self, name: str) -> str:
        """Read a file of the work tree."""
        return (self.path / name).read_text(encoding="utf-8")

    def commit(self, message: str, *paths: str) -> None:
        """Stage `paths` (or everything) and commit."""
        self.git("add", *(paths or ("-A",)))
        self.git("commit", "-q", "-m", message)

    def automa(self, *args: str) -> subprocess.CompletedProcess[str]:
        """Run the installed `automa` here, as a user would."""
        return subprocess.run(
            [sys.executable, "-P", "-m", "automa_dsl.cli", *args],
            cwd=self.path,
            capture_output=True,
            text=True,
            timeout=120,
        )


@pytest.fixture
def git_env(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A private HOME and git identity, so no user or system config leaks in or out."""
    if shutil.which("git") is None:
        pytest.skip("git is not installed")
    home = tmp_path / "home"
    home.mkdir()
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.delenv("XDG_CONFIG_HOME", raising=False)
    monkeypatch.delenv("GIT_DIR", raising=False)
    monkeypatch.delenv("GIT_WORK_TREE", raising=False)
    monkeypatch.setenv("GIT_CONFIG_NOSYSTEM", "1")
    monkeypatch.setenv("NO_COLOR", "1")
    monkeypatch.setenv("GIT_PAGER", "cat")
    for role in ("AUTHOR", "COMMITTER"):
        monkeypatch.setenv(f"GIT_{role}_NAME", "Test Author")
        monkeypatch.setenv(f"GIT_{role}_EMAIL", "author@example.com")
        monkeypatch.setenv(f"GIT_{role}_DATE", "2024-01-01T12:00:00+00:00")
    return home


@pytest.fixture
def repo(tmp_path: Path, git_env: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Repo]:
    """An empty repository on branch `main`, the current folder for the test."""
    path = tmp_path / "repo"
    path.mkdir()
    subprocess.run(["git", "init", "-q", "-b", "main", str(path)], check=True, timeout=60)
    monkeypatch.chdir(path)
    yield Repo(path)


def edit(text: str, old: str, new: str) -> str:
    """Replace `old` (which must be there exactly once) with `new`."""
    assert text.count(old) == 1, f"expected one {old!r}"
    return text.replace(old, new)


def environment_without_dot(tmp_path: Path) -> dict[str, str]:
    """An environment whose PATH has no `dot`."""
    empty = tmp_path / "no-dot"
    empty.mkdir(exist_ok=True)
    env = dict(os.environ)
    env["PATH"] = str(empty)
    return env
