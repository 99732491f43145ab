"""The checkpoint format: round trip, atomic writes, no pickle, and a clear error for bad files."""

from __future__ import annotations

import json
import os
import pickle
import struct
from pathlib import Path

import pytest
import torch

from automa_dsl.cli import main
from compiler import lower
from compiler.checkpoint import (
    CheckpointError,
    HierarchyMismatch,
    load_checkpoint,
    read_checkpoint,
    save_checkpoint,
    weights_digest,
)
from compiler.config import TrainConfig
from compiler.model import build_model
from compiler.sources import SyntheticSource

from .support import LIBRARY, TINY, library


@pytest.fixture(scope="module")
def lift_checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An (untrained) synthetic_lift checkpoint with full metadata."""
    path = tmp_path_factory.mktemp("ckpt") / "lift.ckpt"
    model = build_model(lower(library("synthetic_lift")), TINY)
    source = SyntheticSource("lift", train_size=16, held_out_size=4)
    save_checkpoint(
        path,
        model,
        training=TrainConfig(steps=3, batch_size=4),
        dataset=source.info(),
        step=3,
        metrics={"success": 0.25},
    )
    return path


def _rewrite(path: Path, out: Path, edit) -> Path:  # noqa: ANN001
    """Write a copy of a checkpoint whose header JSON went through `edit`."""
    data = path.read_bytes()
    (size,) = struct.unpack("<Q", data[:8])
    header = json.loads(data[8 : 8 + size])
    body = data[8 + size :]
    header, body = edit(header, body)
    raw = json.dumps(header).encode()
    out.write_bytes(struct.pack("<Q", len(raw)) + raw + body)
    return out


def _edit_meta(change):  # noqa: ANN001, ANN202
    def edit(header, body):  # noqa: ANN001, ANN202
        meta = json.loads(header["__metadata__"]["automa"])
        change(meta)
        header["__metadata__"]["automa"] = json.dumps(meta)
        return header, body

    return edit


def test_round_trip_keeps_weights_bit_for_bit_and_the_metadata(lift_checkpoint: Path) -> None:
    checkpoint = load_checkpoint(lift_checkpoint, library("synthetic_lift"))
    model = build_model(lower(library("synthetic_lift")), TINY)
    assert set(checkpoint.tensors) == set(model.state_dict())
    for name, value in model.state_dict().items():
        assert torch.equal(checkpoint.tensors[name], value), name
    meta = checkpoint.meta
    hierarchy = library("synthetic_lift")
    assert meta.hierarchy.hash == hierarchy.hash
    assert meta.hierarchy.canonical_text == hierarchy.canonical_text()
    assert checkpoint.hierarchy == hierarchy
    assert checkpoint.plan == lower(hierarchy)
    assert checkpoint.model_config == TINY
    assert meta.training is not None and meta.training["steps"] == 3
    assert meta.dataset is not None and meta.dataset.source == "synthetic:lift"
    assert meta.dataset.fingerprint == SyntheticSource("lift", 16, 4).info().fingerprint
    assert len(meta.dataset.normalisation["action"].mean) == 2
    assert len(meta.dataset.normalisation["obs/Image"].std) == 3
    assert (meta.step, meta.metrics) == (3, {"success": 0.25})
    assert meta.weights_sha256 == weights_digest(model.state_dict())
    rebuilt = checkpoint.build_model()
    batch = SyntheticSource("lift", 4, 4).training()
    from compiler.batch import make_batch

    inputs = make_batch(rebuilt.plan, batch, [0, 1, 2, 3]).inputs
    model.eval()
    rebuilt.eval()
    with torch.no_grad():
        assert torch.equal(model(inputs).predictions["CTRL"], rebuilt(inputs).predictions["CTRL"])


def test_dataset_fingerprint_changes_with_the_samples() -> None:
    assert SyntheticSource("lift", 16, 4, seed=1).info().fingerprint != (
        SyntheticSource("lift", 16, 4, seed=2).info().fingerprint
    )


def test_loading_never_unpickles(lift_checkpoint: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
        raise AssertionError("pickle was used")

    monkeypatch.setattr(torch, "load", refuse)
    monkeypatch.setattr(pickle, "load", refuse)
    monkeypatch.setattr(pickle, "loads", refuse)
    monkeypatch.setattr(pickle, "Unpickler", refuse)
    assert read_checkpoint(lift_checkpoint).build_model() is not None


def test_a_failed_write_leaves_the_old_checkpoint(
    lift_checkpoint: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "latest.ckpt"
    path.write_bytes(lift_checkpoint.read_bytes())

    def broken_fsync(fd: int) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "fsync", broken_fsync)
    model = build_model(lower(library("synthetic_lift")), TINY)
    with pytest.raises(OSError):
        save_checkpoint(path, model, step=99)
    assert path.read_bytes() == lift_checkpoint.read_bytes()
    assert [p.name for p in tmp_path.iterdir()] == ["latest.ckpt"]  # no temporary file left


def test_another_hierarchy_is_refused_except_through_a_reuse_plan(lift_checkpoint: Path) -> None:
    with pytest.raises(HierarchyMismatch) as caught:
        load_checkpoint(lift_checkpoint, library("synthetic_stack"))
    message = str(caught.value)
    assert "holds `synthetic_lift`" in message and "not `synthetic_stack`" in message
    assert "--init-from" in message and "reuse plan" in message


# --- bad files: one clear line each ----------------------------------------------------------


def _flip_weight_byte(path: Path, out: Path) -> Path:
    data = bytearray(path.read_bytes())
    data[-5] ^= 0xFF
    out.write_bytes(bytes(data))
    return out


def _drop_tensor(path: Path, out: Path) -> Path:
    # A file that is consistent in itself (digest included) but lacks a tensor its plan needs.
    from safetensors.torch import load, save

    data = path.read_bytes()
    (size,) = struct.unpack("<Q", data[:8])
    header = json.loads(data[8 : 8 + size])
    tensors = load(data)
    del tensors["heads.CTRL.mlp.2.weight"]
    meta = json.loads(header["__metadata__"]["automa"])
    meta["weights_sha256"] = weights_digest(tensors)
    out.write_bytes(save(tensors, metadata={"automa": json.dumps(meta)}))
    return out


def _wrong_hash(meta: dict) -> None:
    meta["hierarchy"]["hash"] = "0" * 64


BAD_FILES = {
    "empty": (lambda p, o: (o.write_bytes(b""), o)[1], "fewer than a header"),
    "not_safetensors": (
        lambda p, o: (o.write_text("hello, I am not a checkpoint\n"), o)[1],
        "not a safetensors header",
    ),
    "truncated_header": (
        lambda p, o: (o.write_bytes(p.read_bytes()[:100]), o)[1],
        "is truncated: its header needs",
    ),
    "truncated_weights": (
        lambda p, o: (o.write_bytes(p.read_bytes()[:-1000]), o)[1],
        "is truncated:",
    ),
    "trailing_bytes": (
        lambda p, o: (o.write_bytes(p.read_bytes() + b"extra"), o)[1],
        "5 bytes follow its last tensor",
    ),
    "flipped_weight": (_flip_weight_byte, "do not match their checksum, so the file is corrupt"),
    "wrong_hash": (
        lambda p, o: _rewrite(p, o, _edit_meta(_wrong_hash)),
        "is not the hash of its hierarchy text",
    ),
    "missing_tensor": (
        _drop_tensor,
        "lacks 1 tensor that its plan needs (`heads.CTRL.mlp.2.weight`)",
    ),
    "no_metadata": (
        lambda p, o: _rewrite(
            p, o, lambda h, b: ({k: v for k, v in h.items() if k != "__metadata__"}, b)
        ),
        "without automa metadata",
    ),
    "bad_metadata": (
        lambda p, o: _rewrite(p, o, _edit_meta(lambda m: m.pop("plan"))),
        "metadata field `plan` is invalid",
    ),
}


@pytest.mark.parametrize("kind", sorted(BAD_FILES))
def test_bad_checkpoints_get_one_clear_line(
    kind: str, lift_checkpoint: Path, tmp_path: Path
) -> None:
    make, expected = BAD_FILES[kind]
    bad = make(lift_checkpoint, tmp_path / f"{kind}.ckpt")
    with pytest.raises(CheckpointError) as caught:
        read_checkpoint(bad)
    message = str(caught.value)
    assert expected in message
    assert str(bad) in message and "\n" not in message


@pytest.mark.parametrize(
    "kind", ["truncated_weights", "flipped_weight", "wrong_hash", "missing_tensor"]
)
@pytest.mark.parametrize("command", ["reuse", "train"])
def test_bad_checkpoints_through_the_cli(
    kind: str,
    command: str,
    lift_checkpoint: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    make, expected = BAD_FILES[kind]
    bad = make(lift_checkpoint, tmp_path / f"{kind}.ckpt")
    child = str(LIBRARY / "synthetic_stack.hier")
    if command == "reuse":
        argv = ["reuse", child, "--from", str(bad)]
    else:
        argv = [
            "train",
            child,
            "--synthetic",
            "stack",
            "--init-from",
            str(bad),
            "--steps",
            "1",
            "--out",
            str(tmp_path / "run"),
            "--quiet",
        ]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"automa {command}: error: ") and expected in err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert not (tmp_path / "run").exists()


def test_cli_subprocess_prints_no_traceback(lift_checkpoint: Path, tmp_path: Path) -> None:
    import subprocess
    import sys

    bad = tmp_path / "cut.ckpt"
    bad.write_bytes(lift_checkpoint.read_bytes()[:-10])
    done = subprocess.run(
        [
            str(Path(sys.executable).parent / "automa"),
            "reuse",
            str(LIBRARY / "synthetic_stack.hier"),
            "--from",
            str(bad),
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 2
    assert "Traceback" not in done.stderr and "is truncated" in done.stderr
    assert done.stdout == ""


def test_missing_file_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(CheckpointError, match="cannot read checkpoint .*: no such file"):
        read_checkpoint(tmp_path / "nothing.ckpt")
