"""Git on real repositories: install, `git diff`, `git log -p`, `git merge`, `automa log`."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import pytest

from automa_dsl import load
from automa_dsl.gitio import ATTRIBUTES_LINE, driver_settings
from tests.diff.conftest import BASE, LIBRARY, Repo, Result, edit

STACK = (LIBRARY / "stack.hier").read_text(encoding="utf-8")
STACK_DIST = (LIBRARY / "stack_dist.hier").read_text(encoding="utf-8")


def _config(repo: Repo, scope: str) -> dict[str, str]:
    out = repo.git("config", scope, "--get-regexp", r"^(diff|merge)\.automa\.", check=False).stdout
    return dict(line.split(" ", 1) for line in out.splitlines())


def test_install_is_idempotent_and_uninstall_removes_it(
    repo: Repo, cli: Callable[..., Result]
) -> None:
    repo.write(".gitattributes", "*.png binary\n")
    first = cli("git", "install", "--json")
    assert first.status == 0
    report = json.loads(first.out)
    assert report["scope"] == "local" and len(report["changed"]) == 5
    assert repo.read(".gitattributes") == f"*.png binary\n{ATTRIBUTES_LINE}\n"
    settings = _config(repo, "--local")
    assert settings == driver_settings()
    # The commands name this installation by absolute path, so git finds it outside a venv.
    assert settings["merge.automa.driver"].endswith(" merge %O %A %B %P")
    assert settings["merge.automa.driver"].startswith("/")

    again = cli("git", "install")
    assert again.status == 0 and "nothing to do" in again.out
    assert repo.read(".gitattributes").count(ATTRIBUTES_LINE) == 1

    gone = cli("git", "uninstall")
    assert gone.status == 0
    assert repo.read(".gitattributes") == "*.png binary\n"
    assert _config(repo, "--local") == {}
    assert "automa" not in (repo.path / ".git" / "config").read_text()
    assert "nothing to do" in cli("git", "uninstall").out


def test_global_install_uses_the_users_files(
    repo: Repo, git_env: Path, cli: Callable[..., Result]
) -> None:
    assert cli("git", "install", "--global").status == 0
    attributes = git_env / ".config" / "git" / "attributes"
    assert attributes.read_text() == ATTRIBUTES_LINE + "\n"
    assert _config(repo, "--global") == driver_settings()
    assert not (repo.path / ".gitattributes").exists()
    assert cli("git", "uninstall", "--global").status == 0
    assert not attributes.exists() and _config(repo, "--global") == {}


def test_install_outside_a_repository_says_what_to_do(
    tmp_path: Path, git_env: Path, cli: Callable[..., Result], monkeypatch: pytest.MonkeyPatch
) -> None:
    outside = tmp_path / "plain"
    outside.mkdir()
    monkeypatch.chdir(outside)
    result = cli("git", "install")
    assert result.status == 2
    assert "not inside a git repository" in result.err and "--global" in result.err


def _two_versions(repo: Repo, cli: Callable[..., Result]) -> None:
    assert cli("git", "install").status == 0
    repo.write("h/stack.hier", STACK)
    repo.commit("stack")
    repo.write("h/stack.hier", STACK_DIST)


def test_git_diff_prints_the_semantic_diff(repo: Repo, cli: Callable[..., Result]) -> None:
    _two_versions(repo, cli)
    out = repo.git("diff", "--", "h/stack.hier").stdout
    assert out.startswith("diff --automa a/h/stack.hier b/h/stack.hier\n")
    assert "> module RedLoc renamed to TopLoc" in out
    assert "> module GreenLoc renamed to BotLoc" in out
    assert "~ Top: type category(red) -> category(red, green, blue, yellow)" in out
    assert "~ version 1 -> 3" in out
    # No line-diff noise: the realigned columns and comments are not shown.
    assert "@@" not in out and "+# " not in out
    repo.commit("grow")
    shown = repo.git("diff", "HEAD~1", "HEAD").stdout
    assert "> module RedLoc renamed to TopLoc" in shown


def test_git_log_p_shows_changes_in_meaning(repo: Repo, cli: Callable[..., Result]) -> None:
    _two_versions(repo, cli)
    repo.commit("grow")
    out = repo.git("log", "-p", "-1").stdout
    assert "-module RedLoc : point2d <- Image@label, Top ~ detect(Top)" in out
    assert "+module TopLoc : point2d <- Image@label, Top ~ detect(Top)" in out
    assert "+version 3" in out
    # Comments are not part of the meaning, so they are not in the diff.
    assert "Stack one block" not in out
    ext = repo.git("log", "-p", "--ext-diff", "-1").stdout
    assert "> module RedLoc renamed to TopLoc" in ext


def test_a_comment_only_change_says_so(repo: Repo, cli: Callable[..., Result]) -> None:
    assert cli("git", "install").status == 0
    repo.write("p.hier", BASE)
    repo.commit("pick")
    repo.write("p.hier", BASE.replace("# the hand", "# the robot's hand"))
    out = repo.git("diff").stdout
    assert "no change in meaning" in out and "only in comments, order or layout" in out


def test_an_unparsable_version_falls_back_to_the_text_diff(
    repo: Repo, cli: Callable[..., Result]
) -> None:
    assert cli("git", "install").status == 0
    repo.write("p.hier", BASE)
    repo.commit("pick")
    repo.write("p.hier", BASE.replace("version 2", "version two"))
    result = repo.git("diff")
    assert "is not a hierarchy" in result.stdout
    assert "-  version 2\n+  version two" in result.stdout


def test_new_and_deleted_files(repo: Repo, cli: Callable[..., Result]) -> None:
    assert cli("git", "install").status == 0
    repo.write("p.hier", BASE)
    repo.git("add", "p.hier")
    added = repo.git("diff", "--cached").stdout
    assert "new hierarchy pick" in added and "+ module CTRL : action(7)" in added
    repo.commit("pick")
    (repo.path / "p.hier").unlink()
    assert "deleted hierarchy pick" in repo.git("diff").stdout


def _branches(repo: Repo, cli: Callable[..., Result], ours: str, theirs: str) -> None:
    assert cli("git", "install").status == 0
    repo.write("p.hier", BASE)
    repo.commit("base")
    repo.git("checkout", "-q", "-b", "feature")
    repo.write("p.hier", theirs)
    repo.commit("theirs")
    repo.git("checkout", "-q", "main")
    repo.write("p.hier", ours)
    repo.commit("ours")


def test_git_merge_of_two_new_modules_is_clean(repo: Repo, cli: Callable[..., Result]) -> None:
    anchor = "  module CTRL "
    ours = edit(BASE, anchor, "  module Grip : vector(1) <- EE ~ field(grip)  # ours\n" + anchor)
    theirs = edit(BASE, anchor, "  module Wrist : vector(3) <- EE ~ field(wrist)\n" + anchor)
    _branches(repo, cli, ours, theirs)
    # Without the driver git's line merge conflicts here: both add a line at one place.
    plain = repo.git("merge-file", "-p", "--", *_blobs(repo, ours, theirs), check=False)
    assert plain.returncode != 0
    result = repo.git("merge", "--no-edit", "feature", check=False)
    assert result.returncode == 0, result.stdout + result.stderr
    merged = load(repo.read("p.hier"))
    assert {"Grip", "Wrist"} <= {m.name for m in merged.modules}
    assert "# ours" in repo.read("p.hier")
    assert repo.git("status", "--porcelain").stdout == ""
    assert repo.automa("check", "p.hier").returncode == 0


def _blobs(repo: Repo, ours: str, theirs: str) -> list[str]:
    paths = []
    for name, text in (("o", ours), ("b", BASE), ("t", theirs)):
        paths.append(str(repo.write(f"../{name}.txt", text)))
    return paths


def test_git_merge_conflict_writes_markers(repo: Repo, cli: Callable[..., Result]) -> None:
    ours = edit(BASE, "category(red, green) <-", "category(red, green, blue) <-")
    theirs = edit(BASE, "category(red, green) <-", "category(red, green, yellow) <-")
    theirs = edit(theirs, "~ field(robot0_eef_pose)", "~ field(robot0_joint_pos)")
    _branches(repo, cli, ours, theirs)
    result = repo.git("merge", "--no-edit", "feature", check=False)
    assert result.returncode != 0
    assert "CONFLICT" in result.stdout
    assert (
        "automa merge: conflict in p.hier: module `Object`: type changed both ways" in result.stderr
    )
    assert repo.git("status", "--porcelain").stdout == "UU p.hier\n"
    text = repo.read("p.hier")
    assert text.count("<<<<<<< ours") == 1 and text.count(">>>>>>> theirs") == 1
    block = text[text.index("<<<<<<< ours") : text.index(">>>>>>> theirs")]
    assert "category(red, green, blue)" in block and "category(red, green, yellow)" in block
    # Theirs' other change merged cleanly outside the markers.
    assert "field(robot0_joint_pos)" in text.replace(block, "")


def test_automa_log_lists_each_commit_in_one_line(
    repo: Repo, cli: Callable[..., Result], monkeypatch: pytest.MonkeyPatch
) -> None:
    repo.write("h/stack.hier", STACK)
    repo.commit("stack")
    repo.write("h/stack.hier", STACK.replace("# Stack", "# Stack, reworded"))
    repo.commit("reword")
    repo.write("h/stack.hier", STACK_DIST)
    repo.commit("grow")
    repo.git("mv", "h/stack.hier", "h/stack_dist.hier")
    repo.commit("rename the file")
    result = cli("log", "h/stack_dist.hier")
    assert result.status == 0
    lines = result.out.splitlines()
    assert len(lines) == 4
    assert " rename the file: no change in meaning" in lines[0]
    assert " grow: " in lines[1] and "RedLoc -> TopLoc" in lines[1] and "version 1 -> 3" in lines[1]
    assert " reword: no change in meaning" in lines[2]
    assert " stack: new hierarchy stack: 3 inputs, 7 modules" in lines[3]
    # From anywhere: the repository is the file's, not the current folder's.
    elsewhere = repo.path.parent / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    far = cli("log", "-n", "2", str(repo.path / "h" / "stack_dist.hier"))
    assert far.status == 0 and far.out.splitlines() == lines[:2]
    outside = cli("log", str(elsewhere / "x.hier"))
    assert outside.status == 2 and "not inside a git repository" in outside.err
    monkeypatch.chdir(repo.path)
    records = json.loads(cli("log", "--json", "h/stack_dist.hier").out)
    assert [r["subject"] for r in records] == ["rename the file", "grow", "reword", "stack"]
    assert {
        "op": "renamed",
        "what": "module",
        "name": "TopLoc",
        "old": "RedLoc",
        "new": "TopLoc",
    } in records[1]["changes"]


def test_automa_diff_reads_revisions(repo: Repo, cli: Callable[..., Result]) -> None:
    repo.write("h/stack.hier", STACK)
    repo.commit("stack")
    repo.write("h/stack.hier", STACK_DIST)
    result = cli("diff", "--json", "HEAD:h/stack.hier", "h/stack.hier")
    assert result.status == 1
    assert {
        "op": "renamed",
        "what": "module",
        "name": "BotLoc",
        "old": "GreenLoc",
        "new": "BotLoc",
    } in json.loads(result.out)
    assert cli("diff", "HEAD:h/stack.hier", str(LIBRARY / "stack.hier")).status == 0
    missing = cli("diff", "HEAD:h/nope.hier", "h/stack.hier")
    assert missing.status == 2 and "cannot read `HEAD:h/nope.hier`" in missing.err
