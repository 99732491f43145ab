"""The full path on a tiny budget: collect -> train -> eval -> inspect, files real and readable."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from automa_robot.stages import STAGES
from tests.train.conftest import LIFT, TINY, automa, first_lift_step, train_lift


@pytest.fixture(scope="module")
def trained(lift_data: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "lift"
    status = train_lift(
        lift_data,
        out,
        *("--steps", "4", "--batch-size", "4", "--eval-every", "2", "--save-every", "2"),
    )
    assert status == 0
    return out


def test_train_writes_a_readable_run(trained: Path) -> None:
    from automa_robot.policy_train import config_from_dict
    from compiler.checkpoint import read_checkpoint

    for name in (
        "config.json",
        "log.jsonl",
        "latest.ckpt",
        "best.ckpt",
        "run.json",
        "hierarchy.hier",
    ):
        assert (trained / name).stat().st_size > 0, name
    latest = read_checkpoint(trained / "latest.ckpt")
    assert latest.meta.step == 4
    assert latest.meta.dataset is not None
    details = latest.meta.dataset.details
    assert details["kind"] == "robot" and len(details["val_demos"]) == 1
    assert details["bindings"]["resize"] == {"Image": [128, 128]}
    assert set(latest.meta.dataset.normalisation) >= {"action", "obs/EE"}
    assert read_checkpoint(trained / "best.ckpt").meta.step in (2, 4)
    record = json.loads((trained / "config.json").read_text())
    config = config_from_dict(record["config"])
    assert config.train.steps == 4 and config.model.width == 32
    lines = [json.loads(line) for line in (trained / "log.jsonl").read_text().splitlines()]
    steps = [line["step"] for line in lines if "eval" not in line]
    assert steps == [1, 2, 3, 4]
    assert {"hierarchy", "action", "subtask/RedLoc", "subtask/Arm"} <= set(lines[0])
    assert [line["step"] for line in lines if "eval" in line] == [2, 4]
    assert list((trained / "state").iterdir()) == [trained / "state" / "step_00000004.safetensors"]


def test_train_writes_tensorboard_events(trained: Path) -> None:
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(trained / "tensorboard"))
    events.Reload()
    scalars = events.Tags()["scalars"]
    assert {"train/action", "train/hierarchy", "train/lr", "val/action_l1"} <= set(scalars)
    assert [event.step for event in events.Scalars("train/action")] == [1, 2, 3, 4]
    assert [event.step for event in events.Scalars("val/action_l1")] == [2, 4]


def test_eval_writes_trials_and_a_video(trained: Path, capsys: pytest.CaptureFixture) -> None:
    from PIL import Image

    videos = trained / "videos"
    status = automa(
        "eval",
        str(trained / "latest.ckpt"),
        "--trials",
        "1",
        "--max-steps",
        "3",
        "--video",
        str(videos),
        "--quiet",
        "--json",
    )
    assert status == 0
    report = json.loads(capsys.readouterr().out)
    assert report["trials"] == 1 and report["task"] == "lift"
    low, high = report["wilson_95"]
    assert 0.0 <= low <= report["success_rate"] <= high <= 1.0
    assert report["policy_ms_per_step"] > 0
    trial = json.loads((trained / "eval_lift.jsonl").read_text().splitlines()[0])
    assert trial["steps"] <= 3 and trial["seed"] not in _demo_seeds(trained)
    assert trial["stage"] in ("none", *STAGES) and trial["closest_cm"] > 0
    assert report["stages"]["scored"] == 1
    # Lifting the cube is Lift's task: it has no goal to carry it to.
    assert trial["goal_cm"] is None and "carried" not in report["stages"]
    # Three steps do not knock the cube over: it is measured, and upright.
    assert 0.0 <= trial["tilt_deg"] < 45.0 and report["tipped"] == 0
    gif = Image.open(report["videos"][0])
    assert gif.n_frames >= 3 and gif.size[0] == 64 * 3


def test_rollout_extras_read_vector_modules_in_their_fields_units(trained: Path) -> None:
    import numpy as np

    from automa_robot.policy_data import z_parameters

    policy, extras = first_lift_step(trained / "latest.ckpt")
    _, plain = first_lift_step(trained / "latest.ckpt", attention=False)
    assert "vectors" not in plain and "chunk" not in plain  # only traced rollouts pay
    assert extras["chunk"].shape == (policy.horizon, len(policy.action_mean))
    arm = np.asarray(extras["vectors"]["Arm"])
    assert set(extras["vectors"]) == {"Arm"} and arm.shape == (7,)
    # In metres, not z-units: the hand starts about a metre up, at the field's recorded height.
    mean, std = z_parameters(policy.stats["field/robot0_eef_pose"])
    assert arm[2] > 0.5
    assert (np.abs(arm - mean) < 6 * std).all()


def test_inspect_reports_table_three(
    trained: Path, lift_data: Path, capsys: pytest.CaptureFixture
) -> None:
    status = automa("inspect", str(trained / "latest.ckpt"), "--data", str(lift_data), "--json")
    assert status == 0
    report = json.loads(capsys.readouterr().out)
    assert set(report["category"]) == {"Object"}
    assert 0.0 <= report["category"]["Object"]["accuracy"] <= 1.0
    # Lift names one object: its labels hold one class, which the report says.
    assert report["category"]["Object"]["classes"] == 1
    assert report["category"]["Object"]["majority"] == 1.0
    loc = report["point2d"]["RedLoc"]
    assert loc["mean_px"] >= 0 and loc["sd_px"] >= 0 and loc["samples"] > 0
    assert report["end_effector"]["Arm"]["mean_cm"] >= 0
    assert report["split"] == "val" and report["demos"] == 1
    assert automa("inspect", str(trained / "latest.ckpt"), "--data", str(lift_data)) == 0
    assert "one class in these labels" in capsys.readouterr().out
    args = ("inspect", str(trained / "latest.ckpt"), "--data", str(lift_data), "--json")
    assert automa(*args, "--split", "train") == 0
    report = json.loads(capsys.readouterr().out)
    assert report["split"] == "train" and report["demos"] == 1
    assert automa(*args, "--split", "all") == 0
    assert json.loads(capsys.readouterr().out)["demos"] == 2


def test_inspect_reads_only_the_demos_of_its_split(
    trained: Path, lift_data: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import automa_robot.inspect as inspect_module

    read: list[str] = []
    original = inspect_module.read_demos

    def counting(*args: Any, **kwargs: Any) -> Any:
        records, bindings, settings = original(*args, **kwargs)
        read.extend(record.name for record in records)
        return records, bindings, settings

    monkeypatch.setattr(inspect_module, "read_demos", counting)
    loaded = inspect_module.load_split(str(trained / "latest.ckpt"), str(lift_data), "val")
    assert [record.name for record in loaded.records] == loaded.policy.details["val_demos"]
    assert read == loaded.policy.details["val_demos"]  # the training demo is never read
    assert len(loaded.demos) == len(loaded.records[0].actions)


def test_inspect_reports_a_field_vector_in_the_fields_units(
    lift_data: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    import h5py
    import numpy as np

    import automa_robot.inspect as inspect_module
    from automa_robot.policy_data import z_parameters

    # Lift with one more vector module, labelled by a field that is not the hand's position.
    text = LIFT.read_text().replace(
        "  module CTRL ",
        "  module Quat   : vector(4)     <- EE                  ~ field(eef_quat)\n  module CTRL ",
    )
    hierarchy = tmp_path / "lift_quat.hier"
    hierarchy.write_text(text)
    out = tmp_path / "run"
    flags = ("--steps", "3", "--batch-size", "4", "--eval-every", "3", "--save-every", "3")
    status = automa(
        "train",
        str(hierarchy),
        "--data",
        str(lift_data),
        "--out",
        str(out),
        "--quiet",
        *TINY,
        *flags,
    )
    assert status == 0
    capsys.readouterr()  # training's own summary
    checkpoint = str(out / "latest.ckpt")
    assert automa("inspect", checkpoint, "--data", str(lift_data), "--json") == 0
    quat = json.loads(capsys.readouterr().out)["other"]["Quat"]
    assert quat["field"] == "eef_quat"
    # The error in quaternion units, recomputed from the recorded labels in the file.
    loaded = inspect_module.load_split(checkpoint, str(lift_data), "val")
    mean, std = z_parameters(loaded.policy.stats["field/eef_quat"])
    predicted = np.concatenate(
        [output.predictions["Quat"].numpy() for _, output in inspect_module.predict(loaded)]
    )
    with h5py.File(lift_data, "r") as file:
        recorded = np.asarray(file["data"][loaded.records[0].name]["labels/eef_quat"])
    expected = np.abs(predicted * std + mean - recorded).mean()
    assert quat["mae_field"] == pytest.approx(float(expected), rel=1e-4)
    # z-units and the field's differ unless every std is 1.
    assert quat["mae_field"] != pytest.approx(quat["mae"], rel=1e-3)
    assert automa("inspect", checkpoint, "--data", str(lift_data)) == 0
    assert "in the units of eef_quat" in capsys.readouterr().out


def test_inspect_text_shows_the_majority_class_rate() -> None:
    from automa_robot.inspect import render

    report = {
        "kind": "automa",
        "demos": 2,
        "split": "val",
        "samples": 10,
        "dataset": "d.hdf5",
        "category": {
            "Object": {"accuracy": 0.9, "samples": 10, "classes": 3, "majority": 0.6},
        },
        "point2d": {},
        "end_effector": {},
        "other": {},
    }
    assert "accuracy 90.0% (majority class 60.0% of 3)" in render(report)


def test_baselines_train_and_load(lift_data: Path, tmp_path: Path) -> None:
    from automa_robot.rollout import Policy

    for baseline in ("modattn", "image-bc"):
        out = tmp_path / baseline
        extra = ["--batch-size", "2", "--steps", "2"]
        status = automa(
            "train",
            str(LIFT),
            "--data",
            str(lift_data),
            "--baseline",
            baseline,
            "--out",
            str(out),
            "--quiet",
            *extra,
            *TINY,
        )
        assert status == 0, baseline
        policy = Policy.load(out / "latest.ckpt")
        assert policy.kind == baseline
        if baseline == "modattn":
            assert policy.plan.mask_mode == "none"


def _demo_seeds(run: Path) -> set[int]:
    from compiler.checkpoint import read_checkpoint

    meta = read_checkpoint(run / "latest.ckpt").meta
    return set(meta.dataset.details["demo_seeds"])
