"""Git for hierarchies: reading `REV:path`, a file's history, and the diff and merge drivers.

`automa git install` teaches git two things about `*.hier` files. `git diff`
runs an external diff command that prints the diff by meaning; `git log -p`
and `git show` never run external diff commands, so the driver also has a
textconv that turns each side into sorted facts, one a line, which git's own
line diff then compares. Merges go through `automa merge %O %A %B %P`.
"""

from __future__ import annotations

import os
import shlex
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from automa_dsl.files import atomic_write_text

DRIVER = "automa"
ATTRIBUTES_LINE = f"*.hier diff={DRIVER} merge={DRIVER}"
GIT_TIMEOUT_SECONDS = 120


class GitError(Exception):
    """A git command failed; the message is one line with a hint."""


def run_git(
    args: Sequence[str],
    cwd: str | os.PathLike[str] | None = None,
    check: bool = True,
) -> subprocess.CompletedProcess[bytes]:
    """Run git and capture its output; raise GitError (one line) when it fails."""
    try:
        result = subprocess.run(
            ["git", *args], cwd=cwd, capture_output=True, timeout=GIT_TIMEOUT_SECONDS, check=False
        )
    except FileNotFoundError:
        raise GitError("git is not installed; install it with `apt-get install git`") from None
    except subprocess.TimeoutExpired:
        raise GitError(f"`git {args[0]}` took longer than {GIT_TIMEOUT_SECONDS} s") from None
    if check and result.returncode != 0:
        raise GitError(_last_line(result.stderr) or f"`git {args[0]}` failed")
    return result


def _last_line(data: bytes) -> str:
    lines = [line.strip() for line in data.decode("utf-8", "replace").splitlines() if line.strip()]
    return lines[-1].removeprefix("fatal: ").removeprefix("error: ") if lines else ""


# --- reading files from git ---------------------------------------------------


def revision_spec(spec: str) -> tuple[str, str] | None:
    """`(REV, path)` when `spec` is `REV:path` and not an existing file, else None."""
    if spec == "-" or os.path.exists(spec) or ":" not in spec:
        return None
    revision, _, path = spec.partition(":")
    if not path:
        return None
    return revision, path


def show(revision: str, path: str, cwd: str | os.PathLike[str] | None = None) -> bytes:
    """The bytes of `path` at `revision` (`git show REV:path`), or GitError."""
    result = run_git(["show", "--no-textconv", f"{revision}:{path}"], cwd=cwd, check=False)
    if result.returncode != 0:
        reason = _last_line(result.stderr) or "git show failed"
        hint = ""
        if not path.startswith("./"):
            hint = (
                "; paths after `REV:` start at the repository's top folder, "
                "write `REV:./path` for one relative to here"
            )
        raise GitError(f"cannot read `{revision}:{path}`: {reason}{hint}")
    return result.stdout


def toplevel(cwd: str | os.PathLike[str] | None = None) -> Path:
    """The top folder of the repository around `cwd`, or GitError."""
    result = run_git(["rev-parse", "--show-toplevel"], cwd=cwd, check=False)
    if result.returncode != 0:
        where = f" ({cwd})" if cwd is not None else ""
        raise GitError(f"not inside a git repository{where}; run this in one")
    return Path(result.stdout.decode("utf-8").strip())


def repo_path(path: str, cwd: str | os.PathLike[str] | None = None) -> tuple[Path, str]:
    """The repository holding `path` and the path from its top folder (the file may be gone)."""
    absolute = Path(os.path.normpath(Path(cwd or os.getcwd()) / path))
    folder = absolute.parent
    while not folder.is_dir() and folder != folder.parent:
        folder = folder.parent
    top = toplevel(folder).resolve()
    located = folder.resolve() / absolute.relative_to(folder)
    try:
        return top, located.relative_to(top).as_posix()
    except ValueError:
        raise GitError(f"`{path}` is outside the repository at {top}") from None


@dataclass(frozen=True)
class Revision:
    """One commit that touched a file, with the file's path before and after it."""

    commit: str
    short: str
    date: str
    author: str
    subject: str
    path: str | None  # None: the commit deleted the file
    old_path: str | None  # None: the commit added the file


def file_history(
    path: str, cwd: str | os.PathLike[str] | None = None
) -> tuple[Path, list[Revision]]:
    """The repository and the commits that touched `path`, newest first, following renames."""
    top, current = repo_path(path, cwd)
    result = run_git(
        [
            "-c",
            "core.quotePath=false",
            "log",
            "--follow",
            "--name-status",
            "--date=short",
            "--format=%x1e%H%x1f%h%x1f%ad%x1f%an%x1f%s",
            "--",
            current,
        ],
        cwd=top,
    )
    revisions: list[Revision] = []
    for record in result.stdout.decode("utf-8", "replace").split("\x1e")[1:]:
        header, *rest = record.split("\n")
        commit, short, date, author, subject = (header.split("\x1f") + [""] * 5)[:5]
        new_path: str | None = current
        old_path: str | None = current
        for line in rest:
            fields = line.split("\t")
            if len(fields) < 2:
                continue
            status = fields[0][:1]
            if status in ("R", "C") and len(fields) >= 3:
                old_path, new_path = fields[1], fields[2]
            elif status == "A":
                old_path, new_path = None, fields[1]
            elif status == "D":
                old_path, new_path = fields[1], None
            else:
                old_path = new_path = fields[1]
            break
        revisions.append(Revision(commit, short, date, author, subject, new_path, old_path))
        if old_path is not None:
            current = old_path
    return top, revisions


# --- installing the drivers -----------------------------------------------------


def driver_command() -> str:
    """The shell command git should run for automa: this installation's, by absolute path."""
    script = Path(sys.executable).parent / "automa"
    if script.is_file() and os.access(script, os.X_OK):
        return shlex.quote(str(script))
    # -P: never let a folder named automa_dsl in the repository shadow the installed package.
    return f"{shlex.quote(sys.executable)} -P -m automa_dsl.cli"


def driver_settings(command: str | None = None) -> dict[str, str]:
    """The git config that `automa git install` writes."""
    command = command or driver_command()
    return {
        f"diff.{DRIVER}.command": f"{command} git diff-driver",
        f"diff.{DRIVER}.textconv": f"{command} git textconv",
        f"merge.{DRIVER}.name": "automa: merge .hier files by meaning",
        f"merge.{DRIVER}.driver": f"{command} merge %O %A %B %P",
    }


@dataclass
class InstallReport:
    """What `automa git install` or `uninstall` changed."""

    scope: str
    attributes_file: Path
    settings: dict[str, str]
    changed: list[str] = field(default_factory=list)


def global_attributes_file() -> Path:
    """The attributes file git reads for every repository of this user."""
    result = run_git(["config", "--path", "--get", "core.attributesFile"], check=False)
    configured = result.stdout.decode("utf-8").strip()
    if result.returncode == 0 and configured:
        return Path(configured).expanduser()
    base = os.environ.get("XDG_CONFIG_HOME") or os.path.join(os.path.expanduser("~"), ".config")
    return Path(base) / "git" / "attributes"


def _scope(global_: bool, cwd: str | os.PathLike[str] | None) -> tuple[str, Path]:
    if global_:
        return "--global", global_attributes_file()
    try:
        return "--local", toplevel(cwd) / ".gitattributes"
    except GitError:
        raise GitError(
            "not inside a git repository; run this in one, or use --global for all of yours"
        ) from None


def _config_get(scope: str, key: str, cwd: str | os.PathLike[str] | None) -> str | None:
    result = run_git(["config", scope, "--get", key], cwd=cwd, check=False)
    return result.stdout.decode("utf-8").rstrip("\n") if result.returncode == 0 else None


def install(global_: bool = False, cwd: str | os.PathLike[str] | None = None) -> InstallReport:
    """Write the attributes line and the driver config; change nothing already in place."""
    scope, attributes = _scope(global_, cwd)
    report = InstallReport(scope.lstrip("-"), attributes, driver_settings())
    if _add_attributes_line(attributes):
        report.changed.append(f"added `{ATTRIBUTES_LINE}` to {attributes}")
    for key, value in report.settings.items():
        if _config_get(scope, key, cwd) != value:
            run_git(["config", scope, key, value], cwd=cwd)
            report.changed.append(f"set {key}")
    return report


def uninstall(global_: bool = False, cwd: str | os.PathLike[str] | None = None) -> InstallReport:
    """Remove what `install` wrote; leave everything else alone."""
    scope, attributes = _scope(global_, cwd)
    report = InstallReport(scope.lstrip("-"), attributes, {})
    if _remove_attributes_line(attributes):
        report.changed.append(f"removed `{ATTRIBUTES_LINE}` from {attributes}")
    for key in driver_settings():
        if _config_get(scope, key, cwd) is not None:
            run_git(["config", scope, "--unset-all", key], cwd=cwd)
            report.changed.append(f"unset {key}")
    for section in (f"diff.{DRIVER}", f"merge.{DRIVER}"):
        # git leaves an empty section header behind `--unset`; drop it if nothing else is in it.
        left = run_git(
            ["config", scope, "--get-regexp", "^" + section.replace(".", r"\.") + r"\."],
            cwd=cwd,
            check=False,
        )
        if left.returncode != 0:
            run_git(["config", scope, "--remove-section", section], cwd=cwd, check=False)
    return report


def _read_text(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return ""
    except (OSError, UnicodeDecodeError) as error:
        raise GitError(f"cannot read {path}: {error}; fix or remove it and retry") from None


def _add_attributes_line(path: Path) -> bool:
    text = _read_text(path)
    if ATTRIBUTES_LINE in (line.strip() for line in text.splitlines()):
        return False
    if text and not text.endswith("\n"):
        text += "\n"
    atomic_write_text(path, text + ATTRIBUTES_LINE + "\n")
    return True


def _remove_attributes_line(path: Path) -> bool:
    text = _read_text(path)
    lines = text.splitlines(keepends=True)
    kept = [line for line in lines if line.strip() != ATTRIBUTES_LINE]
    if len(kept) == len(lines):
        return False
    remaining = "".join(kept)
    if remaining.strip():
        atomic_write_text(path, remaining)
    else:
        path.unlink()
    return True
