"""Pull one hierarchy out of a model's answer, as data: find it, never run it.

An answer may wrap the file in prose, fence it in a code block, think aloud
first, or send JSON instead of `.hier`. Each case is either handled or turned
into a plain problem statement that goes back to the model.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from typing import Literal

from automa_dsl.design.errors import AnswerTooLarge

Form = Literal["hier", "json"]

_FENCE = re.compile(
    r"^(?P<fence>`{3,}|~{3,})[ \t]*(?P<lang>[\w+.-]*)[^\n]*\n(?P<body>.*?)^(?P=fence)[ \t]*$",
    re.MULTILINE | re.DOTALL,
)
_THINKING = re.compile(r"<think(?:ing)?>.*?</think(?:ing)?>", re.DOTALL | re.IGNORECASE)
_HIERARCHY_START = re.compile(r"^[ \t]*hierarchy[ \t]+[A-Za-z_]\w*[ \t]*\{", re.MULTILINE)
_HIER_LANGS = frozenset({"", "hier", "automa", "text", "txt", "plain", "plaintext"})
_JSON_LANGS = frozenset({"json", "jsonc", "json5"})


class AnswerProblem(Exception):
    """An answer that holds no single readable hierarchy; the message goes back to the model."""


@dataclass(frozen=True)
class Extracted:
    """The hierarchy text found in an answer, its form, and what was set aside to find it."""

    text: str
    form: Form
    notes: tuple[str, ...] = field(default=())


def as_text(content: str | bytes, cap: int) -> str:
    """The answer as UTF-8 text within `cap` bytes; raise AnswerProblem or AnswerTooLarge."""
    if isinstance(content, bytes):
        if len(content) > cap:
            raise AnswerTooLarge(len(content), cap)
        try:
            return content.decode("utf-8")
        except UnicodeDecodeError as error:
            raise AnswerProblem(
                f"the answer is not valid UTF-8 (byte 0x{content[error.start]:02x} at offset "
                f"{error.start}); answer in UTF-8 text"
            ) from None
    try:
        size = len(content.encode("utf-8"))
    except UnicodeEncodeError as error:
        raise AnswerProblem(
            f"the answer is not valid UTF-8 text (an undecodable character at position "
            f"{error.start}); answer in UTF-8 text"
        ) from None
    if size > cap:
        raise AnswerTooLarge(size, cap)
    return content


def _balanced_end(text: str, start: int) -> int | None:
    """Index just past the `}` closing the block opened after `start`, skipping strings/comments."""
    depth = 0
    index = start
    in_string = False
    while index < len(text):
        char = text[index]
        if in_string:
            if char == "\\":
                index += 1
            elif char == '"' or char == "\n":
                in_string = False
        elif char == "#":
            newline = text.find("\n", index)
            index = len(text) if newline < 0 else newline
            continue
        elif char == '"':
            in_string = True
        elif char == "{":
            depth += 1
        elif char == "}":
            depth -= 1
            if depth == 0:
                return index + 1
        index += 1
    return None


def _leading_comments_start(text: str, start: int) -> int:
    """Move `start` back over the comment lines right above it (they belong to the file)."""
    lines_before = text[:start].split("\n")
    # The last element is the (empty or indented) start of the hierarchy's own line.
    keep = len(lines_before) - 1
    while keep > 0 and lines_before[keep - 1].strip().startswith("#"):
        keep -= 1
    return len("\n".join(lines_before[:keep])) + (1 if keep else 0)


def _bare_hierarchies(text: str) -> list[str]:
    found = []
    for match in _HIERARCHY_START.finditer(text):
        end = _balanced_end(text, match.start())
        if end is None:
            # Unclosed: hand the rest to the parser, whose error names what is missing.
            end = len(text)
        found.append(text[_leading_comments_start(text, match.start()) : end].strip("\n"))
    return found


def _looks_like_json(text: str) -> bool:
    stripped = text.strip()
    return stripped.startswith("{") and stripped.endswith("}") and '"' in stripped[:40]


def _one(candidates: list[str], what: str) -> str:
    distinct = list(dict.fromkeys(candidate.strip() for candidate in candidates))
    if len(distinct) > 1:
        raise AnswerProblem(
            f"the answer holds {len(distinct)} different {what}; answer with exactly one"
        )
    return distinct[0] + "\n"


def extract(content: str | bytes, cap: int) -> Extracted:
    """The one hierarchy in an answer, as `.hier` or JSON text; raise AnswerProblem if none."""
    text = as_text(content, cap)
    notes: list[str] = []
    without_thinking = _THINKING.sub("", text)
    if without_thinking != text:
        notes.append("the model's reasoning block was set aside")
        text = without_thinking
    if not text.strip():
        raise AnswerProblem("the answer is empty; answer with the hierarchy file")

    blocks = [(m.group("lang").lower(), m.group("body")) for m in _FENCE.finditer(text)]
    if blocks:
        outside = _FENCE.sub("", text).strip()
        hier = [
            body
            for lang, body in blocks
            if _HIERARCHY_START.search(body) and lang not in _JSON_LANGS
        ]
        if hier:
            if outside or len(blocks) > len(hier):
                notes.append("text around the code block was ignored")
            return Extracted(_one(hier, "hierarchies"), "hier", tuple(notes))
        json_blocks = [
            body for lang, body in blocks if lang in _JSON_LANGS or _looks_like_json(body)
        ]
        if json_blocks:
            if outside:
                notes.append("text around the code block was ignored")
            return Extracted(_one(json_blocks, "JSON objects"), "json", tuple(notes))
        if all(lang in _HIER_LANGS for lang, _ in blocks) and not _bare_hierarchies(outside):
            # A fenced block that is not a hierarchy at all; let the parser say why.
            return Extracted(
                _one([body for _, body in blocks], "code blocks"), "hier", tuple(notes)
            )

    if _looks_like_json(text):
        return Extracted(text.strip() + "\n", "json", tuple(notes))
    bare = _bare_hierarchies(text)
    if bare:
        rest = text
        for found in bare:
            rest = rest.replace(found, "", 1)
        if rest.strip():
            notes.append("text around the hierarchy was ignored")
        return Extracted(_one(bare, "hierarchies"), "hier", tuple(notes))
    start = text.lstrip()
    if start.startswith("{") or start.startswith("["):
        try:
            json.loads(start)
        except ValueError:
            pass
        else:
            raise AnswerProblem(
                "the answer is JSON but not a hierarchy object; answer with a `.hier` file"
            )
    raise AnswerProblem(
        "the answer holds no hierarchy (no `hierarchy NAME { ... }` block); answer with the "
        "complete file in one ```hier code block"
    )
