"""`automa design`: LLM-authored hierarchies with a validate-and-repair loop."""

from automa_dsl.design.backends import BACKENDS, Answer, Backend
from automa_dsl.design.errors import AnswerTooLarge, BackendError, DesignError
from automa_dsl.design.extract import AnswerProblem, Extracted, extract
from automa_dsl.design.frames import DemoFrames, Frame, encode_png, load_frames
from automa_dsl.design.loop import DesignResult, Round, run_design
from automa_dsl.design.openai_client import OpenAIBackend, chat_url, from_environment
from automa_dsl.design.prompt import DesignRequest, initial_messages, render_messages
from automa_dsl.design.rules import design_rules
from automa_dsl.design.template import TemplateBackend, TemplateMiss, decompose
from automa_dsl.design.transcript import ReplayBackend, Transcript, read_transcript

__all__ = [
    "BACKENDS",
    "Answer",
    "AnswerProblem",
    "AnswerTooLarge",
    "Backend",
    "BackendError",
    "DemoFrames",
    "DesignError",
    "DesignRequest",
    "DesignResult",
    "Extracted",
    "Frame",
    "OpenAIBackend",
    "ReplayBackend",
    "Round",
    "TemplateBackend",
    "TemplateMiss",
    "Transcript",
    "chat_url",
    "decompose",
    "design_rules",
    "encode_png",
    "extract",
    "from_environment",
    "initial_messages",
    "load_frames",
    "read_transcript",
    "render_messages",
    "run_design",
]
