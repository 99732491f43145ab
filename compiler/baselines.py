"""The Image-BC baseline (after BC-Z): a ResNet-18 with FiLM on the language embedding.

It is a model, not a plan: it ignores the hierarchy's modules and maps the plan's inputs
(image, instruction, and any vector inputs) straight to the output module's action.
It speaks the generic model's interface where training needs it (`.plan`, `.config`,
a `ModelOutput` with the output head's prediction), so `compiler.training.Trainer`
trains it with the action loss alone (L_h and L_sub have no module to act on).

ResNet-18: a 7x7/2 stem and max pool, then BasicBlock x [2, 2, 2, 2] at widths
w, 2w, 4w, 8w (w = 64 as in ResNet-18), GroupNorm instead of BatchNorm (small batches,
and data-parallel replicas then compute the same function), FiLM (a per-channel scale
and shift from the mean-pooled instruction tokens) after every block, global average
pooling. Randomly initialised: no pretrained weights are reachable here.

Checkpoints use the same safetensors framing as `compiler.checkpoint` with their own
metadata key, `automa_baseline` (format `automa-baseline/1`).
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict, dataclass
from typing import Any, Final, Literal

import torch
from torch import nn

from compiler.config import ConfigError, ModelConfig
from compiler.encoders import TextEncoder, build_encoder
from compiler.model import ModelOutput
from compiler.plan import Plan

BASELINE_FORMAT: Final = "automa-baseline/1"
BASELINE_KEY: Final = "automa_baseline"


@dataclass(frozen=True)
class ImageBCConfig:
    """Widths of the Image-BC baseline."""

    base_width: int = 64  # ResNet-18's first stage; 128, 256, 512 follow
    groups: int = 8  # GroupNorm groups
    text_width: int = 128  # width of the instruction tokens before pooling
    text_encoder: Literal["auto", "minilm", "learned"] = "auto"
    head_width: int = 256
    seed: int = 0

    def __post_init__(self) -> None:
        if self.base_width <= 0 or self.base_width % self.groups:
            raise ConfigError(
                f"ImageBCConfig.base_width={self.base_width} must be a positive multiple of "
                f"groups={self.groups}; use 64"
            )
        if self.text_width <= 0 or self.head_width <= 0:
            raise ConfigError("ImageBCConfig.text_width and head_width must be positive; use 128")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return asdict(self)


class BasicBlock(nn.Module):
    """ResNet's two 3x3 convolutions with a residual, GroupNorm, then FiLM."""

    def __init__(self, inputs: int, outputs: int, stride: int, groups: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(inputs, outputs, 3, stride, 1, bias=False)
        self.norm1 = nn.GroupNorm(groups, outputs)
        self.conv2 = nn.Conv2d(outputs, outputs, 3, 1, 1, bias=False)
        self.norm2 = nn.GroupNorm(groups, outputs)
        self.shortcut: nn.Module = nn.Identity()
        if stride != 1 or inputs != outputs:
            self.shortcut = nn.Sequential(
                nn.Conv2d(inputs, outputs, 1, stride, bias=False), nn.GroupNorm(groups, outputs)
            )

    def forward(self, x: torch.Tensor, gamma: torch.Tensor, beta: torch.Tensor) -> torch.Tensor:
        """Block output, FiLM-ed by (1 + gamma) * x + beta (B x C each)."""
        out = torch.relu(self.norm1(self.conv1(x)))
        out = torch.relu(self.norm2(self.conv2(out)) + self.shortcut(x))
        return out * (1.0 + gamma[:, :, None, None]) + beta[:, :, None, None]


class ImageBC(nn.Module):
    """ResNet-18 + FiLM policy for a plan's inputs and output action."""

    def __init__(self, plan: Plan, config: ImageBCConfig | None = None) -> None:
        super().__init__()
        self.plan = plan
        self.config = config or ImageBCConfig()
        c = self.config
        images = [i for i in plan.inputs if i.type.kind == "image"]
        texts = [i for i in plan.inputs if i.type.kind == "text"]
        if len(images) != 1:
            raise ConfigError(
                f"Image-BC needs exactly one image input; `{plan.hierarchy}` has {len(images)}"
            )
        self.image_name = images[0].name
        self.text_names = [t.name for t in texts]
        self.vector_names = [i.name for i in plan.inputs if i.type.kind == "vector"]
        self.text = nn.ModuleDict()
        text_config = ModelConfig(width=c.text_width, heads=1, text_encoder=c.text_encoder)
        for item in texts:
            encoder = build_encoder(item, text_config)
            self.text[item.name] = encoder
        widths = [c.base_width * 2**i for i in range(4)]
        self.stem = nn.Sequential(
            nn.Conv2d(3, widths[0], 7, 2, 3, bias=False),
            nn.GroupNorm(c.groups, widths[0]),
            nn.ReLU(),
            nn.MaxPool2d(3, 2, 1),
        )
        blocks = []
        previous = widths[0]
        for stage, width in enumerate(widths):
            for index in range(2):
                stride = 2 if stage > 0 and index == 0 else 1
                blocks.append(BasicBlock(previous, width, stride, c.groups))
                previous = width
        self.blocks = nn.ModuleList(blocks)
        language = c.text_width * max(1, len(texts))
        self.film = nn.ModuleList(
            [nn.Linear(language, 2 * block.conv2.out_channels) for block in blocks]
        )
        for layer in self.film:  # start as the identity
            assert isinstance(layer, nn.Linear)
            nn.init.zeros_(layer.weight)
            nn.init.zeros_(layer.bias)
        vector_width = sum(plan.input(n).type.size for n in self.vector_names)  # type: ignore
        self.vector = (
            nn.Sequential(nn.Linear(vector_width, c.head_width), nn.ReLU())
            if vector_width
            else None
        )
        head = plan.head(plan.output)
        assert head is not None
        features = widths[-1] + (c.head_width if vector_width else 0)
        self.head = nn.Sequential(
            nn.Linear(features, c.head_width), nn.ReLU(), nn.Linear(c.head_width, head.dim)
        )

    def language(self, inputs: dict[str, Any], batch: int, device: torch.device) -> torch.Tensor:
        """The mean-pooled instruction tokens of every text input, side by side."""
        pooled = []
        for name in self.text_names:
            encoder: TextEncoder = self.text[name]  # type: ignore[assignment]
            tokens, valid = encoder.encode(inputs[name])
            weight = valid.to(tokens.dtype).unsqueeze(-1)
            pooled.append((tokens * weight).sum(1) / weight.sum(1).clamp_min(1.0))
        if not pooled:
            return torch.zeros(batch, self.config.text_width, device=device)
        return torch.cat(pooled, dim=-1)

    def forward(
        self, inputs: dict[str, Any], need_attention: bool = False, **_: Any
    ) -> ModelOutput:
        """The action for a batch; `need_attention` is accepted and ignored (no attention)."""
        device = next(self.head.parameters()).device
        images = inputs[self.image_name].to(device)
        images = images.float() / 255.0 if images.dtype == torch.uint8 else images.float()
        batch = images.shape[0]
        language = self.language(inputs, batch, device)
        x = self.stem(images * 2.0 - 1.0)
        for block, film in zip(self.blocks, self.film, strict=True):
            gamma, beta = film(language).chunk(2, dim=-1)
            x = block(x, gamma, beta)
        features = x.mean(dim=(2, 3))
        if self.vector is not None:
            vectors = torch.cat([inputs[n].to(device).float() for n in self.vector_names], -1)
            features = torch.cat([features, self.vector(vectors)], dim=-1)
        action = self.head(features)
        valid = torch.ones(batch, 1, dtype=torch.bool, device=device)
        return ModelOutput({self.plan.output: action}, features.unsqueeze(1), {}, valid, {})


def build_image_bc(plan: Plan, config: ImageBCConfig | None = None) -> ImageBC:
    """An Image-BC model initialised from `config.seed`."""
    config = config or ImageBCConfig()
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(config.seed)
        return ImageBC(plan, config)


# --- checkpoints -------------------------------------------------------------------


class BaselineCheckpointError(ValueError):
    """An Image-BC checkpoint cannot be used: one line with a fix."""


def _digest(tensors: dict[str, torch.Tensor]) -> str:
    digest = hashlib.sha256()
    for name in sorted(tensors):
        tensor = tensors[name].detach().cpu().contiguous()
        digest.update(f"{name}\0{tensor.dtype}\0{tuple(tensor.shape)}\0".encode())
        digest.update(tensor.reshape(-1).view(torch.uint8).numpy().tobytes())
    return digest.hexdigest()


def save_baseline(path: str | os.PathLike[str], model: ImageBC, **meta: Any) -> None:
    """Write the model and its metadata (JSON-able `meta`) atomically."""
    from safetensors.torch import save

    from automa_dsl.files import atomic_write_bytes

    tensors = {k: v.detach().cpu().contiguous().clone() for k, v in model.state_dict().items()}
    record = {
        "format": BASELINE_FORMAT,
        "kind": "image-bc",
        "plan": model.plan.to_dict(),
        "baseline": model.config.to_dict(),
        "weights_sha256": _digest(tensors),
        **meta,
    }
    atomic_write_bytes(path, save(tensors, metadata={BASELINE_KEY: json.dumps(record)}))


def is_baseline_file(path: str | os.PathLike[str]) -> bool:
    """Whether `path` is a safetensors file with baseline metadata (False when unreadable)."""
    header = _header(path)
    return header is not None and BASELINE_KEY in (header.get("__metadata__") or {})


def _header(path: str | os.PathLike[str]) -> dict[str, Any] | None:
    import struct

    try:
        with open(path, "rb") as handle:
            head = handle.read(8)
            if len(head) < 8:
                return None
            (size,) = struct.unpack("<Q", head)
            if size > 256 * 1024 * 1024:
                return None
            data = handle.read(size)
        value = json.loads(data)
        return value if isinstance(value, dict) else None
    except (OSError, ValueError, UnicodeDecodeError):
        return None


def load_baseline(path: str | os.PathLike[str]) -> tuple[ImageBC, dict[str, Any]]:
    """The trained Image-BC model and its metadata; BaselineCheckpointError on any damage."""
    from safetensors.torch import load

    name = os.fspath(path)
    try:
        with open(name, "rb") as handle:
            data = handle.read()
    except OSError as error:
        raise BaselineCheckpointError(f"cannot read `{name}`: {error.strerror}") from None
    header = _header(name)
    if header is None or BASELINE_KEY not in (header.get("__metadata__") or {}):
        raise BaselineCheckpointError(f"`{name}` is not an Image-BC checkpoint")
    try:
        meta = json.loads(header["__metadata__"][BASELINE_KEY])
        tensors = load(data)
    except Exception as error:  # noqa: BLE001 - safetensors raises several kinds
        raise BaselineCheckpointError(
            f"`{name}` is truncated or corrupt ({str(error).splitlines()[0][:80]}); "
            "use another checkpoint or train again"
        ) from None
    if meta.get("format") != BASELINE_FORMAT or _digest(tensors) != meta.get("weights_sha256"):
        raise BaselineCheckpointError(
            f"`{name}`: its weights do not match their checksum; use another checkpoint"
        )
    plan = Plan.model_validate(meta["plan"])
    model = ImageBC(plan, ImageBCConfig(**meta["baseline"]))
    try:
        model.load_state_dict(tensors, strict=True)
    except RuntimeError:
        raise BaselineCheckpointError(
            f"`{name}` was written by another Image-BC model; train it again"
        ) from None
    return model, meta
