"""The command line: check, fmt, export, import and schema, with their exit statuses."""

from __future__ import annotations

import io
import json
import subprocess
import sys
from pathlib import Path

import jsonschema
import pytest

from automa_dsl import load
from automa_dsl.cli import main
from automa_dsl.formatter import format_text

from .support import LIBRARY, ROOT, VALID, edit, place

UNFORMATTED = VALID.replace("input Lang  : text", "input Lang : text").replace("  version 1\n", "")
INVALID = edit(VALID, "<- Image@label, Object ", "<- Image@label, Objet  ")
DIAGNOSTIC_KEYS = {"code", "severity", "message", "file", "line", "column", "hint"}


def write(folder: Path, name: str, text: str) -> Path:
    path = folder / name
    path.write_text(text, "utf-8")
    return path


def run(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    status = main(args)
    captured = capsys.readouterr()
    return status, captured.out, captured.err


def feed_stdin(monkeypatch: pytest.MonkeyPatch, data: bytes) -> None:
    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO(data), encoding="utf-8"))


# --- check -----------------------------------------------------------------------------


def test_check_exit_statuses(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    valid = write(tmp_path, "valid.hier", VALID)
    invalid = write(tmp_path, "invalid.hier", INVALID)
    (tmp_path / "gone.hier").symlink_to(tmp_path / "nowhere.hier")
    assert run(["check", str(valid)], capsys)[0] == 0
    status, out, _ = run(["check", str(invalid)], capsys)
    line, column = place(INVALID, "module ObjLoc", "Objet")
    assert status == 1
    assert f"{invalid}:{line}:{column}: error[E102]: source `Objet` is not defined" in out
    assert "= hint: did you mean `Object`?" in out
    status, _, err = run(["check", str(tmp_path / "gone.hier")], capsys)
    assert status == 2 and "cannot read" in err
    # A folder: every file is checked; the worst status wins.
    status, out, err = run(["check", str(tmp_path)], capsys)
    assert status == 2 and "E102" in out and "checked 3 files" in err


def test_check_warnings_alone_pass(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    text = edit(VALID, "<- ObjLoc, Arm ", "<- ObjLoc      ")
    status, out, _ = run(["check", str(write(tmp_path, "w.hier", text))], capsys)
    assert status == 0 and "warning[W102]" in out


def test_check_missing_path_is_a_one_line_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    status, out, err = run(["check", str(tmp_path / "missing.hier")], capsys)
    assert status == 2 and out == ""
    assert err.count("\n") == 1 and "no such file" in err


def test_check_json_has_the_documented_shape(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    invalid = write(tmp_path, "invalid.hier", INVALID)
    status, out, _ = run(["check", "--json", str(invalid)], capsys)
    records = json.loads(out)
    assert status == 1
    assert [set(record) for record in records] == [DIAGNOSTIC_KEYS] * len(records)
    error = next(r for r in records if r["code"] == "E102")
    line, column = place(INVALID, "module ObjLoc", "Objet")
    assert error == {
        "code": "E102",
        "severity": "error",
        "message": "source `Objet` is not defined",
        "file": str(invalid),
        "line": line,
        "column": column,
        "hint": "did you mean `Object`?",
    }
    # The same codes and places as the rendered form.
    _, text_out, _ = run(["check", str(invalid)], capsys)
    for record in records:
        assert f"{record['line']}:{record['column']}: {record['severity']}[{record['code']}]" in (
            text_out
        )


def test_check_json_for_an_unreadable_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "gone.hier").symlink_to(tmp_path / "nowhere.hier")
    status, out, _ = run(["check", "--json", str(tmp_path / "gone.hier")], capsys)
    [record] = json.loads(out)
    assert status == 2 and record["code"] == "E000" and set(record) == DIAGNOSTIC_KEYS


def test_check_hash_prints_the_semantic_hash(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = write(tmp_path, "a.hier", UNFORMATTED)
    status, out, _ = run(["check", "--hash", str(path)], capsys)
    assert status == 0
    assert out == f"{load(VALID).hash}  {path}\n"
    status, out, _ = run(["check", "--hash", "--json", str(path)], capsys)
    assert json.loads(out) == {"diagnostics": [], "hashes": {str(path): load(VALID).hash}}


# --- fmt ---------------------------------------------------------------------------------


def test_fmt_check_lists_files_and_changes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    clean = write(tmp_path, "clean.hier", VALID)
    messy = write(tmp_path, "messy.hier", UNFORMATTED)
    assert run(["fmt", "--check", str(clean)], capsys)[0] == 0
    status, out, _ = run(["fmt", "--check", str(tmp_path)], capsys)
    assert status == 1 and out == f"would reformat {messy}\n"
    assert messy.read_text("utf-8") == UNFORMATTED


def test_fmt_diff_shows_the_change(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    messy = write(tmp_path, "messy.hier", UNFORMATTED)
    status, out, _ = run(["fmt", "--diff", str(messy)], capsys)
    assert status == 1
    assert "+  version 1\n" in out and "-  input Lang : text(tokens=8)\n" in out
    assert "+  input Lang  : text(tokens=8)\n" in out
    assert messy.read_text("utf-8") == UNFORMATTED


def test_fmt_rewrites_in_place_keeping_comments(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    messy = write(tmp_path, "messy.hier", UNFORMATTED.replace("~ action", "~ action  # go"))
    assert run(["fmt", str(messy)], capsys)[0] == 0
    assert messy.read_text("utf-8") == format_text(VALID.replace("~ action", "~ action  # go"))
    assert "# go" in messy.read_text("utf-8") and "# Pick the named block." in messy.read_text()


def test_fmt_stdin_to_stdout(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    feed_stdin(monkeypatch, UNFORMATTED.encode("utf-8"))
    status, out, _ = run(["fmt", "-"], capsys)
    assert status == 0 and out == VALID


def test_fmt_refuses_a_file_that_does_not_parse(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    broken = write(tmp_path, "broken.hier", edit(VALID, "~ detect(Object)", "~ detect(Object"))
    before = broken.read_text("utf-8")
    status, _, err = run(["fmt", str(broken)], capsys)
    assert status == 2 and "error[E001]" in err
    assert broken.read_text("utf-8") == before


# --- export, import, schema -------------------------------------------------------------


def test_export_import_round_trip(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    source = write(tmp_path, "a.hier", (LIBRARY / "stack_dist.hier").read_text("utf-8"))
    status, out, _ = run(["export", "--json", str(source)], capsys)
    assert status == 0
    exported = write(tmp_path, "a.json", out)
    status, out, _ = run(["import", str(exported)], capsys)
    assert status == 0
    assert out == load(source).canonical_text()
    assert load(out) == load(source)


def test_import_rejects_a_string_with_a_line_break(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = json.loads(load(VALID).model_dump_json())
    data["instruction"] = "pick the\n{object}"
    path = write(tmp_path, "bad.json", json.dumps(data))
    status, out, _ = run(["import", "--json", str(path)], capsys)
    [record] = json.loads(out)
    assert status == 1
    assert record["code"] == "E001" and "line break" in record["message"]


def test_import_rejects_what_the_schema_forbids(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = write(tmp_path, "bad.json", json.dumps({"name": "x", "inputs": "none"}))
    status, out, _ = run(["import", "--json", str(path)], capsys)
    assert status == 1 and {record["code"] for record in json.loads(out)} == {"E001"}
    status, _, err = run(["import", str(tmp_path / "missing.json")], capsys)
    assert status == 2 and err.count("\n") == 1


def test_import_from_stdin(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    feed_stdin(monkeypatch, load(VALID).model_dump_json().encode("utf-8"))
    status, out, _ = run(["import", "-"], capsys)
    assert status == 0 and load(out) == load(VALID)


def test_schema_is_a_json_schema_that_accepts_an_export(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    status, out, _ = run(["schema"], capsys)
    schema = json.loads(out)
    assert status == 0
    jsonschema.Draft202012Validator.check_schema(schema)
    validator = jsonschema.Draft202012Validator(schema)
    for path in sorted(LIBRARY.glob("*.hier")):
        _, exported, _ = run(["export", "--json", str(path)], capsys)
        validator.validate(json.loads(exported))
    with pytest.raises(jsonschema.ValidationError):
        validator.validate({"name": "x", "instruction": "y", "inputs": [{"name": "a"}]})


# --- the library, through the installed command ------------------------------------------


def test_the_library_checks_and_is_formatted() -> None:
    command = [sys.executable, "-m", "automa_dsl.cli"]
    checked = subprocess.run(
        [*command, "check", "hierarchies/"], cwd=ROOT, capture_output=True, text=True
    )
    assert checked.returncode == 0, checked.stdout + checked.stderr
    formatted = subprocess.run(
        [*command, "fmt", "--check", "hierarchies/"], cwd=ROOT, capture_output=True, text=True
    )
    assert formatted.returncode == 0, formatted.stdout + formatted.stderr
