"""One encoder per input type: observations -> `width`-wide tokens (keys and values only)."""

from __future__ import annotations

import math

import torch
from torch import nn

from automa_dsl.model import ImageType, TextType, VectorType
from compiler.config import ModelConfig
from compiler.plan import InputPlan
from compiler.text import MINILM_WIDTH, Tokenized, WordTokenizer, minilm_available, minilm_features


class InputEncoder(nn.Module):
    """Base: turns one input's batch into (tokens B x count x width, valid B x count)."""

    count: int

    def __init__(self, width: int) -> None:
        super().__init__()
        # Tells apart inputs of the same type (two cameras, say).
        self.identity = nn.Parameter(torch.zeros(width))

    def encode(self, value: object) -> tuple[torch.Tensor, torch.Tensor]:
        """Tokens and their validity; every token of a non-text input is valid."""
        raise NotImplementedError


class TextEncoder(InputEncoder):
    """Base for instruction encoders: also gives each token's character span."""

    def tokenize(self, texts: list[str]) -> list[Tokenized]:
        """Tokens of each instruction, with character spans for label alignment."""
        raise NotImplementedError


class LearnedTextEncoder(TextEncoder):
    """Hashed word embeddings plus learned positions: the fallback without MiniLM."""

    def __init__(self, text: TextType, config: ModelConfig) -> None:
        super().__init__(config.width)
        self.count = text.tokens
        self.tokenizer = WordTokenizer(text.tokens, config.text_buckets)
        self.embedding = nn.Embedding(config.text_buckets, config.width)
        self.position = nn.Parameter(torch.randn(text.tokens, config.width) * 0.02)

    def tokenize(self, texts: list[str]) -> list[Tokenized]:
        """Tokens of each instruction."""
        return [self.tokenizer(text) for text in texts]

    def encode(self, value: object) -> tuple[torch.Tensor, torch.Tensor]:
        """Embed a list of instructions."""
        tokenized = self.tokenize(_texts(value))
        device = self.position.device
        ids = torch.tensor([t.ids for t in tokenized], dtype=torch.long, device=device)
        valid = torch.tensor([t.valid for t in tokenized], dtype=torch.bool, device=device)
        return self.embedding(ids) + self.position + self.identity, valid


class MiniLMTextEncoder(TextEncoder):
    """Frozen all-MiniLM-L6-v2 token states, projected to the model's width.

    The language model itself is not a parameter of the policy: it is frozen,
    shared by every model in the process and left out of checkpoints.
    """

    def __init__(self, text: TextType, config: ModelConfig) -> None:
        super().__init__(config.width)
        self.count = text.tokens
        self.features = minilm_features(text.tokens)
        self.projection = nn.Linear(MINILM_WIDTH, config.width)

    def tokenize(self, texts: list[str]) -> list[Tokenized]:
        """Tokens of each instruction, from the MiniLM tokenizer."""
        return self.features.tokenize(texts)

    def encode(self, value: object) -> tuple[torch.Tensor, torch.Tensor]:
        """Project cached MiniLM states of a list of instructions."""
        states, valid = self.features(_texts(value))
        device = self.projection.weight.device
        return self.projection(states.to(device)) + self.identity, valid.to(device)


class ImageEncoder(InputEncoder):
    """A strided conv stem, one token per patch, with fixed 2-D sin-cos positions."""

    def __init__(self, image: ImageType, config: ModelConfig) -> None:
        super().__init__(config.width)
        rows, columns = image.grid
        self.count = rows * columns
        self.size = (image.height, image.width)
        stem = patch_stem if config.image_stem == "patch" else conv_stem
        self.stem, self.patch = stem(image.patch, config.image_channels, config.width)
        # Fixed positions interpolate to layouts the training set never showed.
        self.register_buffer("position", sincos_2d(rows, columns, config.width), persistent=False)

    def encode(self, value: object) -> tuple[torch.Tensor, torch.Tensor]:
        """Images B x 3 x H x W (uint8, or floats in [0, 1]) -> patch tokens."""
        if not isinstance(value, torch.Tensor):
            raise TypeError(f"an image input takes a tensor B x 3 x H x W, got {type(value)}")
        weight = self.patch.weight
        images = value.to(weight.device)
        images = (
            images.to(weight.dtype) / 255.0
            if images.dtype == torch.uint8
            else images.to(weight.dtype)
        )
        if images.dim() != 4 or images.shape[1] != 3 or tuple(images.shape[2:]) != self.size:
            raise ValueError(
                f"expected images B x 3 x {self.size[0]} x {self.size[1]}, "
                f"got {tuple(images.shape)}; resize them to the hierarchy's image size"
            )
        patches = self.patch(self.stem(images * 2.0 - 1.0))  # B x width x rows x columns
        tokens = patches.flatten(2).transpose(1, 2) + self.position + self.identity
        return tokens, torch.ones(tokens.shape[:2], dtype=torch.bool, device=tokens.device)


class VectorEncoder(InputEncoder):
    """An MLP from N reals to one token."""

    def __init__(self, vector: VectorType, config: ModelConfig) -> None:
        super().__init__(config.width)
        self.count = 1
        self.size = vector.size
        self.mlp = nn.Sequential(
            nn.Linear(vector.size, config.width), nn.GELU(), nn.Linear(config.width, config.width)
        )

    def encode(self, value: object) -> tuple[torch.Tensor, torch.Tensor]:
        """Vectors B x N -> one token each."""
        if not isinstance(value, torch.Tensor) or value.dim() != 2 or value.shape[1] != self.size:
            shape = tuple(value.shape) if isinstance(value, torch.Tensor) else type(value)
            raise ValueError(f"expected a float tensor B x {self.size}, got {shape}")
        tokens = self.mlp(value.to(self.identity.device, self.identity.dtype)).unsqueeze(1)
        return tokens + self.identity, torch.ones(
            tokens.shape[:2], dtype=torch.bool, device=tokens.device
        )


def build_encoder(item: InputPlan, config: ModelConfig) -> InputEncoder:
    """The encoder for an input, chosen by its type."""
    input_type = item.type
    if isinstance(input_type, TextType):
        use_minilm = config.text_encoder == "minilm" or (
            config.text_encoder == "auto" and minilm_available()
        )
        if use_minilm:
            return MiniLMTextEncoder(input_type, config)
        return LearnedTextEncoder(input_type, config)
    if isinstance(input_type, ImageType):
        return ImageEncoder(input_type, config)
    return VectorEncoder(input_type, config)


def patch_stem(patch: int, channels: int, width: int) -> tuple[nn.Module, nn.Conv2d]:
    """Two strided stages: cheap at full resolution, and the second still sees where inside
    its patch an object lies."""
    second = next(d for d in range(2, patch + 1) if patch % d == 0) if patch > 1 else 1
    first = patch // second
    stem = nn.Sequential(nn.Conv2d(3, channels, first, stride=first), nn.GELU())
    return stem, nn.Conv2d(channels, width, second, stride=second)


def conv_stem(patch: int, channels: int, width: int) -> tuple[nn.Module, nn.Conv2d]:
    """A linear map of patch/4-px cells, then two 3x3 stride-2 convs (channels doubling, up to
    `width`) and a 1x1 projection: each token reads its cells' neighbours across the patch
    border, at a quarter of the cost of 3x3 convs from full resolution."""
    halvings = 0
    while halvings < 2 and patch % (2 ** (halvings + 1)) == 0:
        halvings += 1
    first = patch // 2**halvings
    layers: list[nn.Module] = []
    incoming = 3
    if first > 1:
        layers += [nn.Conv2d(3, channels, first, stride=first), nn.GELU()]
        incoming = channels
    outgoing = channels
    for _ in range(halvings):
        layers += [nn.Conv2d(incoming, outgoing, 3, stride=2, padding=1), nn.GELU()]
        incoming, outgoing = outgoing, min(2 * outgoing, max(width, channels))
    if not layers:  # patch 1: one 3x3 stage keeps the stem more than a per-pixel map
        layers += [nn.Conv2d(3, channels, 3, padding=1), nn.GELU()]
        incoming = channels
    return nn.Sequential(*layers), nn.Conv2d(incoming, width, 1)


def sincos_2d(rows: int, columns: int, width: int) -> torch.Tensor:
    """Fixed 2-D positions (rows x columns, width): half the channels per axis."""
    quarter = max(1, width // 4)
    frequencies = torch.exp(-math.log(10000.0) * torch.arange(quarter) / quarter)
    y = torch.arange(rows, dtype=torch.float32)[:, None] * frequencies
    x = torch.arange(columns, dtype=torch.float32)[:, None] * frequencies
    y_part = torch.cat([y.sin(), y.cos()], dim=1)[:, None, :].expand(rows, columns, -1)
    x_part = torch.cat([x.sin(), x.cos()], dim=1)[None, :, :].expand(rows, columns, -1)
    table = torch.cat([y_part, x_part], dim=2).reshape(rows * columns, -1)
    if table.shape[1] < width:
        table = torch.cat([table, torch.zeros(rows * columns, width - table.shape[1])], dim=1)
    return table[:, :width].contiguous()


def _texts(value: object) -> list[str]:
    if isinstance(value, str) or not all(isinstance(text, str) for text in value):  # type: ignore[attr-defined]
        raise TypeError("a text input takes a list of instruction strings")
    return list(value)  # type: ignore[call-overload]
