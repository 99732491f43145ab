"""The checkpoint format: one safetensors file whose header carries automa's JSON metadata.

Layout (`automa-checkpoint/1`): the model's tensors under their parameter names
(`inputs.*`, `modules.*`, `layers.*`, `heads.*`), and in the safetensors header's
`__metadata__` one key, `automa`, whose value is a JSON object with

- `hierarchy`: name, version, hash and canonical text of the hierarchy trained;
- `plan`: the compiled plan (`compiler.plan.Plan` JSON);
- `model` and `training`: the model and training configs;
- `dataset`: where the samples came from, their fingerprint and normalisation stats;
- `step`, `metrics`, and `reuse` (the reuse plan the run started from, if any);
- `weights_sha256`: a digest of every tensor (name, dtype, shape, bytes).

safetensors holds no code, so loading never unpickles anything. Reading checks,
in order: the file's framing (truncation, trailing bytes), the metadata, that the
hash is the canonical text's, that the tensors are exactly the plan's, and the
weights digest. `load_checkpoint(path, hierarchy)` also refuses a checkpoint of
another hierarchy: that takes a reuse plan (`compiler.reuse`).
"""

from __future__ import annotations

import hashlib
import json
import os
import struct
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from automa_dsl.files import atomic_write_bytes
from automa_dsl.model import Hierarchy

if TYPE_CHECKING:
    import torch

    from compiler.config import ModelConfig, TrainConfig
    from compiler.model import PlanModel
    from compiler.plan import Plan
    from compiler.reuse import ReusePlan

CHECKPOINT_FORMAT: Final = "automa-checkpoint/1"
METADATA_KEY: Final = "automa"
CHECKPOINT_SUFFIX: Final = ".ckpt"
# A header is JSON of names and offsets; anything larger than this is not ours.
_MAX_HEADER_BYTES = 256 * 1024 * 1024


class CheckpointError(ValueError):
    """A checkpoint cannot be used: one line naming the file, the problem and a fix."""


class HierarchyMismatch(CheckpointError):
    """The checkpoint holds another hierarchy than the one asked for."""


class _Frozen(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Stats(_Frozen):
    """Per-dimension statistics of one array of the training set."""

    mean: tuple[float, ...]
    std: tuple[float, ...]
    min: tuple[float, ...]
    max: tuple[float, ...]


class DatasetInfo(_Frozen):
    """Where the training samples came from, and what they looked like."""

    source: str = Field(description="e.g. `synthetic:stack_dist` or a dataset path")
    fingerprint: str = Field(description="sha256 of the training samples")
    samples: int = Field(ge=0)
    details: dict[str, Any] = Field(default_factory=dict)
    normalisation: dict[str, Stats] = Field(
        default_factory=dict, description="by array: `action`, `obs/<Input>`, `field/<key>`"
    )


class HierarchyRecord(_Frozen):
    """The hierarchy a checkpoint was trained for."""

    name: str
    version: int
    hash: str
    canonical_text: str


class CheckpointMeta(_Frozen):
    """Everything in a checkpoint besides its tensors."""

    format: Literal["automa-checkpoint/1"] = CHECKPOINT_FORMAT
    hierarchy: HierarchyRecord
    plan: dict[str, Any]
    model: dict[str, Any]
    training: dict[str, Any] | None = None
    dataset: DatasetInfo | None = None
    step: int = Field(default=0, ge=0)
    metrics: dict[str, float] = Field(default_factory=dict)
    reuse: dict[str, Any] | None = None
    weights_sha256: str
    tensors: int = Field(ge=0)
    automa_version: str = "unknown"


@dataclass(frozen=True)
class Checkpoint:
    """A checkpoint read and verified: its metadata and tensors."""

    path: str
    meta: CheckpointMeta
    tensors: dict[str, torch.Tensor]

    @cached_property
    def plan(self) -> Plan:
        """The compiled plan it was trained with."""
        from compiler.plan import Plan

        return Plan.model_validate(self.meta.plan)

    @cached_property
    def hierarchy(self) -> Hierarchy:
        """Its hierarchy, read back from the canonical text."""
        from automa_dsl.loader import analyse_text

        analysis = analyse_text(self.meta.hierarchy.canonical_text, f"{self.path}:hierarchy")
        if not analysis.ok or analysis.hierarchy is None:
            first = analysis.errors[0].message if analysis.errors else "it does not parse"
            raise CheckpointError(
                f"`{self.path}`: its hierarchy text is not valid ({first}); "
                "the checkpoint was altered or is from an incompatible automa"
            )
        return analysis.hierarchy

    @property
    def model_config(self) -> ModelConfig:
        """The model config it was trained with."""
        return model_config_from(self.meta.model, self.path)

    @property
    def shapes(self) -> dict[str, tuple[int, ...]]:
        """Every tensor's shape."""
        return {name: tuple(tensor.shape) for name, tensor in self.tensors.items()}

    def build_model(self) -> PlanModel:
        """The trained model: built from the plan and config, with these weights."""
        from compiler.model import build_model

        model = build_model(self.plan, self.model_config)
        model.load_state_dict(self.tensors, strict=True)
        return model


# --- writing ---------------------------------------------------------------------


def save_checkpoint(
    path: str | os.PathLike[str],
    model: PlanModel,
    *,
    training: TrainConfig | None = None,
    dataset: DatasetInfo | None = None,
    step: int = 0,
    metrics: Mapping[str, float] | None = None,
    reuse: ReusePlan | None = None,
) -> CheckpointMeta:
    """Write `model` and its metadata to `path` atomically; return the metadata."""
    import importlib.metadata

    from safetensors.torch import save

    tensors = {
        name: tensor.detach().to("cpu").contiguous().clone()
        for name, tensor in model.state_dict().items()
    }
    plan = model.plan
    try:
        version = importlib.metadata.version("automa")
    except importlib.metadata.PackageNotFoundError:
        version = "unknown"
    meta = CheckpointMeta(
        hierarchy=HierarchyRecord(
            name=plan.hierarchy,
            version=plan.version,
            hash=plan.hash,
            canonical_text=plan.canonical_text,
        ),
        plan=plan.to_dict(),
        model=model.config.to_dict(),
        training=training.to_dict() if training is not None else None,
        dataset=dataset,
        step=step,
        metrics={key: float(value) for key, value in (metrics or {}).items()},
        reuse=reuse.to_dict() if reuse is not None else None,
        weights_sha256=weights_digest(tensors),
        tensors=len(tensors),
        automa_version=version,
    )
    header = {METADATA_KEY: meta.model_dump_json()}
    atomic_write_bytes(path, save(tensors, metadata=header))
    return meta


def weights_digest(tensors: Mapping[str, torch.Tensor]) -> str:
    """sha256 over every tensor's name, dtype, shape and bytes, in name order."""
    import torch

    digest = hashlib.sha256()
    for name in sorted(tensors):
        tensor = tensors[name].detach().to("cpu").contiguous()
        digest.update(f"{name}\0{tensor.dtype}\0{tuple(tensor.shape)}\0".encode())
        digest.update(tensor.reshape(-1).view(torch.uint8).numpy().tobytes())
    return digest.hexdigest()


# --- reading ---------------------------------------------------------------------


def read_checkpoint(path: str | os.PathLike[str]) -> Checkpoint:
    """Read and verify a checkpoint; raise CheckpointError with a one-line reason."""
    name = os.fspath(path)
    data = _read_bytes(name)
    header = _header(name, data)
    meta = _metadata(name, header)
    tensors = _tensors(name, data)
    checkpoint = Checkpoint(name, meta, tensors)
    _check_hash(checkpoint)
    _check_tensors(checkpoint)
    if weights_digest(tensors) != meta.weights_sha256:
        raise CheckpointError(
            f"`{name}`: the weights do not match their checksum, so the file is corrupt; "
            "use another checkpoint or train again"
        )
    return checkpoint


def load_checkpoint(path: str | os.PathLike[str], hierarchy: Hierarchy | None = None) -> Checkpoint:
    """Read a checkpoint and, given a hierarchy, refuse it unless it was trained for that one."""
    checkpoint = read_checkpoint(path)
    if hierarchy is not None:
        require_hierarchy(checkpoint, hierarchy)
    return checkpoint


def require_hierarchy(checkpoint: Checkpoint, hierarchy: Hierarchy) -> None:
    """Raise HierarchyMismatch unless `checkpoint` holds exactly `hierarchy` (by hash)."""
    record = checkpoint.meta.hierarchy
    if record.hash == hierarchy.hash:
        return
    raise HierarchyMismatch(
        f"`{checkpoint.path}` holds `{record.name}` (hash {record.hash[:12]}), not "
        f"`{hierarchy.name}` (hash {hierarchy.hash[:12]}); to start `{hierarchy.name}` "
        f"from it, go through a reuse plan: automa train {hierarchy.name}.hier "
        f"--init-from {checkpoint.path}"
    )


def model_config_from(data: Mapping[str, Any], where: str = "the checkpoint") -> ModelConfig:
    """A ModelConfig from its dict form, with a clear error for bad values."""
    from compiler.config import ConfigError, ModelConfig

    try:
        return ModelConfig(**dict(data))
    except (TypeError, ConfigError) as error:
        raise CheckpointError(f"`{where}`: its model config is invalid ({error})") from None


def train_config_from(data: Mapping[str, Any]) -> TrainConfig:
    """A TrainConfig (with its loss config and curriculum) from its dict form."""
    from compiler.config import CurriculumStage, LossConfig, TrainConfig

    values = dict(data)
    loss = dict(values.pop("loss", {}) or {})
    curriculum = tuple(CurriculumStage(**stage) for stage in loss.pop("curriculum", ()) or ())
    return TrainConfig(**values, loss=LossConfig(**loss, curriculum=curriculum))


def _read_bytes(name: str) -> bytes:
    try:
        with open(name, "rb") as handle:
            return handle.read()
    except FileNotFoundError:
        reason = "no such file"
    except IsADirectoryError:
        reason = "is a folder"
    except PermissionError:
        reason = "permission denied"
    except OSError as error:
        reason = error.strerror or str(error)
    raise CheckpointError(f"cannot read checkpoint `{name}`: {reason}")


def _header(name: str, data: bytes) -> dict[str, Any]:
    """The safetensors header, after checking that the file is exactly as long as it says."""
    not_ours = f"`{name}` is not an automa checkpoint"
    if len(data) < 8:
        raise CheckpointError(
            f"{not_ours}: it has {len(data)} bytes, fewer than a header; "
            "it is truncated or empty: use another checkpoint or train again"
        )
    (size,) = struct.unpack("<Q", data[:8])
    if size > _MAX_HEADER_BYTES:
        raise CheckpointError(f"{not_ours}: its first bytes are not a safetensors header")
    if 8 + size > len(data):
        raise CheckpointError(
            f"`{name}` is truncated: its header needs {8 + size} bytes, the file has "
            f"{len(data)}; use another checkpoint or train again"
        )
    try:
        header = json.loads(data[8 : 8 + size])
    except (UnicodeDecodeError, json.JSONDecodeError):
        raise CheckpointError(
            f"`{name}` is corrupt: its header is not valid JSON; use another checkpoint"
        ) from None
    if not isinstance(header, dict):
        raise CheckpointError(f"`{name}` is corrupt: its header is not a JSON object")
    end = 0
    for key, entry in header.items():
        if key == "__metadata__":
            continue
        offsets = entry.get("data_offsets") if isinstance(entry, dict) else None
        if (
            not isinstance(offsets, list)
            or len(offsets) != 2
            or not all(isinstance(value, int) for value in offsets)
        ):
            raise CheckpointError(f"`{name}` is corrupt: tensor `{key}` has no valid offsets")
        end = max(end, offsets[1])
    expected = 8 + size + end
    if len(data) < expected:
        raise CheckpointError(
            f"`{name}` is truncated: {len(data)} of {expected} bytes; "
            "use another checkpoint or train again"
        )
    if len(data) > expected:
        raise CheckpointError(
            f"`{name}` is corrupt: {len(data) - expected} bytes follow its last tensor; "
            "use another checkpoint or train again"
        )
    return header


def _metadata(name: str, header: Mapping[str, Any]) -> CheckpointMeta:
    metadata = header.get("__metadata__")
    if not isinstance(metadata, dict) or METADATA_KEY not in metadata:
        raise CheckpointError(
            f"`{name}` is a safetensors file without automa metadata, not an automa checkpoint; "
            "write checkpoints with `automa train`"
        )
    try:
        raw = json.loads(metadata[METADATA_KEY])
    except (TypeError, json.JSONDecodeError):
        raise CheckpointError(f"`{name}` is corrupt: its automa metadata is not JSON") from None
    if isinstance(raw, dict) and raw.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(
            f"`{name}` has format {raw.get('format')!r}; this automa reads {CHECKPOINT_FORMAT!r}"
        )
    try:
        return CheckpointMeta.model_validate(raw)
    except ValidationError as error:
        first = error.errors()[0]
        where = ".".join(str(part) for part in first["loc"]) or "metadata"
        raise CheckpointError(
            f"`{name}` is corrupt: its metadata field `{where}` is invalid ({first['msg']})"
        ) from None


def _tensors(name: str, data: bytes) -> dict[str, torch.Tensor]:
    from safetensors import SafetensorError
    from safetensors.torch import load

    try:
        return load(data)
    except (SafetensorError, ValueError, RuntimeError) as error:
        reason = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise CheckpointError(
            f"`{name}` is corrupt: its tensors cannot be read ({reason}); use another checkpoint"
        ) from None


def _check_hash(checkpoint: Checkpoint) -> None:
    record = checkpoint.meta.hierarchy
    actual = hashlib.sha256(record.canonical_text.encode("utf-8")).hexdigest()
    if actual != record.hash:
        raise CheckpointError(
            f"`{checkpoint.path}`: the hierarchy hash {record.hash[:12]} is not the hash of its "
            f"hierarchy text ({actual[:12]}); the metadata was altered: use another checkpoint"
        )
    if checkpoint.meta.plan.get("hash") != record.hash:
        raise CheckpointError(
            f"`{checkpoint.path}`: its plan is for another hierarchy than its hash says; "
            "the metadata was altered: use another checkpoint"
        )


def _check_tensors(checkpoint: Checkpoint) -> None:
    """The tensors must be exactly those of the model the plan and config build."""
    from compiler.reuse import parameter_shapes

    try:
        plan = checkpoint.plan
    except ValidationError:
        raise CheckpointError(
            f"`{checkpoint.path}` is corrupt: its plan does not validate; use another checkpoint"
        ) from None
    try:
        expected = parameter_shapes(plan, checkpoint.model_config)
    except RuntimeError as error:  # e.g. the text encoder it used is not installed
        raise CheckpointError(f"`{checkpoint.path}` cannot be rebuilt here: {error}") from None
    shapes = checkpoint.shapes
    missing = [n for n in expected if n not in shapes]
    if missing:
        raise CheckpointError(
            f"`{checkpoint.path}` lacks {len(missing)} tensor{'s' * (len(missing) != 1)} that "
            f"its plan needs ({_few(missing)}); the file is incomplete: train it again"
        )
    extra = [n for n in shapes if n not in expected]
    if extra:
        raise CheckpointError(
            f"`{checkpoint.path}` has {len(extra)} tensor{'s' * (len(extra) != 1)} that its plan "
            f"does not ({_few(extra)}); it was written by another model: train it again"
        )
    wrong = [n for n in expected if tuple(shapes[n]) != tuple(expected[n])]
    if wrong:
        first = wrong[0]
        raise CheckpointError(
            f"`{checkpoint.path}`: tensor `{first}` is {tuple(shapes[first])}, its plan needs "
            f"{tuple(expected[first])}; the file is inconsistent: train it again"
        )


def _few(names: list[str], limit: int = 3) -> str:
    shown = ", ".join(f"`{n}`" for n in names[:limit])
    return shown + (f" and {len(names) - limit} more" if len(names) > limit else "")


def default_checkpoint(out: str | os.PathLike[str]) -> Path:
    """The latest checkpoint of a run folder."""
    return Path(out) / f"latest{CHECKPOINT_SUFFIX}"
