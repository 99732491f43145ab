"""The generic model: exact masks under `hard`, attention paths that agree, stable names."""

from __future__ import annotations

from pathlib import Path

import networkx as nx
import pytest
import torch

from automa_dsl import analyse, analyse_text, load
from compiler import lower
from compiler.config import ModelConfig
from compiler.model import AttentionLayer, build_model, explicit_attention

ROOT = Path(__file__).resolve().parents[2]
LIBRARY = sorted((ROOT / "hierarchies").glob("*.hier"))
LIBRARY_LIFT = ROOT / "hierarchies" / "lift.hier"
SMALL = ModelConfig(width=32, heads=4, text_encoder="learned", text_buckets=64, image_channels=8)


def _inputs(plan, batch: int = 3, seed: int = 0) -> dict:
    generator = torch.Generator().manual_seed(seed)
    inputs: dict = {}
    for item in plan.inputs:
        kind = item.type.kind
        if kind == "text":
            words = ["stack", "the", "red", "block", "on", "green", "put", "milk", "in", "bin"]
            inputs[item.name] = [
                " ".join(words[(row * 3 + k) % len(words)] for k in range(2 + row))
                for row in range(batch)
            ]
        elif kind == "image":
            size = (batch, 3, item.type.height, item.type.width)
            inputs[item.name] = torch.rand(size, generator=generator)
        else:
            inputs[item.name] = torch.randn(batch, item.type.size, generator=generator)
    return inputs


def _perturbed(inputs: dict, name: str) -> dict:
    changed = dict(inputs)
    value = inputs[name]
    if isinstance(value, list):
        changed[name] = [text + " blue yellow" for text in reversed(value)]
    else:
        changed[name] = value + 0.5 + torch.rand_like(value)
    return changed


def _depends_on(hierarchy, name: str) -> set[str]:
    """Modules whose output can depend on `name` (its descendants in the graph)."""
    return set(nx.descendants(analyse(hierarchy).graph, name))


@pytest.mark.parametrize("path", LIBRARY, ids=lambda p: p.stem)
def test_hard_mask_changing_an_unseen_input_leaves_the_module_unchanged_at_every_layer(
    path: Path,
) -> None:
    hierarchy = load(path)
    plan = lower(hierarchy, "hard")
    model = build_model(plan, SMALL).eval()
    inputs = _inputs(plan)
    with torch.no_grad():
        base = model(inputs, keep_layers=True).layer_slots
        assert base is not None and len(base) == plan.depth
        for item in plan.inputs:
            changed = model(_perturbed(inputs, item.name), keep_layers=True).layer_slots
            reached = _depends_on(hierarchy, item.name)
            for row, module in enumerate(plan.modules):
                for layer, (before, after) in enumerate(zip(base, changed, strict=True), 1):
                    if module.name in reached and layer >= module.layer:
                        continue
                    assert torch.equal(before[:, row], after[:, row]), (
                        item.name,
                        module.name,
                        layer,
                    )
            # Not vacuous: every module downstream of the input does change.
            for row, module in enumerate(plan.modules):
                if module.name in reached:
                    assert not torch.allclose(base[-1][:, row], changed[-1][:, row])


def test_without_a_mask_an_unseen_input_does_change_the_module() -> None:
    plan = lower(load(ROOT / "hierarchies" / "stack_dist.hier"), "soft")
    model = build_model(plan, SMALL).eval()
    inputs = _inputs(plan)
    arm = [m.name for m in plan.modules].index("Arm")
    with torch.no_grad():
        before = model(inputs).slots[:, arm]
        after = model(_perturbed(inputs, "Image")).slots[:, arm]
    assert not torch.allclose(before, after)


@pytest.mark.parametrize("name", ["stack_dist", "tabletop", "synthetic"])
def test_gradients_to_forbidden_tokens_are_zero(name: str) -> None:
    hierarchy = load(ROOT / "hierarchies" / f"{name}.hier")
    plan = lower(hierarchy, "hard")
    model = build_model(plan, SMALL)
    captured: dict[str, torch.Tensor] = {}

    def capture(input_name: str, encode):  # noqa: ANN001, ANN202
        def wrapped(value):  # noqa: ANN001, ANN202
            tokens, valid = encode(value)
            tokens.retain_grad()
            captured[input_name] = tokens
            return tokens, valid

        return wrapped

    for item in plan.inputs:
        encoder = model.inputs[item.name]
        encoder.encode = capture(item.name, encoder.encode)  # type: ignore[method-assign]
    for row, module in enumerate(plan.modules):
        captured.clear()
        output = model(_inputs(plan))
        output.slots[:, row].pow(2).sum().backward()
        ancestors = set(nx.ancestors(analyse(hierarchy).graph, module.name))
        for input_name, tokens in captured.items():
            grad = tokens.grad
            if input_name in ancestors:
                assert grad is not None and grad.abs().sum() > 0, (module.name, input_name)
            else:
                assert grad is None or torch.count_nonzero(grad) == 0, (module.name, input_name)
        model.zero_grad(set_to_none=True)


def test_layer_gradients_to_masked_keys_are_zero_on_both_paths() -> None:
    torch.manual_seed(0)
    layer = AttentionLayer(ModelConfig(width=16, heads=2, text_encoder="learned"))
    mask = torch.tensor([[True, False, True, False, False], [False, False, False, True, False]])
    for need_weights in (False, True):
        memory = torch.randn(2, 5, 16, requires_grad=True)
        query = torch.randn(2, 2, 16)
        out, _ = layer(
            query,
            query,
            memory,
            torch.zeros(5, dtype=torch.long),
            mask[None, None].expand(2, 1, 2, 5),
            need_weights,
        )
        out.sum().backward()
        used = mask.any(dim=0)
        assert torch.count_nonzero(memory.grad[:, ~used]) == 0
        assert torch.all(memory.grad[:, used].abs().sum(-1) > 0)


@pytest.mark.parametrize("mode", ["hard", "soft", "none"])
def test_sdpa_and_explicit_attention_agree(mode: str) -> None:
    plan = lower(load(ROOT / "hierarchies" / "stack_dist.hier"), mode)  # type: ignore[arg-type]
    # In double precision the two paths must agree to rounding, not to float32 noise.
    model = build_model(plan, SMALL).double()
    inputs = {
        k: v.double() if isinstance(v, torch.Tensor) else v
        for k, v in _inputs(plan, batch=4).items()
    }
    results = []
    for need_attention in (False, True):
        model.zero_grad(set_to_none=True)
        output = model(inputs, need_attention=need_attention)
        loss = sum(prediction.pow(2).sum() for prediction in output.predictions.values())
        loss.backward()
        grads = {n: p.grad.clone() for n, p in model.named_parameters() if p.grad is not None}
        results.append((output.predictions, grads))
    (fused, fused_grads), (explicit, explicit_grads) = results
    for module in fused:
        torch.testing.assert_close(fused[module], explicit[module], rtol=1e-9, atol=1e-10)
    assert fused_grads.keys() == explicit_grads.keys()
    for name in fused_grads:
        torch.testing.assert_close(fused_grads[name], explicit_grads[name], rtol=1e-8, atol=1e-10)


def test_explicit_attention_matches_sdpa_with_a_boolean_mask() -> None:
    torch.manual_seed(1)
    q, k, v = torch.randn(2, 3, 4, 8), torch.randn(2, 3, 6, 8), torch.randn(2, 3, 6, 8)
    mask = torch.rand(2, 1, 4, 6) > 0.5
    mask[..., 0] = True  # no empty rows
    out, weights = explicit_attention(q, k, v, mask)
    expected = torch.nn.functional.scaled_dot_product_attention(q, k, v, attn_mask=mask)
    torch.testing.assert_close(out, expected, rtol=1e-5, atol=1e-6)
    assert torch.all(weights.masked_select(~mask.expand_as(weights)) == 0)
    torch.testing.assert_close(weights.sum(-1), torch.ones(2, 3, 4))


@pytest.mark.parametrize("path", LIBRARY, ids=lambda p: p.stem)
@pytest.mark.parametrize("mode", ["hard", "none"])
def test_every_library_hierarchy_runs_finite(path: Path, mode: str) -> None:
    plan = lower(load(path), mode)  # type: ignore[arg-type]
    model = build_model(plan, SMALL)
    output = model(_inputs(plan, batch=2), need_attention=True)
    assert len(model.layers.keys()) == plan.depth
    for module, prediction in output.predictions.items():
        assert prediction.shape == (2, plan.head(module).dim)
        assert torch.isfinite(prediction).all()
    for module, weights in output.attention.items():
        torch.testing.assert_close(weights.sum(-1), torch.ones(2, SMALL.heads))
        if mode == "hard":  # attention only where the layer's mask row allows
            row = [m.name for m in plan.modules].index(module)
            layer = plan.layers[plan.module(module).layer - 1]
            allowed = torch.tensor(layer.mask[row], dtype=torch.bool)
            assert torch.all(weights[..., ~allowed] == 0)


def test_parameter_names_are_keyed_by_hierarchy_names() -> None:
    plan = lower(load(ROOT / "hierarchies" / "synthetic.hier"))
    names = [name for name, _ in build_model(plan, SMALL).named_parameters()]
    assert all(name.split(".")[0] in {"inputs", "modules", "layers", "heads"} for name in names)
    for expected in (
        "inputs.Lang.embedding.weight",
        "inputs.Image.patch.weight",
        "modules.Object.slot",
        "modules.ObjLoc.slot",
        "modules.ObjLoc.condition.Object.weight",
        "modules.CTRL.condition.ObjLoc.weight",
        "layers.1.query.weight",
        "layers.3.ffn.0.weight",
        "heads.Object.mlp.2.weight",
        "heads.CTRL.mlp.2.bias",
    ):
        assert expected in names
    assert not any(name.startswith("modules.Object.condition") for name in names)


def test_module_names_that_shadow_torch_attributes_are_fine() -> None:
    plan = lower(
        load(
            'hierarchy odd {\n  instruction "go"\n  input half : vector(2)\n'
            "  module train : vector(2) <- half ~ field(x)\n"
            "  module forward : action(2) <- train ~ action\n  output forward\n}\n"
        )
    )
    model = build_model(plan, SMALL)
    names = dict(model.named_parameters())
    assert "modules.forward.condition.train.weight" in names and "inputs.half.identity" in names
    out = model({"half": torch.randn(2, 2)})
    assert out.predictions["forward"].shape == (2, 2)


def test_same_seed_same_weights_and_global_generator_untouched() -> None:
    plan = lower(load(ROOT / "hierarchies" / "lift.hier"))
    torch.manual_seed(123)
    before = torch.rand(1)
    torch.manual_seed(123)
    first = build_model(plan, SMALL).state_dict()
    assert torch.equal(torch.rand(1), before)
    second = build_model(plan, SMALL).state_dict()
    assert first.keys() == second.keys()
    assert all(torch.equal(first[key], second[key]) for key in first)
    other = build_model(plan, ModelConfig(**{**SMALL.to_dict(), "seed": 1})).state_dict()
    assert not torch.equal(first["modules.CTRL.slot"], other["modules.CTRL.slot"])


def test_bad_inputs_get_clear_errors() -> None:
    plan = lower(load(ROOT / "hierarchies" / "lift.hier"))
    model = build_model(plan, SMALL)
    inputs = _inputs(plan)
    with pytest.raises(KeyError, match="no input `EE`"):
        model({k: v for k, v in inputs.items() if k != "EE"})
    with pytest.raises(ValueError, match="resize them"):
        model({**inputs, "Image": torch.rand(3, 3, 64, 64)})


def _lift_plan_with_image(size: int, patch: int):
    """The plan of lift.hier with its image input at another size and patch."""
    text = LIBRARY_LIFT.read_text().replace("image(128, patch=16)", f"image({size}, patch={patch})")
    hierarchy = analyse_text(text).hierarchy
    assert hierarchy is not None
    return lower(hierarchy)


@pytest.mark.parametrize(
    ("size", "patch"), [(128, 16), (128, 8), (96, 12), (24, 6), (24, 3), (8, 1)]
)
def test_conv_stem_makes_one_token_per_patch(size: int, patch: int) -> None:
    plan = _lift_plan_with_image(size, patch)
    config = ModelConfig(**{**SMALL.to_dict(), "image_stem": "conv"})
    encoder = build_model(plan, config).inputs["Image"]
    tokens, valid = encoder.encode(torch.rand(2, 3, size, size))
    grid = size // patch
    assert tokens.shape == (2, grid * grid, SMALL.width) and bool(valid.all())
    # A linear map of patch/4-px cells (none when that is 1 px), then a 3x3 stride-2 conv
    # for each of up to two halvings; patch 1 gets a single 3x3 conv.
    halvings = 2 if patch % 4 == 0 else (1 if patch % 2 == 0 else 0)
    expected = max(1, int(patch // 2**halvings > 1) + halvings)
    convolutions = [m for m in encoder.stem.modules() if isinstance(m, torch.nn.Conv2d)]
    assert len(convolutions) == expected
    if halvings:
        assert [c.kernel_size for c in convolutions[-halvings:]] == [(3, 3)] * halvings


def test_conv_stem_sees_an_objects_outline_that_the_patch_stem_cannot() -> None:
    # An object's outline crosses patch borders: the conv stem's 3x3 stages let a patch's
    # token read pixels just past its border, which the patch stem (a map per patch) cannot.
    plan = _lift_plan_with_image(16, 4)
    image = torch.zeros(1, 3, 16, 16)
    image[..., 5, 5] = 1.0  # a bright pixel inside patch (1, 1), next to patch (1, 2)'s border
    for stem, reaches_neighbour in (("patch", False), ("conv", True)):
        config = ModelConfig(**{**SMALL.to_dict(), "image_stem": stem})
        encoder = build_model(plan, config).inputs["Image"]
        with torch.no_grad():
            blank, _ = encoder.encode(torch.zeros(1, 3, 16, 16))
            lit, _ = encoder.encode(image)
        changed = (lit - blank).abs().sum(-1)[0].reshape(4, 4) > 1e-6
        assert bool(changed[1, 1])
        assert bool(changed.sum() > 1) == reaches_neighbour, stem


def test_the_default_stem_keeps_its_parameters() -> None:
    plan = lower(load(LIBRARY_LIFT))
    state = build_model(plan, SMALL).state_dict()
    assert SMALL.image_stem == "patch"
    assert tuple(state["inputs.Image.stem.0.weight"].shape) == (8, 3, 8, 8)
    assert tuple(state["inputs.Image.patch.weight"].shape) == (SMALL.width, 8, 2, 2)


def test_an_unknown_image_stem_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match="image_stem='resnet' is unknown; use one of patch, conv"):
        ModelConfig(image_stem="resnet")  # type: ignore[arg-type]
