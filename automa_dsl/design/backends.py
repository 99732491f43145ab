"""What every design backend offers: answer a conversation with one reply."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from automa_dsl.design.prompt import Message

BACKENDS = ("template", "openai", "replay")


@dataclass(frozen=True)
class Answer:
    """One reply. `content` is bytes when the backend could not decode it as text."""

    content: str | bytes
    finish_reason: str | None = None


class Backend(Protocol):
    """A source of answers: an LLM server, the offline template, or a recorded transcript."""

    @property
    def name(self) -> str:
        """The backend's name, as given to --backend."""
        ...

    @property
    def model(self) -> str | None:
        """The model that answers, when there is one."""
        ...

    def complete(self, messages: list[Message]) -> Answer:
        """Answer the conversation so far (the last message is the model's to answer)."""
        ...
