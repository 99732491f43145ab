"""The owlvit detector runs end to end on a tiny random-init OWL-ViT (no weights needed)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

AUTOMA = [str(Path(sys.executable).with_name("automa"))]
HIER = Path(__file__).resolve().parents[2] / "hierarchies" / "sort_dist.hier"


def byte_symbols() -> list[str]:
    """GPT-2/CLIP's printable stand-in for each of the 256 byte values."""
    printable = list(range(ord("!"), ord("~") + 1)) + list(range(ord("¡"), ord("¬") + 1))
    printable += list(range(ord("®"), ord("ÿ") + 1))
    codes, extra = [], 0
    for byte in range(256):
        if byte in printable:
            codes.append(byte)
        else:
            codes.append(256 + extra)
            extra += 1
    return [chr(c) for c in codes]


def tiny_owlvit(folder: Path) -> None:
    """Save a randomly initialised 1-layer OWL-ViT with a byte-level CLIP tokenizer."""
    transformers = pytest.importorskip("transformers")
    symbols = byte_symbols()
    vocab = {s: i for i, s in enumerate(symbols + [s + "</w>" for s in symbols])}
    vocab["<|startoftext|>"] = len(vocab)
    vocab["<|endoftext|>"] = len(vocab)
    (folder / "vocab.json").write_text(json.dumps(vocab))
    (folder / "merges.txt").write_text("#version: 0.2\n")
    tokenizer = transformers.CLIPTokenizer(str(folder / "vocab.json"), str(folder / "merges.txt"))
    images = transformers.OwlViTImageProcessor(
        size={"height": 32, "width": 32}, crop_size={"height": 32, "width": 32}
    )
    transformers.OwlViTProcessor(image_processor=images, tokenizer=tokenizer).save_pretrained(
        folder
    )
    small = {
        "hidden_size": 32,
        "intermediate_size": 37,
        "num_hidden_layers": 1,
        "num_attention_heads": 2,
    }
    config = transformers.OwlViTConfig(
        text_config={
            **small,
            "vocab_size": len(vocab),
            "max_position_embeddings": 64,
            "bos_token_id": vocab["<|startoftext|>"],
            "eos_token_id": vocab["<|endoftext|>"],
            "pad_token_id": 0,
        },
        vision_config={**small, "image_size": 32, "patch_size": 8},
        projection_dim=32,
    )
    transformers.OwlViTForObjectDetection(config).save_pretrained(folder)


def test_owlvit_labels_have_pixel_shape(datasets, tmp_path):
    weights = tmp_path / "owlvit"
    weights.mkdir()
    tiny_owlvit(weights)
    out = tmp_path / "labels.h5"
    command = AUTOMA + [
        "label",
        str(datasets["sort"]),
        "--hierarchy",
        str(HIER.with_name("sort.hier")),
        "--detector",
        "owlvit",
        "--owlvit-weights",
        str(weights),
        "-o",
        str(out),
    ]
    result = subprocess.run(command, capture_output=True, text=True, timeout=240)
    assert result.returncode == 0, result.stderr[-2000:]
    with h5py.File(out, "r") as labels:
        assert labels.attrs["detector"] == "owlvit"
        uv = labels["demo_0/ObjLoc/target"][:]
        assert uv.shape[1] == 2 and np.isfinite(uv).all()
        assert (uv >= -0.5).all() and (uv <= 64 - 0.5).all()


def test_owlvit_without_weights_is_one_line(datasets, tmp_path):
    command = AUTOMA + [
        "label",
        str(datasets["sort"]),
        "--hierarchy",
        str(HIER.with_name("sort.hier")),
        "--detector",
        "owlvit",
        "-o",
        str(tmp_path / "x.h5"),
    ]
    result = subprocess.run(command, capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and "--owlvit-weights" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
