"""Lowering to a plan: tokens, layers and masks as the language's section 5 defines them."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from automa_dsl import load
from automa_dsl.cli import main
from compiler import LoweringError, Plan, lower

ROOT = Path(__file__).resolve().parents[2]
LIBRARY = sorted((ROOT / "hierarchies").glob("*.hier"))


def _layers_by_rule(hierarchy):
    """Layers straight from section 5: inputs 0, a module 1 + its deepest source."""
    layers = {item.name: 0 for item in hierarchy.inputs}
    pending = list(hierarchy.modules)
    while pending:
        for module in list(pending):
            if all(name in layers for name in module.source_names):
                layers[module.name] = 1 + max(layers[name] for name in module.source_names)
                pending.remove(module)
    return layers


@pytest.mark.parametrize("path", LIBRARY, ids=lambda p: p.stem)
def test_library_layers_and_token_offsets_follow_section_5(path: Path) -> None:
    hierarchy = load(path)
    plan = lower(hierarchy, "hard")
    layers = _layers_by_rule(hierarchy)
    assert plan.depth == max(layers[m.name] for m in hierarchy.modules)
    assert [layer.index for layer in plan.layers] == list(range(1, plan.depth + 1))
    offset = 0
    expected = []
    for item in hierarchy.inputs:
        expected.append((item.name, "input", offset, item.type.token_count))
        offset += item.type.token_count
    for module in hierarchy.modules:
        expected.append((module.name, "module", offset, 1))
        offset += 1
    assert [(t.name, t.kind, t.start, t.count) for t in plan.tokens] == expected
    for layer in plan.layers:
        assert list(layer.active) == [
            m.name for m in hierarchy.modules if layers[m.name] == layer.index
        ]
        mask = layer.mask
        assert len(mask) == len(hierarchy.modules)
        assert all(len(row) == offset for row in mask)


def test_stack_dist_tokens_by_hand() -> None:
    plan = lower(load(ROOT / "hierarchies" / "stack_dist.hier"))
    # Lang 16 tokens, Image 128/16 = 8 x 8 = 64 patches, EE 1, then 7 module slots.
    assert [(t.name, t.start, t.count) for t in plan.tokens][:4] == [
        ("Lang", 0, 16),
        ("Image", 16, 64),
        ("EE", 80, 1),
        ("Task", 81, 1),
    ]
    assert plan.token_count == 88
    assert [list(layer.active) for layer in plan.layers] == [
        ["Task", "Top", "Bottom", "Arm"],
        ["TopLoc", "BotLoc"],
        ["CTRL"],
    ]
    top_loc = plan.target("TopLoc")
    assert top_loc.layer == 2
    # A focus narrows the target to the focused source: the image, not the Top slot.
    assert list(top_loc.keys) == list(range(16, 80))
    assert plan.layers[1].allowed_tokens(3) == list(range(16, 80)) + [82]
    assert [(f.source, f.kind, f.start, f.count) for f in top_loc.focus] == [
        ("Image", "patch", 16, 64)
    ]
    assert [(f.source, f.kind) for f in plan.target("Top").focus] == [("Lang", "tokens")]
    assert plan.target("CTRL").keys == (81, 84, 85, 86)  # no focus: every source's token
    heads = {h.module: (h.type, h.dim, h.loss, h.label) for h in plan.heads}
    assert heads["Top"] == ("category", 4, "cross_entropy", "slot(top)")
    assert heads["TopLoc"] == ("point2d", 2, "l1", "detect(Top)")
    assert heads["Arm"] == ("vector", 7, "mse", "field(robot0_eef_pose)")
    assert heads["CTRL"] == ("action", 7, "l1", "action")
    assert plan.head("TopLoc").scale == (128, 128)


@pytest.mark.parametrize("path", LIBRARY, ids=lambda p: p.stem)
def test_hard_mask_rows_are_exactly_the_sources_or_the_own_slot(path: Path) -> None:
    hierarchy = load(path)
    plan = lower(hierarchy, "hard")
    blocks = {t.name: range(t.start, t.stop) for t in plan.tokens}
    for layer in plan.layers:
        for row, module in enumerate(hierarchy.modules):
            allowed = {i for i, bit in enumerate(layer.mask[row]) if bit}
            if module.name in layer.active:
                expected = {i for name in module.source_names for i in blocks[name]}
            else:
                expected = set(blocks[module.name])
            assert allowed == expected, (layer.index, module.name)
            assert allowed, "no mask row may be empty"


@pytest.mark.parametrize("mode", ["soft", "none"])
def test_soft_and_none_have_no_mask(mode: str) -> None:
    plan = lower(load(ROOT / "hierarchies" / "sort.hier"), mode)  # type: ignore[arg-type]
    assert all(all(all(row) for row in layer.mask) for layer in plan.layers)
    assert plan.losses.hierarchy is (mode == "soft")
    # The targets are the hierarchy's whatever the mask: L_h needs them under `soft`.
    assert (
        plan.target("ObjLoc").keys
        == lower(load(ROOT / "hierarchies" / "sort.hier")).target("ObjLoc").keys
    )


def test_plan_json_is_deterministic_and_ignores_layout_and_comments() -> None:
    text = (ROOT / "hierarchies" / "lift.hier").read_text()
    messy = "# a new comment\n" + text.replace("  ", "    ").replace("<-", "  <-")
    first = lower(load(text)).to_json(indent=2)
    assert first == lower(load(text)).to_json(indent=2)
    assert first == lower(load(messy)).to_json(indent=2)
    assert json.loads(first)["hash"] == load(text).hash
    assert lower(load(text), "soft").to_json() != lower(load(text), "hard").to_json()


def test_plan_round_trips_through_json() -> None:
    plan = lower(load(ROOT / "hierarchies" / "stack_dist.hier"))
    again = Plan.from_json(plan.to_json())
    assert again == plan
    assert again.to_json(indent=2) == plan.to_json(indent=2)
    data = json.loads(plan.to_json())
    for key in ("hierarchy", "version", "hash", "tokens", "layers", "heads", "targets"):
        assert key in data
    assert set(data["layers"][0]) == {"index", "active", "mask"}
    assert "canonical_text" in data and data["canonical_text"].startswith("hierarchy stack_dist")


def test_unknown_mask_mode_is_a_clear_error() -> None:
    with pytest.raises(LoweringError, match="use one of hard, soft, none"):
        lower(load(ROOT / "hierarchies" / "lift.hier"), "sparse")  # type: ignore[arg-type]


def test_latent_module_has_no_head_but_a_target() -> None:
    plan = lower(
        load(
            'hierarchy t {\n  instruction "go"\n  input V : vector(3)\n'
            "  module Hidden : latent <- V\n  module Act : action(2) <- Hidden ~ action\n"
            "  output Act\n}\n"
        )
    )
    assert plan.head("Hidden") is None
    assert plan.target("Hidden").keys == (0,)
    assert plan.head("Act").dim == 2


TWO_CAMERAS = """\
hierarchy t {
  instruction "reach the {object}"
  input Lang  : text(tokens=8)
  input Front : image(64, patch=16)
  input Wrist : image(32, patch=16)
  module Object   : category(red) <- Lang@label           ~ slot(object)
  module WristLoc : point2d       <- Wrist@label, Object  ~ detect(Object)
  module Guess    : point2d       <- Object               ~ detect(Object)
  module Act      : action(2)     <- WristLoc, Guess      ~ action
  output Act
}
"""


def test_a_point_head_names_the_image_its_pixels_are_in() -> None:
    plan = lower(load(TWO_CAMERAS))
    # Its own image source; without one, the first image input (as its scale says).
    assert (plan.head("WristLoc").image, plan.head("WristLoc").scale) == ("Wrist", (32, 32))
    assert (plan.head("Guess").image, plan.head("Guess").scale) == ("Front", (64, 64))
    assert plan.point_image("WristLoc") == "Wrist" and plan.point_image("Guess") == "Front"
    # A plan saved before heads named their image gets the same answer from its layout.
    data = json.loads(plan.to_json())
    for head in data["heads"]:
        del head["image"]
    older = Plan.model_validate(data)
    assert older.head("WristLoc").image is None
    assert older.point_image("WristLoc") == "Wrist" and older.point_image("Guess") == "Front"


# --- the command ------------------------------------------------------------


def test_compile_json_and_output_file_agree(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    source = str(ROOT / "hierarchies" / "stack.hier")
    assert main(["compile", source, "--json"]) == 0
    printed = capsys.readouterr().out
    target = tmp_path / "out" / "plan.json"
    assert main(["compile", source, "-o", str(target)]) == 0
    assert target.read_text() == printed
    assert Plan.from_json(printed).mask_mode == "hard"
    assert main(["compile", source, "--mask", "none", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["mask_mode"] == "none"


def test_compile_summary_names_layers_and_heads(capsys: pytest.CaptureFixture) -> None:
    assert main(["compile", str(ROOT / "hierarchies" / "sort.hier")]) == 0
    out = capsys.readouterr().out
    assert "mask hard" in out and "ObjLoc" in out and "detect(Object)" in out


def test_compile_rejects_invalid_and_missing_files(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    bad = tmp_path / "bad.hier"
    bad.write_text(
        'hierarchy b {\n  instruction "x"\n  module A : action(2) <- Nope ~ action\n  output A\n}\n'
    )
    assert main(["compile", str(bad)]) == 1
    assert "E102" in capsys.readouterr().err
    assert main(["compile", str(tmp_path / "missing.hier")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no such file" in err[0]
    assert main(["compile", str(tmp_path)]) == 2
    assert "is a folder; compile one .hier file" in capsys.readouterr().err


def test_compile_does_not_import_torch() -> None:
    code = (
        "import sys, io, contextlib\n"
        "from automa_dsl.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        f"    main(['compile', {str(ROOT / 'hierarchies' / 'lift.hier')!r}, '--json'])\n"
        "print('torch' in sys.modules)\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    )
    assert result.stdout.strip() == "False"


def test_the_package_exports_the_model_api_lazily() -> None:
    code = (
        "import sys, compiler\n"
        "print('torch' in sys.modules)\n"
        "from compiler import build_model, ModelConfig, Trainer, compute_losses, make_batch\n"
        "print('torch' in sys.modules)\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    )
    assert result.stdout.split() == ["False", "True"]
