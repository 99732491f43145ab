"""A killed collect loses no finished demo, and re-running completes the file."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py

from automa_robot.collect import parts_dir
from automa_robot.dataset import demo_names, stored_episodes

# The installed entry point, as users run it.
AUTOMA = [str(Path(sys.executable).with_name("automa"))]
DEMOS = 4


def finished_episodes(out: Path) -> set[int]:
    """Episodes already safe on disk: in the dataset or in finished part files."""
    episodes = set()
    if out.exists():
        with h5py.File(out, "r") as handle:
            episodes |= {int(handle["data"][n].attrs["episode"]) for n in demo_names(handle)}
    parts = parts_dir(out)
    if parts.is_dir():
        for part in parts.glob("episode_*.h5"):
            with h5py.File(part, "r") as handle:
                episodes.add(int(handle["data/demo_0"].attrs["episode"]))
    return episodes


def merged_and_waiting(out: Path) -> tuple[set[int], set[int]]:
    """Episodes in the dataset, then those waiting in part files and not in it.

    The dataset is read first: a part seen afterwards and missing from it stays safe
    until the kill, as a part or merged, because the collector deletes a part only after
    the rename that merges it. Reading in the other order races that merge.
    """
    stored = stored_episodes(out)
    waiting = {int(part.stem.split("_")[-1]) for part in parts_dir(out).glob("episode_*.h5")}
    return stored, waiting - stored


def collect_command(out: Path) -> list[str]:
    return AUTOMA + [
        "collect",
        "lift",
        "--demos",
        str(DEMOS),
        "--out",
        str(out),
        "--image",
        "64",
        "--merge-every",
        "2",
        "--no-progress",
    ]


def test_kill_during_collect_loses_nothing(tmp_path):
    out = tmp_path / "lift.hdf5"
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    process = subprocess.Popen(
        collect_command(out), env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    deadline = time.monotonic() + 120
    # Kill once two demos are merged and a third waits in a part file.
    while time.monotonic() < deadline and process.poll() is None:
        stored, waiting = merged_and_waiting(out)
        if len(stored) >= 2 and waiting:
            break
        time.sleep(0.1)
    assert process.poll() is None, process.communicate()[1].decode()[-2000:]
    process.send_signal(signal.SIGKILL)
    process.wait()

    # Whatever was written is readable as is, before any repair.
    safe = finished_episodes(out)
    assert len(safe) >= 3
    with h5py.File(out, "r") as handle:
        assert len(demo_names(handle)) >= 2

    completed = subprocess.run(collect_command(out), env=env, capture_output=True, timeout=180)
    assert completed.returncode == 0, completed.stderr.decode()[-2000:]
    with h5py.File(out, "r") as handle:
        data = handle["data"]
        names = demo_names(handle)
        episodes = [int(data[n].attrs["episode"]) for n in names]
        assert names == [f"demo_{i}" for i in range(DEMOS)]
        assert len(set(episodes)) == DEMOS, "no demo is merged twice"
        assert safe <= set(episodes), "every demo finished before the kill survives"
        assert data.attrs["total"] == sum(data[n].attrs["num_samples"] for n in names)
    assert not parts_dir(out).exists()


def test_rerun_of_a_complete_file_adds_nothing(datasets, tmp_path):
    import shutil

    out = tmp_path / "lift.hdf5"
    shutil.copyfile(datasets["lift"], out)
    before = out.read_bytes()
    command = AUTOMA + [
        "collect",
        "lift",
        "--demos",
        "2",
        "--out",
        str(out),
        "--image",
        "64",
        "--seed",
        "7",
        "--json",
    ]
    completed = subprocess.run(command, capture_output=True, timeout=120)
    assert completed.returncode == 0, completed.stderr.decode()
    assert b'"attempts": 0' in completed.stdout
    assert b"lift: " in completed.stderr, "the progress bar stays on stderr beside --json"
    assert out.read_bytes() == before


def worker_pids(parent: int) -> list[int]:
    """The pool workers (spawned processes) of ``parent``, not its resource tracker."""
    pids = []
    for child in Path(f"/proc/{parent}/task/{parent}/children").read_text().split():
        cmdline = Path(f"/proc/{child}/cmdline").read_bytes()
        if b"spawn_main" in cmdline:
            pids.append(int(child))
    return pids


def test_a_crashed_worker_is_replaced_and_its_episode_run_again(tmp_path):
    # MuJoCo's offscreen renderer now and then segfaults a worker; the collection goes on.
    out = tmp_path / "lift.hdf5"
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    command = collect_command(out) + ["--workers", "2", "--json"]
    process = subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    # Crash a worker once one demo is safe on disk, so the others are mid-episode.
    while time.monotonic() < deadline and process.poll() is None:
        if finished_episodes(out) and worker_pids(process.pid):
            break
        time.sleep(0.1)
    assert process.poll() is None, process.communicate()[1].decode()[-2000:]
    os.kill(worker_pids(process.pid)[0], signal.SIGSEGV)
    stdout, stderr = process.communicate(timeout=240)
    assert process.returncode == 0, stderr.decode()[-2000:]
    assert b"Traceback" not in stderr
    report = json.loads(stdout)
    assert report["worker_restarts"] >= 1 and report["demos"] == DEMOS
    with h5py.File(out, "r") as handle:
        data = handle["data"]
        episodes = [int(data[n].attrs["episode"]) for n in demo_names(handle)]
    assert len(episodes) == DEMOS and len(set(episodes)) == DEMOS
    # Nothing is skipped: the lost episodes ran again, so the demos are the first ones.
    assert sorted(episodes) == list(range(DEMOS))
