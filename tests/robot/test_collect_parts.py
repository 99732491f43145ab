"""Merging part files never deletes a demo that a worker is still writing."""

from __future__ import annotations

from pathlib import Path

from automa_robot.collect import _pending_parts


def test_temp_files_survive_a_merge_while_workers_run(tmp_path: Path) -> None:
    in_progress = tmp_path / ".episode_00000003.h5.tmp"
    in_progress.write_bytes(b"half a demo")
    assert _pending_parts(tmp_path, set(), workers_running=True) == []
    assert in_progress.exists()


def test_stale_temp_files_are_removed_when_no_worker_runs(tmp_path: Path) -> None:
    stale = tmp_path / ".episode_00000003.h5.tmp"
    stale.write_bytes(b"left by a kill")
    assert _pending_parts(tmp_path, set(), workers_running=False) == []
    assert not stale.exists()
