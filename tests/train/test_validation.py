"""Validation and the training set: one pass gives every metric, images are held once."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import torch

from automa_dsl.loader import load
from automa_robot.policy_data import RobotSource, _fingerprint, read_demos, validation_metrics
from automa_robot.policy_train import build_policy, config_from_dict
from compiler.batch import make_batch

from .conftest import LIFT


def _source_and_model(data: Path) -> tuple[RobotSource, torch.nn.Module]:
    hierarchy = load(LIFT)
    config = config_from_dict({"model": {"width": 32, "heads": 2, "text_encoder": "learned"}})
    model, _ = build_policy(hierarchy, config.effective(), None)
    return RobotSource(data, hierarchy, model.plan, val_fraction=0.5), model


def test_action_l1_is_the_mean_absolute_action_error_on_held_out_samples(lift_data: Path) -> None:
    source, model = _source_and_model(lift_data)
    held_out = source.held_out()
    metrics = validation_metrics(model, held_out, batch_size=7)
    model.eval()
    plan = model.plan
    with torch.no_grad():
        batch = make_batch(plan, held_out, list(range(len(held_out))))
        prediction = model(batch.inputs).predictions[plan.output]
    expected = float((prediction - batch.labels[plan.output]).abs().mean())
    assert abs(metrics["action_l1"] - expected) < 1e-5
    assert {"accuracy/Object", "pixel_error/RedLoc", "mae/Arm"} <= set(metrics)


def test_the_training_set_takes_the_images_from_the_records(lift_data: Path) -> None:
    source, model = _source_and_model(lift_data)
    records = source.train_records + source.val_records
    assert all(not record.observations for record in records)
    again, _, _ = read_demos(lift_data, load(LIFT), model.plan)
    by_name = {record.name: record for record in again}
    images = source.training().observations["Image"]
    expected = np.concatenate([by_name[r.name].observations["Image"] for r in source.train_records])
    assert images.dtype == np.uint8 and np.array_equal(images, expected)
    # The checkpoint's fingerprint still covers the images (taken before they moved).
    training_records = [by_name[r.name] for r in source.train_records]
    assert source.info().fingerprint == _fingerprint(training_records)
    with h5py.File(lift_data, "r") as handle:
        assert len(handle["data"]) == len(records)
