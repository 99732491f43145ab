"""Design transcripts: every message and answer of one design, as JSON; and replaying them."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from typing import Any

from automa_dsl.design.backends import Answer
from automa_dsl.design.errors import BackendError, DesignError
from automa_dsl.design.prompt import DesignRequest, Message
from automa_dsl.files import atomic_write_text

FORMAT = "automa-design-transcript"
VERSION = 1
MAX_TRANSCRIPT_BYTES = 16 << 20


@dataclass
class RecordedRound:
    """One answer and what the checker said about it."""

    answer: str
    finish_reason: str | None = None
    ok: bool = False
    problems: str | None = None


@dataclass
class Transcript:
    """What was asked and answered in one design, enough to replay or audit it."""

    instruction: str
    example: str | None = None
    backend: str | None = None
    model: str | None = None
    structured: bool = False
    messages: list[Message] = field(default_factory=list)
    rounds: list[RecordedRound] = field(default_factory=list)
    result: dict[str, Any] | None = None

    def to_json(self) -> str:
        """The transcript as indented JSON."""
        data = {
            "format": FORMAT,
            "version": VERSION,
            "instruction": self.instruction,
            "example": self.example,
            "backend": self.backend,
            "model": self.model,
            "structured": self.structured,
            "messages": self.messages,
            "rounds": [
                {
                    "answer": r.answer,
                    "finish_reason": r.finish_reason,
                    "ok": r.ok,
                    "problems": r.problems,
                }
                for r in self.rounds
            ],
            "result": self.result,
        }
        return json.dumps(data, indent=2, ensure_ascii=False) + "\n"

    def write(self, path: str | os.PathLike[str]) -> None:
        """Write atomically, so an interrupted design never leaves half a transcript."""
        atomic_write_text(path, self.to_json())


def _fail(path: str, what: str) -> DesignError:
    return DesignError(
        f"`{path}` is not a design transcript: {what}; record one with `automa design --record`"
    )


def read_transcript(path: str | os.PathLike[str]) -> Transcript:
    """Read a transcript file; raise DesignError naming the file and what is wrong."""
    name = os.fspath(path)
    try:
        with open(name, "rb") as handle:
            raw = handle.read(MAX_TRANSCRIPT_BYTES + 1)
    except OSError as error:
        raise DesignError(f"cannot read transcript `{name}`: {error.strerror or error}") from None
    if len(raw) > MAX_TRANSCRIPT_BYTES:
        raise _fail(name, f"it is over {MAX_TRANSCRIPT_BYTES:,} bytes")
    try:
        data = json.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise _fail(name, "it is not UTF-8") from None
    except ValueError as error:
        raise _fail(name, f"not JSON ({error})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise _fail(name, f'it lacks `"format": "{FORMAT}"`')
    if data.get("version", VERSION) != VERSION:
        raise _fail(name, f"version {data.get('version')} is not {VERSION}")
    instruction = data.get("instruction")
    rounds = data.get("rounds")
    if not isinstance(instruction, str):
        raise _fail(name, "`instruction` is missing")
    if not isinstance(rounds, list) or not all(
        isinstance(r, dict) and isinstance(r.get("answer"), str) for r in rounds
    ):
        raise _fail(name, "`rounds` must be a list of objects with an `answer` string")
    return Transcript(
        instruction=instruction,
        example=data.get("example") if isinstance(data.get("example"), str) else None,
        backend=data.get("backend") if isinstance(data.get("backend"), str) else None,
        model=data.get("model") if isinstance(data.get("model"), str) else None,
        structured=bool(data.get("structured", False)),
        messages=list(data["messages"]) if isinstance(data.get("messages"), list) else [],
        rounds=[
            RecordedRound(
                r["answer"],
                r.get("finish_reason") if isinstance(r.get("finish_reason"), str) else None,
                bool(r.get("ok", False)),
                r.get("problems") if isinstance(r.get("problems"), str) else None,
            )
            for r in rounds
        ],
        result=data.get("result") if isinstance(data.get("result"), dict) else None,
    )


def without_images(messages: list[Message], request: DesignRequest) -> list[Message]:
    """The conversation with each image part replaced by its description and digest."""
    frames = list(request.frames.frames) if request.frames is not None else []
    stripped: list[Message] = []
    for message in messages:
        content = message.get("content")
        if not isinstance(content, list):
            stripped.append(dict(message))
            continue
        parts: list[dict[str, Any]] = []
        images = 0
        for part in content:
            if part.get("type") == "image_url":
                frame = frames[images] if images < len(frames) else None
                parts.append(
                    {
                        "type": "image",
                        "description": frame.describe() if frame else "image",
                        "sha256": frame.sha256 if frame else None,
                    }
                )
                images += 1
            else:
                parts.append(dict(part))
        stripped.append({**message, "content": parts})
    return stripped


def _same(a: str, b: str) -> bool:
    return " ".join(a.split()).lower() == " ".join(b.split()).lower()


class ReplayBackend:
    """Answers with a transcript's recorded answers, in order."""

    name = "replay"

    def __init__(
        self, transcript: Transcript, instruction: str, source: str = "transcript"
    ) -> None:
        if not _same(transcript.instruction, instruction):
            raise DesignError(
                f'`{source}` was recorded for "{transcript.instruction}", not "{instruction}"; '
                "pass the recorded instruction"
            )
        self.transcript = transcript
        self.source = source
        self.model = transcript.model
        self.answered = 0

    def complete(self, messages: list[Message]) -> Answer:
        """The next recorded answer; BackendError when the recording has no more."""
        rounds = self.transcript.rounds
        if self.answered >= len(rounds):
            raise BackendError(
                f"`{self.source}` holds {len(rounds)} answer{'s' * (len(rounds) != 1)} and "
                f"round {self.answered + 1} needs another; replay with --rounds {len(rounds)}"
            )
        recorded = rounds[self.answered]
        self.answered += 1
        return Answer(recorded.answer, recorded.finish_reason)
