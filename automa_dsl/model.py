"""The typed hierarchy: what a `.hier` file means, independent of its layout.

These models describe structure only. Whether a hierarchy is *valid* (names
defined, no cycles, label kinds that fit) is the checker's job, so that an
invalid file can still be represented and reported in full.
"""

from __future__ import annotations

import hashlib
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

from automa_dsl.syntax import MAX_NUMBER

KEYWORDS = frozenset(
    "hierarchy version parent instruction input module output reuse from "
    "freeze finetune reinit".split()
)
IDENTIFIER_PATTERN = r"^[A-Za-z_][A-Za-z0-9_]*$"


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


# --- input types -----------------------------------------------------------


class TextType(_Model):
    """`text(tokens=N)`: the instruction as N tokens."""

    kind: Literal["text"] = "text"
    tokens: int = Field(ge=0, le=MAX_NUMBER)

    @property
    def token_count(self) -> int:
        """Tokens this input contributes."""
        return self.tokens


class ImageType(_Model):
    """`image(S, patch=P)` or `image(H, W, patch=P)`: an RGB image as patch tokens."""

    kind: Literal["image"] = "image"
    height: int = Field(ge=0, le=MAX_NUMBER)
    width: int = Field(ge=0, le=MAX_NUMBER)
    patch: int = Field(ge=0, le=MAX_NUMBER)

    @property
    def grid(self) -> tuple[int, int]:
        """Patches along (rows, columns)."""
        if self.patch == 0:
            return (0, 0)
        return (self.height // self.patch, self.width // self.patch)

    @property
    def token_count(self) -> int:
        """Tokens this input contributes."""
        rows, columns = self.grid
        return rows * columns


class VectorType(_Model):
    """`vector(N)`: N reals; one token as an input, an MSE head as a module."""

    kind: Literal["vector"] = "vector"
    size: int = Field(ge=0, le=MAX_NUMBER)

    @property
    def token_count(self) -> int:
        """Tokens this input contributes."""
        return 1


InputType = Annotated[TextType | ImageType | VectorType, Field(discriminator="kind")]


# --- module types ----------------------------------------------------------


class CategoryType(_Model):
    """`category(a, b, ...)`: logits over the listed classes."""

    kind: Literal["category"] = "category"
    classes: tuple[str, ...]


class Point2dType(_Model):
    """`point2d`: (u, v) in pixels of the image the module attends to."""

    kind: Literal["point2d"] = "point2d"


class ActionType(_Model):
    """`action(N)` or `action(N, horizon=H)`: the robot action, or a chunk of H steps."""

    kind: Literal["action"] = "action"
    size: int = Field(ge=0, le=MAX_NUMBER)
    horizon: int = Field(default=1, ge=0, le=MAX_NUMBER)


class LatentType(_Model):
    """`latent`: an attention-only module without a head."""

    kind: Literal["latent"] = "latent"


ModuleType = Annotated[
    CategoryType | Point2dType | VectorType | ActionType | LatentType,
    Field(discriminator="kind"),
]


# --- labels ----------------------------------------------------------------


class SlotLabel(_Model):
    """`slot(NAME)`: the value filling `{NAME}` in each demo's instruction."""

    kind: Literal["slot"] = "slot"
    slot: str


class AskLabel(_Model):
    """`ask("question")`: an LLM's answer at labelling time."""

    kind: Literal["ask"] = "ask"
    question: str


class DetectLabel(_Model):
    """`detect(MODULE)`: pixel location of the object MODULE's label names."""

    kind: Literal["detect"] = "detect"
    module: str


class FieldLabel(_Model):
    """`field(KEY)`: a recorded dataset field."""

    kind: Literal["field"] = "field"
    key: str


class ActionLabel(_Model):
    """`action`: the demonstrated action."""

    kind: Literal["action"] = "action"


Label = Annotated[
    SlotLabel | AskLabel | DetectLabel | FieldLabel | ActionLabel,
    Field(discriminator="kind"),
]


# --- items -----------------------------------------------------------------


class Source(_Model):
    """A name a module attends to, with an optional focus (`@label`)."""

    name: str
    focus: Literal["label"] | None = None


class Input(_Model):
    """An observation stream, turned into tokens."""

    name: str
    type: InputType
    doc: str | None = None


class Module(_Model):
    """A sub-task module: one query slot, its sources, its label and its head."""

    name: str
    type: ModuleType
    sources: tuple[Source, ...] = ()
    label: Label | None = None
    doc: str | None = None

    @property
    def source_names(self) -> tuple[str, ...]:
        """The names this module attends to, in order."""
        return tuple(source.name for source in self.sources)


ReuseMode = Literal["freeze", "finetune", "reinit"]


class ReuseRule(_Model):
    """`OLD -> NEW MODE`, `NAME MODE` (new is None) or `* MODE` (old is `*`)."""

    old: str
    new: str | None = None
    mode: ReuseMode

    @property
    def target(self) -> str:
        """The child's name this rule initialises."""
        return self.new if self.new is not None else self.old


class Reuse(_Model):
    """`reuse from PARENT { rules }`."""

    parent: str
    rules: tuple[ReuseRule, ...] = ()


class Hierarchy(_Model):
    """One task hierarchy `h`: inputs, modules, output and how it grows from a parent."""

    name: str
    version: int = Field(default=1, ge=0, le=MAX_NUMBER)
    parent: str | None = None
    instruction: str
    inputs: tuple[Input, ...] = ()
    modules: tuple[Module, ...] = ()
    output: str | None = None
    reuse: Reuse | None = None

    @property
    def names(self) -> list[str]:
        """Every defined name: inputs, then modules."""
        return [item.name for item in self.inputs] + [item.name for item in self.modules]

    def input(self, name: str) -> Input | None:
        """The input called `name`, if any."""
        return next((item for item in self.inputs if item.name == name), None)

    def module(self, name: str) -> Module | None:
        """The module called `name`, if any."""
        return next((item for item in self.modules if item.name == name), None)

    def canonical_text(self) -> str:
        """The canonical `.hier` text, without comments."""
        from automa_dsl.formatter import format_hierarchy

        return format_hierarchy(self)

    @property
    def hash(self) -> str:
        """sha256 of the canonical form without comments: formatting never changes it."""
        return hashlib.sha256(self.canonical_text().encode("utf-8")).hexdigest()
