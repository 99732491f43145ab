"""`automa git install|uninstall`: `git diff`, `git log -p` and `git merge` by meaning.

`diff-driver` and `textconv` are what git itself runs once the drivers are installed.
"""

from __future__ import annotations

import argparse
import difflib
import json
import os
import subprocess
import sys

from automa_dsl.cli import EXIT_OK, CommandError
from automa_dsl.gitio import GitError, InstallReport, install, uninstall
from automa_dsl.loader import Analysis, analyse_bytes
from automa_dsl.semantic_diff import diff, listing, render

NULL_FILE = "/dev/null"


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add `automa git` and its sub-commands."""
    parser = subparsers.add_parser(
        "git",
        help="install the git diff and merge drivers for .hier files",
        description="Teach git to diff and merge .hier files by meaning.",
    )
    actions = parser.add_subparsers(dest="git_command", metavar="ACTION", required=True)

    install = actions.add_parser(
        "install",
        help="write the .gitattributes line and the git config for the drivers",
        description="Write `*.hier diff=automa merge=automa` to .gitattributes and the driver "
        "config to .git/config (with --global: your attributes file and ~/.gitconfig). "
        "Running it again changes nothing.",
    )
    uninstall = actions.add_parser("uninstall", help="remove what `automa git install` wrote")
    for action, handler in ((install, run_install), (uninstall, run_uninstall)):
        action.add_argument(
            "--global", dest="global_", action="store_true", help="for every repository of yours"
        )
        action.add_argument("--json", action="store_true", help="print what changed as JSON")
        action.set_defaults(handler=handler)

    driver = actions.add_parser(
        "diff-driver",
        help="(run by git diff) print the diff by meaning",
        description="Git's external diff command: PATH OLD-FILE OLD-HEX OLD-MODE NEW-FILE "
        "NEW-HEX NEW-MODE.",
    )
    driver.add_argument("git_args", nargs="+", metavar="ARG")
    driver.set_defaults(handler=run_diff_driver)

    textconv = actions.add_parser(
        "textconv",
        help="(run by git log -p) print a hierarchy's meaning, one fact a line",
    )
    textconv.add_argument("path", metavar="FILE")
    textconv.set_defaults(handler=run_textconv)


def _report(report: InstallReport, as_json: bool, verb: str) -> None:
    if as_json:
        payload = {
            "scope": report.scope,
            "attributes_file": str(report.attributes_file),
            "settings": report.settings,
            "changed": report.changed,
        }
        print(json.dumps(payload, indent=2))
        return
    for line in report.changed:
        print(line)
    if not report.changed:
        print(f"nothing to do: the automa drivers are already {verb} ({report.scope})")


def run_install(args: argparse.Namespace) -> int:
    """Install the drivers for this repository or, with --global, for all."""
    try:
        report = install(global_=args.global_)
    except GitError as error:
        raise CommandError(str(error)) from None
    _report(report, args.json, "installed")
    return EXIT_OK


def run_uninstall(args: argparse.Namespace) -> int:
    """Remove the drivers."""
    try:
        report = uninstall(global_=args.global_)
    except GitError as error:
        raise CommandError(str(error)) from None
    _report(report, args.json, "removed")
    return EXIT_OK


def _read(path: str) -> bytes | None:
    if path == NULL_FILE:
        return None
    try:
        with open(path, "rb") as handle:
            return handle.read()
    except OSError as error:
        raise CommandError(f"cannot read `{path}`: {error.strerror}") from None


def _git_color() -> bool:
    """Colour when git's output goes to a terminal or its pager and color.diff allows it."""
    if "NO_COLOR" in os.environ:
        return False
    to_terminal = sys.stdout.isatty() or bool(os.environ.get("GIT_PAGER_IN_USE"))
    if not to_terminal:
        return False
    try:
        answer = subprocess.run(
            ["git", "config", "--get-colorbool", "color.diff", "true"],
            capture_output=True,
            timeout=10,
            check=False,
        )
    except (OSError, subprocess.TimeoutExpired):
        return True
    return answer.stdout.strip() != b"false"


def run_diff_driver(args: argparse.Namespace) -> int:
    """Print one file's diff by meaning for `git diff`; never fail, since git stops on failure."""
    values = args.git_args
    path = values[0]
    if len(values) < 7:
        # git passes only the path for an unmerged file.
        print(f"* Unmerged path {path}")
        return EXIT_OK
    new_path = values[7] if len(values) > 7 else path
    old_data, new_data = _read(values[1]), _read(values[4])
    color = _git_color()
    bold = (lambda text: f"\x1b[1m{text}\x1b[0m") if color else (lambda text: text)
    print(bold(f"diff --automa a/{path} b/{new_path}"))
    old = analyse_bytes(old_data, f"a/{path}") if old_data is not None else None
    new = analyse_bytes(new_data, f"b/{new_path}") if new_data is not None else None
    unreadable = [side for side in (old, new) if side is not None and side.hierarchy is None]
    if unreadable:
        _text_diff(old, new, path, new_path, unreadable[0])
        return EXIT_OK
    if old is None or new is None:
        side = new or old
        assert side is not None and side.hierarchy is not None
        sign, what = ("+", "new") if old is None else ("-", "deleted")
        print(bold(f"{what} hierarchy {side.hierarchy.name} ({side.file})"))
        for line in listing(side.hierarchy).splitlines():
            print(f"{sign} {line}")
        return EXIT_OK
    assert old.hierarchy is not None and new.hierarchy is not None
    changes = diff(old.hierarchy, new.hierarchy)
    title = "{}  ({}, version {})"
    text = render(
        changes,
        title.format(old.file, old.hierarchy.name, old.hierarchy.version),
        title.format(new.file, new.hierarchy.name, new.hierarchy.version),
        color,
    )
    if not changes and old.text != new.text:
        text += "(the text differs only in comments, order or layout)\n"
    sys.stdout.write(text)
    return EXIT_OK


def _text_diff(
    old: Analysis | None, new: Analysis | None, path: str, new_path: str, broken: Analysis
) -> None:
    reason = broken.diagnostics[0].message if broken.diagnostics else "it does not parse"
    print(f"(`{broken.file}` is not a hierarchy: {reason}; showing the text diff)")
    lines = difflib.unified_diff(
        (old.text if old else "").splitlines(keepends=True),
        (new.text if new else "").splitlines(keepends=True),
        f"a/{path}" if old else NULL_FILE,
        f"b/{new_path}" if new else NULL_FILE,
    )
    for line in lines:
        sys.stdout.write(line if line.endswith("\n") else line + "\n")


def run_textconv(args: argparse.Namespace) -> int:
    """Print a hierarchy's meaning for git's line diff; a file that does not parse, as it is."""
    data = _read(args.path) or b""
    analysis = analyse_bytes(data, args.path)
    if analysis.hierarchy is None:
        sys.stdout.write(analysis.text)
        return EXIT_OK
    sys.stdout.write("# the meaning of this hierarchy, one fact a line (automa)\n")
    sys.stdout.write(listing(analysis.hierarchy))
    return EXIT_OK
