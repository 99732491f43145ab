"""Eq. 1 and Eq. 2 against hand-computed cases; batches, labels and focus targets."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from automa_dsl import load
from compiler import lower
from compiler.batch import DataError, Demos, make_batch, slot_spans, word_span
from compiler.config import ConfigError, CurriculumStage, LossConfig, ModelConfig, TrainConfig
from compiler.losses import (
    attention_targets,
    compute_losses,
    head_loss,
    hierarchy_loss,
    module_hierarchy_loss,
    weighted_action_loss,
)
from compiler.model import build_model
from compiler.synthetic import generate
from compiler.text import WordTokenizer, tokens_in_span

ROOT = Path(__file__).resolve().parents[2]
SMALL = ModelConfig(width=32, heads=2, text_encoder="learned", text_buckets=64, image_channels=8)


def test_hierarchy_loss_is_zero_on_target_and_matches_a_hand_computed_case() -> None:
    # Two heads over four keys; the target is key 0.
    weights = torch.tensor([[[0.5, 0.5, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]]])
    on_zero = torch.tensor([[True, False, False, False]])
    # Head 0 puts 0.5 on the target: (0.5 - 1)^2 = 0.25; head 1 puts 1: 0. Mean: 0.125.
    assert module_hierarchy_loss(weights, on_zero).item() == pytest.approx(0.125)
    on_both = torch.tensor([[True, True, False, False]])
    assert module_hierarchy_loss(weights, on_both).item() == 0.0
    elsewhere = torch.tensor([[False, False, True, True]])
    assert module_hierarchy_loss(weights, elsewhere).item() == pytest.approx(1.0)
    # L_h sums over modules and averages over the batch.
    total = hierarchy_loss({"A": weights, "B": weights}, {"A": on_zero, "B": elsewhere})
    assert total.item() == pytest.approx(1.125)


def test_head_losses_by_type_by_hand() -> None:
    plan = lower(load(ROOT / "hierarchies" / "stack_dist.hier"))
    top_loc, arm, ctrl, top = (plan.head(n) for n in ("TopLoc", "Arm", "CTRL", "Top"))
    # point2d: L1 in image units; 128-px image, errors of 32 and 0 pixels -> (0.25 + 0) / 2.
    loss = head_loss(top_loc, torch.tensor([[64.0, 32.0]]), torch.tensor([[32.0, 32.0]]), None)
    assert loss.item() == pytest.approx(0.125)
    # vector: MSE.
    assert head_loss(arm, torch.full((1, 7), 2.0), torch.zeros(1, 7), None).item() == 4.0
    # action: L1.
    assert head_loss(ctrl, torch.full((1, 7), -0.5), torch.zeros(1, 7), None).item() == 0.5
    # category: cross-entropy of uniform logits over 4 classes is ln 4.
    loss = head_loss(top, torch.zeros(1, 4), torch.tensor([2]), None)
    assert loss.item() == pytest.approx(np.log(4.0))
    # Missing labels are left out.
    present = torch.tensor([True, False])
    loss = head_loss(ctrl, torch.tensor([[0.0] * 7, [9.0] * 7]), torch.zeros(2, 7), present)
    assert loss.item() == 0.0


def test_weighted_action_loss_by_hand() -> None:
    plan = lower(load(ROOT / "hierarchies" / "stack_dist.hier"))
    # Two dimensions over a two-step chunk: elements are (step 0: d0, d1, step 1: d0, d1).
    chunked = plan.head("CTRL").model_copy(update={"dim": 4, "horizon": 2})
    zero, label = torch.zeros(1, 4), torch.tensor([[1.0, 2.0, 3.0, 4.0]])
    per_dim = LossConfig(action_dim_weights=(1.0, 3.0))
    # Weights tile step by step, (1, 3, 1, 3): (1 + 6 + 3 + 12) / 8. Tiled the other way,
    # (1, 1, 3, 3), it would be 24 / 8.
    loss = weighted_action_loss(chunked, zero, label, None, per_dim)
    assert loss.item() == pytest.approx(22 / 8)
    # 1 + k |label| with k = 1 on a rare large label: errors (0, 2) weigh (1, 3) -> 6 / 4.
    single = plan.head("CTRL").model_copy(update={"dim": 2})
    by_size = LossConfig(action_magnitude_weight=1.0)
    loss = weighted_action_loss(
        single, torch.zeros(1, 2), torch.tensor([[0.0, 2.0]]), None, by_size
    )
    assert loss.item() == pytest.approx(1.5)
    assert head_loss(single, torch.zeros(1, 2), torch.tensor([[0.0, 2.0]]), None).item() == 1.0
    # One k per dimension, tiled like the dimension weights: k = (0, 1) on labels of 2
    # weighs (1, 3, 1, 3), so errors (0, 2, 0, 2) give 12 / 8. One k = 1 for every
    # dimension weighs them evenly: the plain mean, 1.
    only_second = LossConfig(action_magnitude_weight=(0.0, 1.0))
    twos = torch.full((1, 4), 2.0)
    errors = torch.tensor([[2.0, 0.0, 2.0, 0.0]])
    loss = weighted_action_loss(chunked, errors, twos, None, only_second)
    assert loss.item() == pytest.approx(12 / 8)
    assert weighted_action_loss(chunked, errors, twos, None, by_size).item() == pytest.approx(1.0)
    # Missing labels are left out, as in head_loss.
    present = torch.tensor([True, False])
    rows = torch.tensor([[0.0, 0.0], [9.0, 9.0]])
    assert weighted_action_loss(single, rows, torch.zeros(2, 2), present, by_size).item() == 0.0
    with pytest.raises(ValueError, match="has 2 weights but `CTRL` predicts 7"):
        weighted_action_loss(plan.head("CTRL"), torch.zeros(1, 7), torch.zeros(1, 7), None, per_dim)
    with pytest.raises(ValueError, match="action_magnitude_weight has 2 weights but `CTRL`"):
        weighted_action_loss(
            plan.head("CTRL"), torch.zeros(1, 7), torch.zeros(1, 7), None, only_second
        )


def test_compute_losses_weighs_action_elements_only_when_asked() -> None:
    plan = lower(load(ROOT / "hierarchies" / "synthetic.hier"))
    model = build_model(plan, SMALL)
    demos = generate(4, seed=6)
    batch = make_batch(plan, demos, [0, 1, 2, 3])
    output = model(batch.inputs, need_attention=True)
    plain = compute_losses(plan, output, batch, LossConfig())
    head = next(head for head in plan.heads if head.output)
    label, prediction = batch.labels[head.module], output.predictions[head.module]
    assert plain.action.item() == pytest.approx(head_loss(head, prediction, label, None).item())
    weighted = LossConfig(action_magnitude_weight=2.0)
    terms = compute_losses(plan, output, batch, weighted)
    expected = weighted_action_loss(head, prediction, label, None, weighted)
    assert terms.action.item() == pytest.approx(expected.item())
    assert terms.action.item() != pytest.approx(plain.action.item())
    # Left out of the dict form when unused, so the digests of earlier configs hold.
    assert "action_magnitude_weight" not in TrainConfig().to_dict()["loss"]
    assert "action_dim_weights" not in TrainConfig().to_dict()["loss"]
    assert TrainConfig(loss=weighted).to_dict()["loss"]["action_magnitude_weight"] == 2.0
    per_dim = TrainConfig(loss=LossConfig(action_magnitude_weight=[0.0, 1.0])).to_dict()
    assert per_dim["loss"]["action_magnitude_weight"] == (0.0, 1.0)
    assert not LossConfig(action_magnitude_weight=(0.0, 0.0)).weighs_action_elements


def test_slot_spans_follow_the_pattern_even_when_values_repeat() -> None:
    pattern = "{task} the {top} block on the {bottom} block"
    text = "stack the red block on the red block"
    spans = slot_spans(pattern, text)
    assert spans == {"task": (0, 5), "top": (10, 13), "bottom": (27, 30)}
    assert slot_spans(pattern, "something else") is None
    assert word_span("milk", "put the Milk in its bin") == (8, 12)
    assert word_span("can", "put the candle away") is None


def test_word_tokenizer_spans_find_the_label_tokens() -> None:
    tokenizer = WordTokenizer(tokens=8, buckets=64)
    tokenized = tokenizer("pick the red square")
    assert tokenized.valid == (True,) * 5 + (False,) * 3
    assert tokens_in_span(tokenized.spans, (9, 12)) == [3]  # start, pick, the, red
    assert tokenizer("Red").ids[1] == tokenizer("red").ids[1]
    assert len(tokenizer("a " * 20).ids) == 8


def test_batch_labels_and_focus_targets_on_the_synthetic_task() -> None:
    plan = lower(load(ROOT / "hierarchies" / "synthetic.hier"))
    demos = generate(6, seed=3)
    batch = make_batch(plan, demos, [0, 1, 2])
    colours = plan.head("Object").classes
    for row in range(3):
        colour = demos.instructions[row].split()[2]
        assert colours[int(batch.labels["Object"][row])] == colour
        assert tuple(batch.labels["ObjLoc"][row].tolist()) == demos.objects[row][colour]
        assert batch.label_spans["Object"][row] == (9, 9 + len(colour))
    model = build_model(plan, SMALL)
    output = model(batch.inputs, need_attention=True)
    targets = attention_targets(plan, batch, output)
    image = plan.input("Image")
    for row in range(3):
        u, v = batch.labels["ObjLoc"][row].tolist()
        patch = int(v // 8) * 8 + int(u // 8)  # 64 px, patch 8: an 8 x 8 grid
        assert torch.nonzero(targets["ObjLoc"][row]).flatten().tolist() == [image.start + patch]
        assert torch.nonzero(targets["Object"][row]).flatten().tolist() == [3]  # "<colour>"
    # CTRL has no focus: its target is its one source, the ObjLoc slot.
    assert torch.nonzero(targets["CTRL"][0]).flatten().tolist() == [plan.module("ObjLoc").slot]


def test_missing_detection_keeps_the_whole_source_as_target() -> None:
    plan = lower(load(ROOT / "hierarchies" / "synthetic.hier"))
    demos = generate(2, seed=4)
    demos.objects[1] = {}  # the detector found nothing in sample 1
    batch = make_batch(plan, demos, [0, 1])
    assert batch.present["ObjLoc"].tolist() == [True, False]
    output = build_model(plan, SMALL)(batch.inputs, need_attention=True)
    targets = attention_targets(plan, batch, output)
    assert int(targets["ObjLoc"][0].sum()) == 1
    assert int(targets["ObjLoc"][1].sum()) == plan.input("Image").count


def test_data_errors_name_the_module_and_a_fix() -> None:
    plan = lower(load(ROOT / "hierarchies" / "synthetic.hier"))
    demos = generate(2, seed=5)
    demos.instructions[0] = "pick the purple square"
    with pytest.raises(DataError, match="`Object` got the value 'purple'.*add it"):
        make_batch(plan, demos, [0])
    demos.instructions[0] = "grab it"
    with pytest.raises(DataError, match="does not match the pattern"):
        make_batch(plan, demos, [0])
    empty = Demos(instructions=["pick the red square"], observations={})
    with pytest.raises(DataError, match="input `Image` has no observations"):
        make_batch(plan, empty, [0])


def test_mask_mode_none_trains_no_hierarchy_loss_and_curriculum_stages_switch_terms() -> None:
    demos = generate(4, seed=6)
    for mode in ("hard", "none"):
        plan = lower(load(ROOT / "hierarchies" / "synthetic.hier"), mode)  # type: ignore[arg-type]
        model = build_model(plan, SMALL)
        batch = make_batch(plan, demos, [0, 1, 2, 3])
        output = model(batch.inputs, need_attention=mode == "hard")
        terms = compute_losses(plan, output, batch, LossConfig())
        assert (terms.hierarchy.item() > 0) is (mode == "hard")
        assert set(terms.subtask) == {"Object", "ObjLoc"}
        expected = terms.hierarchy + sum(terms.subtask.values()) + terms.action
        assert terms.total.item() == pytest.approx(expected.item(), rel=1e-6)
    staged = LossConfig.staged(attention_steps=10, subtask_steps=5)
    assert staged.weights_at(0) == (1.0, 0.0, 0.0)
    assert staged.weights_at(12) == (1.0, 1.0, 0.0)
    assert staged.weights_at(15) == (1.0, 1.0, 1.0)


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: ModelConfig(width=130, heads=4), "not a multiple of heads=4; use width=128"),
        (lambda: ModelConfig(text_encoder="bert"), "use one of auto, minilm, learned"),
        (lambda: LossConfig(hierarchy_weight=-1), "hierarchy_weight must be >= 0"),
        (
            lambda: LossConfig(hierarchy_weight=0, subtask_weight=0, action_weight=0),
            "set action_weight=1.0",
        ),
        (
            lambda: LossConfig(curriculum=(CurriculumStage(10), CurriculumStage(5))),
            "increasing steps",
        ),
        (lambda: CurriculumStage(5, False, False, False), "trains nothing"),
        (lambda: LossConfig(action_dim_weights=(0.0, 0.0)), "not all 0"),
        (lambda: LossConfig(action_dim_weights=(1.0, -1.0)), "action_dim_weights must be >= 0"),
        (lambda: LossConfig(action_magnitude_weight=-0.5), "action_magnitude_weight must be >= 0"),
        (
            lambda: LossConfig(action_magnitude_weight=(1.0, -0.5)),
            r"one per action dimension\), got \[1.0, -0.5\]",
        ),
        (lambda: LossConfig(action_magnitude_weight=()), "action_magnitude_weight must be >= 0"),
        (
            lambda: LossConfig(action_magnitude_weight="high"),  # type: ignore[arg-type]
            "action_magnitude_weight must be numbers, got high",
        ),
        (lambda: TrainConfig(learning_rate=3.0), "try 3e-4"),
        (lambda: TrainConfig(batch_size=0), "batch_size must be positive"),
    ],
)
def test_configs_reject_bad_values_with_actionable_messages(make, message: str) -> None:  # noqa: ANN001
    with pytest.raises(ConfigError, match=message):
        make()
