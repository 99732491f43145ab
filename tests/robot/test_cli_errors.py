"""Bad dataset input gives one line on stderr and exit status 2, never a traceback."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import h5py
import pytest

# The installed entry point, as users run it.
AUTOMA = [str(Path(sys.executable).with_name("automa"))]


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(AUTOMA + list(args), capture_output=True, text=True, timeout=60)


def assert_one_line_error(result: subprocess.CompletedProcess, fragment: str) -> None:
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0], result.stderr


def test_missing_file(tmp_path):
    assert_one_line_error(run("data", "info", str(tmp_path / "nope.hdf5")), "no such file")


def test_not_hdf5(tmp_path):
    path = tmp_path / "text.hdf5"
    path.write_text("not hdf5\n")
    assert_one_line_error(run("data", "info", str(path)), "not a readable HDF5 file")


def test_hdf5_but_not_automa(tmp_path):
    path = tmp_path / "other.hdf5"
    with h5py.File(path, "w") as handle:
        handle.create_group("data")
    assert_one_line_error(run("data", "info", str(path)), "not an automa dataset")


@pytest.mark.parametrize("keep", [0.3, 0.9])
def test_truncated_dataset(datasets, tmp_path, keep):
    data = datasets["lift"].read_bytes()
    path = tmp_path / "cut.hdf5"
    path.write_bytes(data[: int(len(data) * keep)])
    result = run("data", "info", str(path))
    assert_one_line_error(result, str(path))


def test_info_of_a_good_dataset(datasets):
    result = run("data", "info", str(datasets["stack"]), "--json")
    assert result.returncode == 0, result.stderr
    assert '"demos": 2' in result.stdout and '"top"' in result.stdout


def test_collect_rejects_unknown_task():
    assert_one_line_error(run("collect", "juggle", "--demos", "1"), "automa tasks")


def test_tasks_lists_all_six():
    result = run("tasks", "--json")
    assert result.returncode == 0
    for task in ("lift", "stack", "stack_dist", "sort", "sort_can", "sort_dist"):
        assert f'"{task}"' in result.stdout
