"""Typed configs for the model, the losses and training; each validates itself on creation."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any, Literal

TextEncoderKind = Literal["auto", "minilm", "learned"]
TEXT_ENCODERS: tuple[str, ...] = ("auto", "minilm", "learned")
ImageStemKind = Literal["patch", "conv"]
IMAGE_STEMS: tuple[str, ...] = ("patch", "conv")


class ConfigError(ValueError):
    """A config value is out of range: the message names the field and a value that works."""


def _require(condition: bool, message: str) -> None:
    if not condition:
        raise ConfigError(message)


@dataclass(frozen=True)
class ModelConfig:
    """Width, heads and encoders of the generic model."""

    width: int = 128
    heads: int = 4
    ffn_width: int | None = None  # default: 4 x width
    dropout: float = 0.0
    text_encoder: TextEncoderKind = "auto"  # auto: MiniLM when installed, else learned
    text_buckets: int = 4096  # hashed word vocabulary of the learned text encoder
    image_channels: int = 32  # channels of the conv stem's first stage
    # patch: two strided convs (patch/2 px, then 2); conv: patch/4-px cells, then two 3x3
    # stride-2 convs that see an object's outline across patch borders (how it lies).
    image_stem: ImageStemKind = "patch"
    seed: int | None = 0  # initialisation seed; None draws from the global generator

    def __post_init__(self) -> None:
        _require(self.width > 0, f"ModelConfig.width must be positive, got {self.width}")
        _require(self.heads > 0, f"ModelConfig.heads must be positive, got {self.heads}")
        _require(
            self.width % self.heads == 0,
            f"ModelConfig.width={self.width} is not a multiple of heads={self.heads}; "
            f"use width={self.heads * max(1, round(self.width / self.heads))}",
        )
        _require(
            self.ffn_width is None or self.ffn_width > 0,
            f"ModelConfig.ffn_width must be positive or None (4 x width), got {self.ffn_width}",
        )
        _require(
            0.0 <= self.dropout < 1.0,
            f"ModelConfig.dropout must be in [0, 1), got {self.dropout}",
        )
        _require(
            self.text_encoder in TEXT_ENCODERS,
            f"ModelConfig.text_encoder={self.text_encoder!r} is unknown; "
            f"use one of {', '.join(TEXT_ENCODERS)}",
        )
        _require(
            self.text_buckets >= 2,
            f"ModelConfig.text_buckets must be at least 2, got {self.text_buckets}",
        )
        _require(
            self.image_channels > 0,
            f"ModelConfig.image_channels must be positive, got {self.image_channels}",
        )
        _require(
            self.image_stem in IMAGE_STEMS,
            f"ModelConfig.image_stem={self.image_stem!r} is unknown; "
            f"use one of {', '.join(IMAGE_STEMS)}",
        )

    @property
    def hidden(self) -> int:
        """Width of the feed-forward layer."""
        return self.ffn_width or 4 * self.width

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict."""
        return asdict(self)


def _is_number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _shown(value: object) -> object:
    """A value as the config file wrote it (tuples as lists)."""
    return list(value) if isinstance(value, tuple) else value


@dataclass(frozen=True)
class CurriculumStage:
    """Until step `until` (exclusive), train only the loss terms switched on here."""

    until: int
    hierarchy: bool = True
    subtask: bool = True
    action: bool = True

    def __post_init__(self) -> None:
        _require(self.until > 0, f"CurriculumStage.until must be positive, got {self.until}")
        _require(
            self.hierarchy or self.subtask or self.action,
            f"CurriculumStage(until={self.until}) trains nothing; switch on at least one term",
        )


@dataclass(frozen=True)
class LossConfig:
    """Weights of L_h (Eq. 1), L_sub (Eq. 2) and the action loss, and an optional curriculum."""

    hierarchy_weight: float = 1.0
    subtask_weight: float = 1.0
    action_weight: float = 1.0
    curriculum: tuple[CurriculumStage, ...] = ()
    # Within the action loss: one weight per action dimension (empty: all 1), and how much
    # more an element counts per unit of its label's size, 1 + k * |label|, with one k for
    # every dimension or one per dimension. Labels are z-scored, so a large |label| is a rare
    # action for its dimension (Sort's opening turn is ~4% of the rz labels); averaged
    # uniformly, such steps weigh next to nothing.
    action_dim_weights: tuple[float, ...] = ()
    action_magnitude_weight: float | tuple[float, ...] = 0.0

    def __post_init__(self) -> None:
        for name in ("hierarchy_weight", "subtask_weight", "action_weight"):
            value = getattr(self, name)
            _require(value >= 0.0, f"LossConfig.{name} must be >= 0, got {value}")
        object.__setattr__(self, "action_dim_weights", tuple(self.action_dim_weights))
        if isinstance(self.action_magnitude_weight, (list, tuple)):
            object.__setattr__(self, "action_magnitude_weight", tuple(self.action_magnitude_weight))
        for name, values in (
            ("action_dim_weights", self.action_dim_weights),
            ("action_magnitude_weight", self.magnitude_weights),
        ):
            _require(
                all(_is_number(value) for value in values),
                f"LossConfig.{name} must be numbers, got {_shown(getattr(self, name))}",
            )
        _require(
            all(weight >= 0.0 for weight in self.action_dim_weights)
            and (not self.action_dim_weights or sum(self.action_dim_weights) > 0),
            "LossConfig.action_dim_weights must be >= 0 and not all 0, "
            f"got {list(self.action_dim_weights)}",
        )
        _require(
            all(k >= 0.0 for k in self.magnitude_weights) and bool(self.magnitude_weights),
            "LossConfig.action_magnitude_weight must be >= 0 (one number, or one per action "
            f"dimension), got {_shown(self.action_magnitude_weight)}",
        )
        _require(
            self.hierarchy_weight + self.subtask_weight + self.action_weight > 0,
            "LossConfig: every weight is 0, so nothing is trained; set action_weight=1.0",
        )
        stages = [stage.until for stage in self.curriculum]
        _require(
            stages == sorted(set(stages)),
            f"LossConfig.curriculum stages must end at increasing steps, got {stages}",
        )

    @classmethod
    def staged(cls, attention_steps: int, subtask_steps: int, **weights: Any) -> LossConfig:
        """Attention losses first, then sub-task heads as well, then the action as well."""
        curriculum = (
            CurriculumStage(attention_steps, hierarchy=True, subtask=False, action=False),
            CurriculumStage(attention_steps + subtask_steps, hierarchy=True, action=False),
        )
        return cls(curriculum=curriculum, **weights)

    def weights_at(self, step: int) -> tuple[float, float, float]:
        """(hierarchy, subtask, action) weights at a training step."""
        for stage in self.curriculum:
            if step < stage.until:
                return (
                    self.hierarchy_weight * stage.hierarchy,
                    self.subtask_weight * stage.subtask,
                    self.action_weight * stage.action,
                )
        return (self.hierarchy_weight, self.subtask_weight, self.action_weight)

    @property
    def magnitude_weights(self) -> tuple[float, ...]:
        """The k of 1 + k * |label|: one for every dimension, or one per dimension."""
        value = self.action_magnitude_weight
        return value if isinstance(value, tuple) else (value,)

    @property
    def magnitude_per_dim(self) -> bool:
        """Whether `action_magnitude_weight` gives one k per action dimension."""
        return isinstance(self.action_magnitude_weight, tuple)

    @property
    def weighs_action_elements(self) -> bool:
        """Whether the action loss weighs its elements unevenly."""
        return bool(self.action_dim_weights) or any(k > 0 for k in self.magnitude_weights)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict; the element weights only when used, so older digests hold."""
        data = asdict(self)
        if not self.action_dim_weights:
            del data["action_dim_weights"]
        if self.action_magnitude_weight == 0.0:
            del data["action_magnitude_weight"]
        return data


@dataclass(frozen=True)
class TrainConfig:
    """The optimiser and the step budget."""

    steps: int = 1000
    batch_size: int = 64
    learning_rate: float = 3e-4
    weight_decay: float = 0.01
    warmup_steps: int = 0
    grad_clip: float | None = 1.0
    seed: int = 0
    threads: int | None = None  # torch intra-op threads; None leaves the default
    loss: LossConfig = field(default_factory=LossConfig)

    def __post_init__(self) -> None:
        _require(self.steps >= 0, f"TrainConfig.steps must be >= 0, got {self.steps}")
        _require(
            self.batch_size > 0, f"TrainConfig.batch_size must be positive, got {self.batch_size}"
        )
        _require(
            0.0 < self.learning_rate < 1.0,
            f"TrainConfig.learning_rate must be in (0, 1), got {self.learning_rate}; try 3e-4",
        )
        _require(
            self.weight_decay >= 0.0,
            f"TrainConfig.weight_decay must be >= 0, got {self.weight_decay}",
        )
        _require(
            self.warmup_steps >= 0,
            f"TrainConfig.warmup_steps must be >= 0, got {self.warmup_steps}",
        )
        _require(
            self.grad_clip is None or self.grad_clip > 0,
            f"TrainConfig.grad_clip must be positive or None, got {self.grad_clip}",
        )
        _require(
            self.threads is None or self.threads > 0,
            f"TrainConfig.threads must be positive or None, got {self.threads}",
        )

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict."""
        return {**asdict(self), "loss": self.loss.to_dict()}
