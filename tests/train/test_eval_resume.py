"""`automa eval --resume`: a killed or extended evaluation keeps its trials and reruns none."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from automa_robot.stages import STAGES
from tests.train.conftest import automa, train_lift

STAGE_FIELDS = ("stage", "closest_cm", "lift_cm", "goal_cm")


@pytest.fixture(scope="module")
def checkpoint(lift_data: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("eval-resume") / "run"
    assert train_lift(lift_data, out, "--steps", "1", "--batch-size", "2") == 0
    return out / "latest.ckpt"


def _eval(checkpoint: Path, log: Path, trials: int, *extra: str) -> int:
    return automa(
        "eval",
        str(checkpoint),
        "--trials",
        str(trials),
        "--max-steps",
        "2",
        "--log",
        str(log),
        "--quiet",
        "--json",
        *extra,
    )


def _lines(log: Path) -> list[str]:
    return log.read_text().splitlines()


def _logged(checkpoint: Path, folder: Path, capsys: pytest.CaptureFixture, trials: int) -> Path:
    """A trial log of `trials` fresh trials, its report already read."""
    log = folder / "eval.jsonl"
    assert _eval(checkpoint, log, trials) == 0
    capsys.readouterr()
    return log


def test_extending_keeps_the_logged_trials(
    checkpoint: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    log = _logged(checkpoint, tmp_path, capsys, 2)
    first = _lines(log)
    assert len(first) == 2 and all(json.loads(line)["policy_id"] for line in first)
    # Mark the logged trials so a rerun (which would rewrite them) shows.
    marked = [json.dumps({**json.loads(line), "seconds": 1e6}) for line in first]
    log.write_text("\n".join(marked) + "\n")

    assert _eval(checkpoint, log, 3, "--resume") == 0
    report = json.loads(capsys.readouterr().out)
    lines = _lines(log)
    assert report["trials"] == 3 and report["resumed"] == 2
    assert lines[:2] == marked
    assert [json.loads(line)["trial"] for line in lines] == [0, 1, 2]
    # The same three trials from scratch: the same seeds in the same order.
    fresh = tmp_path / "fresh.jsonl"
    assert _eval(checkpoint, fresh, 3) == 0
    assert [json.loads(line)["seed"] for line in _lines(fresh)] == [
        json.loads(line)["seed"] for line in lines
    ]


def test_trials_logged_without_stages_are_kept_and_counted_apart(
    checkpoint: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    log = _logged(checkpoint, tmp_path, capsys, 1)
    scored = json.loads(_lines(log)[0])
    assert scored["stage"] in ("none", *STAGES)
    # A log written before trials were scored by stage has no such fields.
    unscored = {k: v for k, v in scored.items() if k not in STAGE_FIELDS}
    log.write_text(json.dumps(unscored) + "\n")

    assert (
        automa(
            "eval",
            str(checkpoint),
            "--trials",
            "2",
            "--max-steps",
            "2",
            "--log",
            str(log),
            "--quiet",
            "--resume",
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "of 1 scored (2 in all)" in out
    summary = json.loads(log.with_suffix(".json").read_text())
    assert summary["resumed"] == 1 and summary["stages"]["scored"] == 1
    assert json.loads(_lines(log)[0])["stage"] is None


def test_a_cut_off_last_line_runs_again(
    checkpoint: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    log = tmp_path / "eval.jsonl"
    assert _eval(checkpoint, log, 2) == 0
    whole = _lines(log)
    log.write_text(whole[0] + "\n" + whole[1][: len(whole[1]) // 2])
    capsys.readouterr()
    assert _eval(checkpoint, log, 2, "--resume") == 0
    report = json.loads(capsys.readouterr().out)
    assert report["resumed"] == 1 and report["trials"] == 2
    lines = _lines(log)
    assert lines[0] == whole[0]
    assert json.loads(lines[1])["seed"] == json.loads(whole[1])["seed"]


def _one_line_error(capsys: pytest.CaptureFixture) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith("automa eval: error: ")
    return err


def _two_logged_trials(
    checkpoint: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> tuple[Path, str]:
    """A fresh log of two trials, and its text."""
    log = tmp_path / "eval.jsonl"
    assert _eval(checkpoint, log, 2) == 0
    capsys.readouterr()
    return log, log.read_text()


def test_a_log_of_another_evaluation_is_refused_and_kept(
    checkpoint: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    log, before = _two_logged_trials(checkpoint, tmp_path, capsys)
    # Another seed stream: trial 0 would get another seed.
    assert _eval(checkpoint, log, 2, "--resume", "--seed", "5") == 2
    assert f"{log}:1: trial 0 ran seed" in _one_line_error(capsys)
    # Fewer trials than the log holds: resuming would drop the extra ones.
    assert _eval(checkpoint, log, 1, "--resume") == 2
    assert f"{log}:2: trial 1" in _one_line_error(capsys)
    # Another checkpoint.
    other = [json.loads(line) for line in before.splitlines()]
    other[0]["policy_id"] = "0" * 16
    log.write_text("".join(json.dumps(record) + "\n" for record in other))
    assert _eval(checkpoint, log, 2, "--resume") == 2
    assert "another checkpoint" in _one_line_error(capsys)
    # Another chunk ensemble: the same weights would act differently.
    log.write_text(before)
    assert _eval(checkpoint, log, 2, "--resume", "--ensemble-decay", "-1") == 2
    assert "ran with --ensemble-decay 0.01, this evaluation's is -1" in _one_line_error(capsys)
    # Not a trial log at all (a bad line before the last).
    log.write_text("not json\n" + before)
    assert _eval(checkpoint, log, 2, "--resume") == 2
    assert f"{log}:1: not a trial record" in _one_line_error(capsys)
    assert log.read_text() == "not json\n" + before  # nothing was rewritten


def test_an_interrupted_evaluation_says_how_to_finish(
    checkpoint: Path, tmp_path: Path, capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    from automa_robot import rollout

    real = rollout.run_trial
    calls = []

    def stopped_on_the_second(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
        calls.append(args)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    log = tmp_path / "eval.jsonl"
    monkeypatch.setattr(rollout, "run_trial", stopped_on_the_second)
    assert _eval(checkpoint, log, 3) == 130
    err = capsys.readouterr().err.strip()
    assert err == (
        f"automa eval: interrupted after 1 of 3 trials; they are in {log}: "
        "the same command with --resume runs the rest"
    )
    assert len(_lines(log)) == 1
    monkeypatch.setattr(rollout, "run_trial", real)
    assert _eval(checkpoint, log, 3, "--resume") == 0
    report = json.loads(capsys.readouterr().out)
    assert report["resumed"] == 1 and report["trials"] == 3
    assert [json.loads(line)["trial"] for line in _lines(log)] == [0, 1, 2]


def test_a_binary_log_is_refused(
    checkpoint: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    log = tmp_path / "eval.jsonl"
    log.write_bytes(b"\xff\xfe\x00binary")
    assert _eval(checkpoint, log, 1, "--resume") == 2
    assert "cannot read it as a trial log" in _one_line_error(capsys)
    assert log.read_bytes() == b"\xff\xfe\x00binary"


def test_a_logged_evaluation_is_not_overwritten_by_accident(
    checkpoint: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    log, before = _two_logged_trials(checkpoint, tmp_path, capsys)
    assert _eval(checkpoint, log, 2) == 2
    err = _one_line_error(capsys)
    assert f"{log} already holds 2 logged trials" in err and "--overwrite" in err
    assert log.read_text() == before
    # --overwrite starts over: one trial now, the same first seed.
    assert _eval(checkpoint, log, 1, "--overwrite") == 0
    lines = _lines(log)
    first_seed = json.loads(before.splitlines()[0])["seed"]
    assert len(lines) == 1 and json.loads(lines[0])["seed"] == first_seed
    # An empty log is nothing to keep.
    log.write_text("")
    assert _eval(checkpoint, log, 1) == 0


def test_resume_and_overwrite_exclude_each_other(
    checkpoint: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    with pytest.raises(SystemExit) as stopped:
        _eval(checkpoint, tmp_path / "eval.jsonl", 1, "--resume", "--overwrite")
    assert stopped.value.code == 2
    assert "not allowed with argument" in capsys.readouterr().err


def test_a_log_that_cannot_be_written_is_one_line(
    checkpoint: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    folder = tmp_path / "a-folder"
    folder.mkdir()
    assert _eval(checkpoint, folder, 1) == 2
    assert f"{folder}: cannot write the trial log" in _one_line_error(capsys)
    assert folder.is_dir() and not any(folder.iterdir())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-folder"]  # no temp file left


def _children(pid: int) -> set[int]:
    """Processes whose parent is ``pid`` (Linux /proc)."""
    found = set()
    for task in Path(f"/proc/{pid}/task").glob("*"):
        children = task / "children"
        if children.exists():
            found |= {int(child) for child in children.read_text().split()}
    return found


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A zombie has exited and only waits to be reaped.
    stat = Path(f"/proc/{pid}/stat")
    return stat.exists() and stat.read_text().split(") ")[-1][:1] != "Z"


def _eval_until_logged(
    command: list[str], log: Path, trials: int
) -> tuple[subprocess.Popen, dict[str, str]]:
    """Start ``command`` and return it, still running, once ``log`` holds ``trials`` lines."""
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    process = subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and process.poll() is None:
        if log.exists() and len(_lines(log)) >= trials:
            break
        time.sleep(0.1)
    assert process.poll() is None, process.communicate()[1].decode()[-2000:]
    return process, env


def test_a_terminated_evaluation_stops_its_workers(checkpoint: Path, tmp_path: Path) -> None:
    log = tmp_path / "eval.jsonl"
    command = [str(Path(sys.executable).with_name("automa")), "eval", str(checkpoint)]
    command += ["--trials", "100", "--max-steps", "40", "--workers", "2", "--log", str(log)]
    command += ["--quiet"]
    # Stop it once both workers have run a trial: they are mid-episode from then on.
    process, _ = _eval_until_logged(command, log, 2)
    workers = _children(process.pid)
    assert workers, "the evaluation runs its trials in worker processes"
    process.send_signal(signal.SIGTERM)
    _, err = process.communicate(timeout=60)
    assert process.returncode == 130, err.decode()[-2000:]
    assert "the same command with --resume runs the rest" in err.decode()
    deadline = time.monotonic() + 15
    while time.monotonic() < deadline and any(_alive(pid) for pid in workers):
        time.sleep(0.2)
    assert not [pid for pid in workers if _alive(pid)], "no worker outlives the evaluation"
    assert all(json.loads(line)["trial"] >= 0 for line in _lines(log))


def test_a_crashed_worker_ends_the_evaluation_with_a_way_to_finish(
    checkpoint: Path, tmp_path: Path
) -> None:
    # MuJoCo's offscreen renderer now and then segfaults a worker.
    log = tmp_path / "eval.jsonl"
    command = [str(Path(sys.executable).with_name("automa")), "eval", str(checkpoint)]
    command += ["--trials", "8", "--max-steps", "40", "--workers", "2", "--log", str(log)]
    command += ["--quiet", "--json"]
    process, env = _eval_until_logged(command, log, 1)
    workers = [
        pid
        for pid in _children(process.pid)
        if b"spawn_main" in Path(f"/proc/{pid}/cmdline").read_bytes()
    ]
    os.kill(workers[0], signal.SIGSEGV)
    _, err = process.communicate(timeout=60)
    message = err.decode().strip().splitlines()[-1]
    assert process.returncode == 2, err.decode()[-2000:]
    assert "Traceback" not in err.decode()
    assert "an evaluation worker crashed after" in message
    assert "the same command with --resume runs the rest" in message
    finished = len(_lines(log))
    assert finished < 8
    resumed = subprocess.run(command + ["--resume"], env=env, capture_output=True, timeout=240)
    assert resumed.returncode == 0, resumed.stderr.decode()[-2000:]
    report = json.loads(resumed.stdout)
    assert report["trials"] == 8 and report["resumed"] == finished
