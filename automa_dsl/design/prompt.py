"""The few-shot prompt: instruction, language summary, label APIs, reference hierarchy, frames."""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

from automa_dsl.checker import ALLOWED_LABELS
from automa_dsl.design.frames import DemoFrames
from automa_dsl.jsonio import json_schema, to_json
from automa_dsl.model import Hierarchy

Message = dict[str, Any]

SYSTEM_PROMPT = (
    "You design task hierarchies for modular-attention robot policies. A policy is one "
    "transformer; each module of the hierarchy is one query slot that attends only to its "
    "sources and is supervised by its label. You answer with one complete hierarchy file and "
    "nothing else. Your answer is parsed and checked by a compiler, never run."
)

_TYPE_LINES = {
    "category": "`category(a, b, ...)`: a choice among the listed classes",
    "point2d": "`point2d`: a pixel location (u, v) in the image the module attends to",
    "vector": "`vector(N)`: N reals",
    "action": "`action(N)` or `action(N, horizon=H)`: the robot action (or H future steps)",
    "latent": "`latent`: attention only, no head",
}


def _allowed(kind: str) -> str:
    labels = ALLOWED_LABELS[kind]
    return ", ".join(f"`{label}`" for label in labels) if labels else "none"


def language_summary() -> str:
    """A compact description of the `.hier` language, enough to write a valid file."""
    types = "\n".join(
        f"  - {_TYPE_LINES[kind]}; labels: {_allowed(kind)}" for kind in ALLOWED_LABELS
    )
    return f"""\
The `.hier` language (one hierarchy per file):

```hier
# comment
hierarchy NAME {{
  instruction "pattern with {{slot}} names"   # required
  input NAME : text(tokens=N) | image(S, patch=P) | vector(N)
  module NAME : TYPE <- SOURCE, SOURCE ~ LABEL
    "optional one-line doc string: why this module exists"
  output NAME                                # required: an action module
}}
```
- Names are identifiers; inputs and modules share one namespace; keywords (hierarchy version
  parent instruction input module output reuse from freeze finetune reinit) are not names.
- Module types and the labels each allows:
{types}
- Sources (`<-`) are the inputs and other modules the module attends to; they must not form a
  cycle and every module needs at least one. `Image@label` focuses a `point2d` module on the
  patch of its own label; `Lang@label` focuses a `category` module on the words that spell it.
- Labels (`~`) say where supervision comes from: `slot(NAME)` the word that fills `{{NAME}}` in
  the instruction; `ask("question")` an LLM's answer from the instruction; `detect(M)` the pixel
  location of the object named by category module M; `field(KEY)` a recorded dataset field of
  the module's width; `action` the demonstrated action. No label: an unsupervised module.
- The image patch must divide the image size. Category classes are distinct identifiers."""


LABEL_APIS = """\
Two labelling APIs supervise the modules; write them as `.hier` labels:
- `get_from_language(query)`: a label read from the instruction. When the answer is a word of
  the instruction, put `{slot}` in the instruction pattern at that word and label the category
  module `~ slot(slot)`; otherwise label it `~ ask("query")`.
- `get_from_image(target)`: the pixel location of `target` in the camera image. Write a `point2d`
  module with sources `Image@label` and the category module M that names the target, and label it
  `~ detect(M)`.
- Embodiment data (the end-effector pose) is `~ field(KEY)`; the robot action is `~ action`.
Rule: no two modules share the same (input, output) pair, that is, two modules that attend to
the same sources must learn different labels."""


@dataclass(frozen=True)
class DesignRequest:
    """What the model is asked: an instruction, a reference hierarchy and optional demo frames."""

    instruction: str
    example: Hierarchy
    example_text: str
    example_name: str
    frames: DemoFrames | None = None
    structured: bool = False


def _answer_format(structured: bool) -> str:
    if structured:
        return (
            "Answer with one JSON object that follows this JSON Schema, and nothing else. Set "
            "`parent` and `reuse` to null (the reference's tell its own history):\n"
            f"```json\n{json.dumps(json_schema(), separators=(',', ':'))}\n```"
        )
    return (
        "Answer with the complete file in one ```hier code block and nothing else. Keep the "
        "reference's inputs and their sizes unless the task needs others, leave out its "
        "`parent` and `reuse` (they tell its own history), and give each module a one-line "
        "doc string with its rationale."
    )


def user_text(request: DesignRequest) -> str:
    """The text part of the first user message."""
    if request.structured:
        reference = f"```json\n{to_json(request.example)}\n```"
    else:
        reference = f"```hier\n{request.example_text.rstrip()}\n```"
    parts = [
        f'Design a task hierarchy for the instruction: "{request.instruction}"',
        "" if request.structured else language_summary(),
        LABEL_APIS,
        f"An expert-written hierarchy for a related task ({request.example_name}), "
        f"as a reference:\n{reference}",
    ]
    frames = request.frames
    if frames is not None and frames.frames:
        said = f' Its instruction was "{frames.instruction}".' if frames.instruction else ""
        indices = ", ".join(str(frame.index) for frame in frames.frames)
        parts.append(
            f"Frames {indices} of {frames.length} from one expert demo ({frames.demo}) follow, "
            f"in order.{said}"
        )
    parts.append(_answer_format(request.structured))
    return "\n\n".join(part for part in parts if part)


def initial_messages(request: DesignRequest) -> list[Message]:
    """The system and first user message; frames become image parts after the text."""
    text = user_text(request)
    content: str | list[dict[str, Any]] = text
    if request.frames is not None and request.frames.frames:
        # Text-only servers reject content lists, so a list is sent only when there are images.
        content = [{"type": "text", "text": text}] + [
            {"type": "image_url", "image_url": {"url": frame.data_url}}
            for frame in request.frames.frames
        ]
    return [
        {"role": "system", "content": SYSTEM_PROMPT},
        {"role": "user", "content": content},
    ]


def repair_message(problems: str, structured: bool) -> Message:
    """The follow-up that sends an answer's diagnostics back to the model."""
    form = "JSON object" if structured else "file in one ```hier code block"
    return {
        "role": "user",
        "content": (
            "Your answer does not check. The checker says:\n\n"
            f"{problems}\n\n"
            f"Fix every error and answer with the whole corrected {form}, nothing else."
        ),
    }


def _describe_part(part: dict[str, Any], request: DesignRequest, index: int) -> str:
    if part.get("type") == "text":
        return str(part.get("text", ""))
    frames = request.frames.frames if request.frames is not None else ()
    if index < len(frames):
        return f"[image: {frames[index].describe()}]"
    return "[image]"


def render_messages(messages: list[Message], request: DesignRequest) -> str:
    """The conversation as readable text; images appear as one-line descriptions."""
    blocks = []
    for message in messages:
        content = message["content"]
        if isinstance(content, str):
            body = content
        else:
            images = 0
            pieces = []
            for part in content:
                pieces.append(_describe_part(part, request, images))
                images += part.get("type") == "image_url"
            body = "\n".join(pieces)
        blocks.append(f"--- {message['role']} ---\n{body}")
    return "\n\n".join(blocks) + "\n"
