"""The validate-and-repair loop: ask, parse, check, send the diagnostics back, repeat."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from automa_dsl.design.backends import Answer, Backend
from automa_dsl.design.errors import DesignError
from automa_dsl.design.extract import AnswerProblem, Extracted, Form, extract
from automa_dsl.design.openai_client import DEFAULT_MAX_ANSWER_BYTES
from automa_dsl.design.prompt import DesignRequest, Message, initial_messages, repair_message
from automa_dsl.design.rules import design_rules
from automa_dsl.diagnostics import Diagnostic, HierError, render_all
from automa_dsl.formatter import format_text
from automa_dsl.jsonio import from_json
from automa_dsl.loader import analyse_text
from automa_dsl.model import Hierarchy

DEFAULT_ROUNDS = 3
ANSWER_FILE = "answer.hier"


@dataclass
class Round:
    """One answer and its verdict."""

    number: int
    answer: str
    finish_reason: str | None = None
    form: Form | None = None
    diagnostics: list[Diagnostic] = field(default_factory=list)
    problem: str | None = None
    notes: tuple[str, ...] = ()
    source: str | None = None

    @property
    def errors(self) -> list[Diagnostic]:
        """The diagnostics that reject the answer."""
        return [d for d in self.diagnostics if d.severity == "error"]

    @property
    def ok(self) -> bool:
        """True when the answer is a valid hierarchy."""
        return self.problem is None and self.form is not None and not self.errors

    def feedback(self) -> str:
        """What is wrong, as sent back to the model: the rendered diagnostics or the problem."""
        text = self.problem or render_all(self.errors, self.source)
        if self.finish_reason == "length":
            text = "Your answer was cut off at the token limit; answer more briefly.\n\n" + text
        return text


@dataclass
class DesignResult:
    """The outcome: a checked, formatted hierarchy, or why there is none."""

    rounds: list[Round]
    messages: list[Message]
    hierarchy: Hierarchy | None = None
    text: str | None = None
    stopped: str | None = None
    fatal: DesignError | None = None

    @property
    def ok(self) -> bool:
        """True when a valid hierarchy was designed."""
        return self.hierarchy is not None and self.text is not None


def _printable(content: str | bytes) -> str:
    """Answer text safe to keep in a transcript and to send back as the model's turn."""
    if isinstance(content, bytes):
        return content.decode("utf-8", errors="replace")
    return content.encode("utf-8", errors="replace").decode("utf-8")


def _check_hier(extracted: Extracted, current: Round) -> tuple[Hierarchy, str] | None:
    analysis = analyse_text(extracted.text, ANSWER_FILE)
    current.source = extracted.text
    current.diagnostics = list(analysis.diagnostics)
    if analysis.hierarchy is not None and analysis.ok:
        current.diagnostics += [
            d.with_file(ANSWER_FILE) for d in design_rules(analysis.hierarchy, analysis.source_map)
        ]
    if not current.ok or analysis.hierarchy is None:
        return None
    return analysis.hierarchy, format_text(extracted.text, ANSWER_FILE)


def _check_json(extracted: Extracted, current: Round) -> tuple[Hierarchy, str] | None:
    current.source = None  # JSON diagnostics carry paths, not line spans
    try:
        hierarchy = from_json(extracted.text, "answer.json")
    except HierError as error:
        current.diagnostics = list(error.diagnostics)
        return None
    current.diagnostics = [d.with_file("answer.json") for d in design_rules(hierarchy)]
    if not current.ok:
        return None
    return hierarchy, hierarchy.canonical_text()


def judge(answer: Answer, number: int, cap: int) -> tuple[Round, tuple[Hierarchy, str] | None]:
    """Read and check one answer; an answer over the cap raises AnswerTooLarge (refused)."""
    current = Round(number, _printable(answer.content), answer.finish_reason)
    try:
        extracted = extract(answer.content, cap)
    except AnswerProblem as problem:
        current.problem = str(problem)
        return current, None
    current.form = extracted.form
    current.notes = extracted.notes
    checked = (_check_hier if extracted.form == "hier" else _check_json)(extracted, current)
    if checked is None:
        return current, None
    # The written file must pass `automa check` as it will be read, so check the formatted text.
    again = analyse_text(checked[1], ANSWER_FILE)
    if not again.ok:
        current.problem = "the formatted answer no longer checks:\n" + render_all(
            again.errors, checked[1]
        )
        return current, None
    return current, checked


def run_design(
    request: DesignRequest,
    backend: Backend,
    rounds: int = DEFAULT_ROUNDS,
    max_answer_bytes: int = DEFAULT_MAX_ANSWER_BYTES,
    on_round: Callable[[Round], None] | None = None,
) -> DesignResult:
    """Ask until an answer checks or `rounds` answers have failed; never raises DesignError."""
    messages = initial_messages(request)
    result = DesignResult([], messages)
    for number in range(1, max(rounds, 1) + 1):
        try:
            answer = backend.complete(messages)
            current, checked = judge(answer, number, max_answer_bytes)
        except DesignError as error:
            # Unreachable servers, answers over the cap, instructions the template cannot do.
            result.stopped = f"round {number}: {error}" if number > 1 else str(error)
            result.fatal = error
            return result
        result.rounds.append(current)
        if on_round is not None:
            on_round(current)
        if checked is not None:
            result.hierarchy, result.text = checked
            return result
        messages.append({"role": "assistant", "content": current.answer})
        if number < rounds:
            messages.append(repair_message(current.feedback(), request.structured))
    result.stopped = (
        f"no valid hierarchy after {len(result.rounds)} round{'s' * (len(result.rounds) != 1)}"
    )
    return result
