"""`automa design` end to end: the prompt, JSON reports, transcripts and replay, bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from automa_dsl import load
from automa_dsl.design import read_transcript

from .conftest import LIBRARY, STACK, TRANSCRIPTS, recorded_answers
from .llm_server import ChatServer, Reply


def test_show_prompt_sends_nothing(run_cli) -> None:
    with ChatServer([]) as server:
        status, out, _ = run_cli(
            "design",
            "put the milk in its bin",
            "--example",
            STACK,
            "--backend",
            "openai",
            "--url",
            server.url,
            "--model",
            "m",
            "--show-prompt",
        )
    assert status == 0
    assert server.requests == []
    assert 'Design a task hierarchy for the instruction: "put the milk in its bin"' in out
    # The language summary, derived from the checker's label table.
    assert (
        "`point2d`: a pixel location (u, v) in the image the module attends to; labels: "
        "`detect`, `field`" in out
    )
    # The project page's label APIs, mapped onto the language's labels, and its rule.
    assert "`get_from_language(query)`" in out and '`~ ask("query")`' in out
    assert "`get_from_image(target)`" in out and "`~ detect(M)`" in out
    assert "no two modules share the same (input, output) pair" in out
    # The reference hierarchy, as written (comments included).
    assert (LIBRARY / "stack.hier").read_text().splitlines()[0] in out


def test_show_prompt_json_is_the_request_messages(run_cli, tmp_path: Path) -> None:
    h5py = pytest.importorskip("h5py")
    dataset = tmp_path / "d.hdf5"
    with h5py.File(dataset, "w") as handle:
        handle.create_dataset("data/demo_0/obs/agentview_image", data=np.zeros((2, 4, 4, 3), "u1"))
    status, out, _ = run_cli(
        "design",
        "lift the red block",
        "--example",
        STACK,
        "--frames",
        str(dataset),
        "--show-prompt",
        "--json",
        "--structured",
    )
    assert status == 0
    payload = json.loads(out)
    assert [m["role"] for m in payload["messages"]] == ["system", "user"]
    parts = payload["messages"][1]["content"]
    assert [p["type"] for p in parts] == ["text", "image_url", "image_url"]
    assert "follows this JSON Schema" in parts[0]["text"]
    assert payload["response_format"]["type"] == "json_schema"
    status, text, _ = run_cli(
        "design",
        "lift the red block",
        "--example",
        STACK,
        "--frames",
        str(dataset),
        "--show-prompt",
    )
    assert "[image: demo_0/obs/agentview_image frame 1, 4x4 PNG" in text
    assert "base64" not in text


def test_json_report(run_cli) -> None:
    status, out, _ = run_cli("design", "pick the fanta", "--example", STACK, "--json")
    assert status == 0
    report = json.loads(out)
    assert report["ok"] and report["name"] == "tabletop" and report["backend"] == "template"
    assert report["hash"] == load(report["text"]).hash
    assert report["rounds"][0]["ok"] and report["rounds"][0]["diagnostics"] == []


def test_json_report_of_a_failure(run_cli) -> None:
    status, out, _ = run_cli(
        "design",
        "stack the red block on the green block",
        "--example",
        STACK,
        "--backend",
        "replay",
        "--transcript",
        str(TRANSCRIPTS / "never_valid.json"),
        "--json",
    )
    assert status == 1
    report = json.loads(out)
    assert not report["ok"] and "after 3 rounds" in report["stopped"]
    errors = [
        d["code"] for r in report["rounds"] for d in r["diagnostics"] if d["severity"] == "error"
    ]
    assert errors == ["E203", "E202", "E302"]


def test_record_then_replay_reproduces_the_design(run_cli, tmp_path: Path) -> None:
    record, first_out, second_out = (tmp_path / n for n in ("t.json", "a.hier", "b.hier"))
    with ChatServer([Reply(a) for a in recorded_answers("repair_lift.json")]) as server:
        status, _, err = run_cli(
            "design",
            "lift the red block",
            "--example",
            STACK,
            "--backend",
            "openai",
            "--url",
            server.url,
            "--model",
            "m",
            "--record",
            str(record),
            "-o",
            str(first_out),
        )
    assert status == 0, err
    transcript = read_transcript(record)
    assert transcript.model == "m" and transcript.backend == "openai"
    assert [r.ok for r in transcript.rounds] == [False, True]
    assert "E301" in (transcript.rounds[0].problems or "")
    assert [m["role"] for m in transcript.messages] == ["system", "user", "assistant", "user"]
    status, _, err = run_cli(
        "design",
        "lift the red block",
        "--example",
        STACK,
        "--backend",
        "replay",
        "--transcript",
        str(record),
        "-o",
        str(second_out),
    )
    assert status == 0, err
    assert second_out.read_text() == first_out.read_text()
    assert transcript.result is not None
    assert transcript.result["hash"] == load(second_out).hash


def test_a_failed_design_is_still_recorded(run_cli, tmp_path: Path) -> None:
    record = tmp_path / "t.json"
    status, _, _ = run_cli(
        "design",
        "stack the red block on the green block",
        "--example",
        STACK,
        "--backend",
        "replay",
        "--transcript",
        str(TRANSCRIPTS / "never_valid.json"),
        "--record",
        str(record),
    )
    assert status == 1
    saved = read_transcript(record)
    assert len(saved.rounds) == 3 and saved.result is not None and not saved.result["ok"]


def test_transcripts_keep_frames_as_digests(run_cli, tmp_path: Path) -> None:
    h5py = pytest.importorskip("h5py")
    dataset, record = tmp_path / "d.hdf5", tmp_path / "t.json"
    with h5py.File(dataset, "w") as handle:
        handle.create_dataset("data/demo_0/obs/agentview_image", data=np.ones((3, 4, 4, 3), "u1"))
    status, _, _ = run_cli(
        "design",
        "lift the red block",
        "--example",
        STACK,
        "--frames",
        str(dataset),
        "--record",
        str(record),
    )
    assert status == 0
    text = record.read_text()
    assert "base64" not in text
    parts = json.loads(text)["messages"][1]["content"]
    assert [p["type"] for p in parts] == ["text", "image", "image", "image"]
    assert all(len(p["sha256"]) == 64 for p in parts[1:])


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--backend", "replay"], "--backend replay needs --transcript FILE"),
        (
            ["--backend", "replay", "--transcript", str(TRANSCRIPTS / "repair_lift.json")],
            'was recorded for "lift the red block", not "put the milk in its bin"',
        ),
        (["--backend", "replay", "--transcript", STACK], "is not a design transcript: not JSON"),
        (["--url", "http://127.0.0.1:1"], "--url is for --backend openai"),
        (["--transcript", "t.json"], "--transcript is for --backend replay"),
        (["-o", str(LIBRARY)], "is a folder"),
        (["--instruction", "  "], "the instruction is empty"),
    ],
)
def test_bad_input_is_one_line_with_a_fix(run_cli, args: list[str], says: str) -> None:
    instruction = "put the milk in its bin"
    if args[:1] == ["--instruction"]:
        instruction, args = args[1], args[2:]
    status, out, err = run_cli("design", instruction, "--example", STACK, *args)
    assert status == 2
    assert out == ""
    assert says in err and err.count("\n") == 1, err


def test_replay_runs_out_of_answers(run_cli) -> None:
    status, _, err = run_cli(
        "design",
        "stack the red block on the green block",
        "--example",
        STACK,
        "--backend",
        "replay",
        "--transcript",
        str(TRANSCRIPTS / "never_valid.json"),
        "--rounds",
        "4",
    )
    assert status == 2
    assert "holds 3 answers and round 4 needs another; replay with --rounds 3" in err


def test_the_example_must_check(run_cli, tmp_path: Path) -> None:
    broken = tmp_path / "broken.hier"
    broken.write_text((LIBRARY / "lift.hier").read_text().replace("<- EE", "<- EEF"))
    status, _, err = run_cli("design", "lift the red block", "--example", str(broken))
    assert status == 2 and "does not check (1 error); run `automa check" in err
    status, _, err = run_cli("design", "lift the red block", "--example", str(tmp_path / "no"))
    assert status == 2 and "no such file" in err
