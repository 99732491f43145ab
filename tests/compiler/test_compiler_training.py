"""The training loop, the text encoders, and the synthetic task's AutoMA-against-baseline gap."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from automa_dsl import load
from compiler import lower
from compiler.config import LossConfig, ModelConfig, TrainConfig
from compiler.model import build_model
from compiler.synthetic import SyntheticRun, generate, train_and_evaluate
from compiler.text import minilm_available, tokens_in_span
from compiler.training import Trainer, evaluate, fixed_set_batches

ROOT = Path(__file__).resolve().parents[2]
SMALL = ModelConfig(width=32, heads=2, text_encoder="learned", text_buckets=64, image_channels=8)


def _synthetic_plan(mode: str = "hard"):  # noqa: ANN202
    return lower(load(ROOT / "hierarchies" / "synthetic.hier"), mode)  # type: ignore[arg-type]


def test_training_lowers_the_loss_and_frozen_parameters_stay_bit_identical() -> None:
    plan = _synthetic_plan()
    model = build_model(plan, SMALL)
    frozen = model.inputs["Image"]
    frozen.requires_grad_(False)
    before = {n: p.detach().clone() for n, p in model.named_parameters()}
    demos = generate(32, seed=1)
    trainer = Trainer(model, TrainConfig(steps=40, batch_size=16, learning_rate=1e-3))
    assert all(p.requires_grad for p in trainer.parameters)
    history = trainer.fit(fixed_set_batches(model, demos, 16, seed=0))
    assert len(history.steps) == 40 and trainer.step_count == 40
    first = sum(step["total"] for step in history.steps[:5]) / 5
    assert history.last("total", 5) < 0.7 * first
    for name, parameter in model.named_parameters():
        if name.startswith("inputs.Image."):
            assert parameter.grad is None and torch.equal(parameter, before[name])
        elif name.startswith("heads.") or ".ffn." in name or name.endswith(".slot"):
            # (A query over a single allowed key, as CTRL's, gets no gradient: softmax is 1.)
            assert not torch.equal(parameter, before[name]), name


def test_fixed_set_batches_repeat_exactly() -> None:
    plan = _synthetic_plan()
    model = build_model(plan, SMALL)
    demos = generate(10, seed=2)
    first, second = (fixed_set_batches(model, demos, 4, seed=7) for _ in range(2))
    for step in (0, 1, 5, 2):  # epochs wrap; any step can be asked again
        a, b = first(step), second(step)
        assert a.inputs["Lang"] == b.inputs["Lang"]
        assert torch.equal(a.inputs["Image"], b.inputs["Image"])


def test_curriculum_trains_attention_first() -> None:
    plan = _synthetic_plan()
    model = build_model(plan, SMALL)
    head_before = model.heads["CTRL"].mlp[2].weight.detach().clone()
    config = TrainConfig(steps=3, batch_size=4, loss=LossConfig.staged(3, 3))
    Trainer(model, config).fit(fixed_set_batches(model, generate(8, seed=3), 4, seed=0))
    # During the attention stage the action head gets no gradient, so it does not move.
    assert torch.equal(model.heads["CTRL"].mlp[2].weight, head_before)


def test_evaluate_reports_every_head() -> None:
    plan = _synthetic_plan()
    metrics = evaluate(build_model(plan, SMALL), generate(20, seed=4), batch_size=8)
    assert set(metrics) == {
        "accuracy/Object",
        "pixel_error/ObjLoc",
        "within_3px/ObjLoc",
        "mae/CTRL",
        "attention_on_target/Object",
        "attention_on_target/ObjLoc",
    }
    assert 0.0 <= metrics["attention_on_target/ObjLoc"] <= 1.0


@pytest.mark.skipif(not minilm_available(), reason="needs the `language` extra")
def test_minilm_encoder_is_frozen_cached_and_aligned_with_labels() -> None:
    plan = lower(load(ROOT / "hierarchies" / "sort.hier"))
    model = build_model(plan, ModelConfig(width=32, heads=2, text_encoder="minilm"))
    names = [name for name, _ in model.named_parameters()]
    # The language model is frozen and not part of the policy's parameters.
    assert [n for n in names if n.startswith("inputs.Lang.")] == [
        "inputs.Lang.identity",
        "inputs.Lang.projection.weight",
        "inputs.Lang.projection.bias",
    ]
    encoder = model.inputs["Lang"]
    text = "put the milkcarton in its bin"
    (tokenized,) = encoder.tokenize([text])
    pieces = tokens_in_span(tokenized.spans, (8, 18))
    assert len(pieces) >= 2  # a word the vocabulary splits into pieces
    assert "".join(text[s:e] for s, e in (tokenized.spans[i] for i in pieces)) == "milkcarton"
    tokens, valid = encoder.encode([text, text])
    assert tokens.shape == (2, 16, 32) and bool(valid[0, 0]) and not bool(valid[0, -1])
    assert text in encoder.features._cache  # encoded once, reused
    tokens.sum().backward()
    assert model.inputs["Lang"].projection.weight.grad is not None


def test_autoMA_beats_the_modattn_baseline_on_unseen_layouts() -> None:
    """A fixed set of 512 samples, 4 squares (3 distractors), 300 steps of 32, seed 0."""
    full = train_and_evaluate(SyntheticRun(mask_mode="hard"))
    baseline = train_and_evaluate(
        SyntheticRun(mask_mode="none", hierarchy_loss=False, subtask_loss=False)
    )
    print(f"\nAutoMA (hard, L_h + L_sub): {full}\nModAttn baseline (none): {baseline}")
    assert full["accuracy/Object"] > 0.95
    assert full["attention_on_target/ObjLoc"] > 0.8
    assert full["action_px"] < 4.0
    assert baseline["action_px"] > 3.0 * full["action_px"]
    assert full["action_within_3px"] > baseline["action_within_3px"] + 0.5
