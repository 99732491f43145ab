"""`automa design INSTRUCTION --example FILE`: an LLM writes a hierarchy; the checker repairs it."""

from __future__ import annotations

import argparse
import json
import os
import sys
from typing import TYPE_CHECKING, Any

from automa_dsl.cli import EXIT_FAILED, EXIT_OK, CommandError
from automa_dsl.commands._common import use_color

if TYPE_CHECKING:
    from automa_dsl.design import Backend, DesignRequest, DesignResult, Round

DEFAULT_ROUNDS = 3


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"`{text}` is not a whole number") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} is less than 1")
    return value


def _count(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"`{text}` is not a whole number") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"{value} is negative")
    return value


def _seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"`{text}` is not a number of seconds") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"{text} is not a positive time")
    return value


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add `automa design`."""
    parser = subparsers.add_parser(
        "design",
        help="design a hierarchy for an instruction with an LLM, checked and repaired",
        description=(
            "Ask a model for a hierarchy (instruction, language summary, reference hierarchy, "
            "demo frames), check the answer and send the diagnostics back until it checks. "
            "Exit 0 designed, 1 no valid hierarchy, 2 the design could not run."
        ),
    )
    parser.add_argument("instruction", metavar="INSTRUCTION", help='e.g. "lift the red block"')
    parser.add_argument(
        "--example", required=True, metavar="FILE", help="a reference hierarchy for the prompt"
    )
    parser.add_argument("--frames", metavar="DATASET", help="HDF5 dataset to take demo frames from")
    parser.add_argument("--demo", type=_count, metavar="K", help="which demo (default 0)")
    parser.add_argument(
        "--frame-count", type=_positive_int, metavar="N", help="frames to send (default 4)"
    )
    parser.add_argument("--image-key", metavar="KEY", help="obs image stream (default: detect)")
    parser.add_argument("-o", "--output", metavar="FILE", help="write the hierarchy here")
    parser.add_argument(
        "--backend",
        choices=("template", "openai", "replay"),
        default="template",
        help="template: offline rules (default); openai: a chat-completions server; "
        "replay: answers from --transcript",
    )
    parser.add_argument(
        "--rounds",
        type=_positive_int,
        default=DEFAULT_ROUNDS,
        metavar="N",
        help=f"answers to ask for before giving up (default {DEFAULT_ROUNDS})",
    )
    parser.add_argument("--show-prompt", action="store_true", help="print the prompt, send nothing")
    parser.add_argument("--json", action="store_true", help="print a JSON report")
    parser.add_argument("--record", metavar="FILE", help="write the transcript (JSON) here")
    parser.add_argument(
        "--transcript", metavar="FILE", help="the transcript --backend replay reads"
    )
    parser.add_argument(
        "--structured",
        action="store_true",
        help="ask for JSON following the hierarchy's JSON Schema (structured output)",
    )
    server = parser.add_argument_group("openai backend")
    server.add_argument(
        "--url", help="server base URL, e.g. http://127.0.0.1:8080/v1 ($AUTOMA_LLM_URL)"
    )
    server.add_argument("--model", help="model name ($AUTOMA_LLM_MODEL)")
    server.add_argument("--key", help="API key; prefer $AUTOMA_LLM_KEY, which ps cannot show")
    server.add_argument(
        "--timeout", type=_seconds, default=None, metavar="S", help="seconds per answer (120)"
    )
    server.add_argument("--retries", type=_count, default=None, metavar="N", help="retries (3)")
    server.add_argument(
        "--retry-delay", type=_seconds, default=None, metavar="S", help="first backoff (1 s)"
    )
    server.add_argument(
        "--max-answer-bytes",
        type=_positive_int,
        default=None,
        metavar="N",
        help="refuse answers over N bytes (262144)",
    )
    server.add_argument(
        "--temperature", type=float, default=None, help="sampling temperature (0.2)"
    )
    parser.set_defaults(handler=run)


def _request(args: argparse.Namespace) -> DesignRequest:
    from automa_dsl.design import DesignError, DesignRequest, load_frames
    from automa_dsl.design.frames import DEFAULT_FRAME_COUNT
    from automa_dsl.loader import UnreadableSource, analyse_path

    if not args.instruction.strip():
        raise CommandError('the instruction is empty; pass one, e.g. "lift the red block"')
    try:
        example = analyse_path(args.example)
    except UnreadableSource as error:
        raise CommandError(f"{error.diagnostics[0].message}; pass --example FILE") from None
    if not example.ok or example.hierarchy is None:
        count = len(example.errors)
        raise CommandError(
            f"the example `{args.example}` does not check ({count} error{'s' * (count != 1)}); "
            f"run `automa check {args.example}`"
        )
    frames = None
    if args.frames:
        try:
            frames = load_frames(
                args.frames, args.demo or 0, args.frame_count or DEFAULT_FRAME_COUNT, args.image_key
            )
        except DesignError as error:
            raise CommandError(str(error)) from None
    else:
        given = [
            flag
            for flag, value in (
                ("--demo", args.demo),
                ("--frame-count", args.frame_count),
                ("--image-key", args.image_key),
            )
            if value is not None
        ]
        if given:
            raise CommandError(f"{given[0]} needs --frames DATASET")
    return DesignRequest(
        instruction=args.instruction.strip(),
        example=example.hierarchy,
        example_text=example.text,
        example_name=os.fspath(args.example),
        frames=frames,
        structured=args.structured,
    )


def _max_answer_bytes(args: argparse.Namespace) -> int:
    from automa_dsl.design.openai_client import DEFAULT_MAX_ANSWER_BYTES

    return int(args.max_answer_bytes or DEFAULT_MAX_ANSWER_BYTES)


def _backend(args: argparse.Namespace, request: DesignRequest) -> Backend:
    from automa_dsl.design import (
        DesignError,
        ReplayBackend,
        TemplateBackend,
        from_environment,
        read_transcript,
    )

    if args.backend != "openai":
        server_flags = [f"--{n}" for n in ("url", "model", "key") if getattr(args, n)]
        if server_flags:
            raise CommandError(f"{server_flags[0]} is for --backend openai")
    if args.backend != "replay" and args.transcript:
        raise CommandError("--transcript is for --backend replay; to write one, use --record")
    try:
        if args.backend == "template":
            return TemplateBackend(request)
        if args.backend == "replay":
            if not args.transcript:
                raise CommandError("--backend replay needs --transcript FILE")
            return ReplayBackend(
                read_transcript(args.transcript), request.instruction, args.transcript
            )
        options: dict[str, Any] = {
            "structured": args.structured,
            "max_answer_bytes": _max_answer_bytes(args),
            "log": lambda message: print(f"automa design: {message}", file=sys.stderr),
        }
        for flag in ("timeout", "retries", "retry_delay", "temperature"):
            if getattr(args, flag) is not None:
                options[flag] = getattr(args, flag)
        return from_environment(args.url, args.model, args.key, **options)
    except DesignError as error:
        raise CommandError(str(error)) from None


def _show_prompt(args: argparse.Namespace, request: DesignRequest) -> int:
    from automa_dsl.design import initial_messages, render_messages
    from automa_dsl.jsonio import json_schema

    messages = initial_messages(request)
    if args.json:
        payload: dict[str, Any] = {"messages": messages}
        if request.structured:
            payload["response_format"] = {
                "type": "json_schema",
                "json_schema": {"name": "hierarchy", "schema": json_schema(), "strict": False},
            }
        print(json.dumps(payload, indent=2, ensure_ascii=False))
    else:
        sys.stdout.write(render_messages(messages, request))
    return EXIT_OK


def _progress(current: Round) -> None:
    if current.ok:
        what = "checks"
    elif current.problem:
        what = current.problem.splitlines()[0]
    else:
        codes = sorted({d.code for d in current.errors})
        count = len(current.errors)
        what = f"{count} error{'s' * (count != 1)} ({', '.join(codes)})"
    notes = "".join(f"; {note}" for note in current.notes)
    print(f"automa design: round {current.number}: {what}{notes}", file=sys.stderr)


def _round_json(current: Round) -> dict[str, Any]:
    return {
        "round": current.number,
        "ok": current.ok,
        "form": current.form,
        "problem": current.problem,
        "notes": list(current.notes),
        "finish_reason": current.finish_reason,
        "diagnostics": [d.to_json() for d in current.diagnostics],
    }


def _record(
    args: argparse.Namespace, request: DesignRequest, backend: Backend, result: DesignResult
) -> None:
    from automa_dsl.design.transcript import RecordedRound, Transcript, without_images

    transcript = Transcript(
        instruction=request.instruction,
        example=request.example_name,
        backend=backend.name,
        model=backend.model,
        structured=request.structured,
        messages=without_images(result.messages, request),
        rounds=[
            RecordedRound(r.answer, r.finish_reason, r.ok, None if r.ok else r.feedback())
            for r in result.rounds
        ],
        result={
            "ok": result.ok,
            "name": result.hierarchy.name if result.hierarchy else None,
            "hash": result.hierarchy.hash if result.hierarchy else None,
            "stopped": result.stopped,
        },
    )
    try:
        transcript.write(args.record)
    except OSError as error:
        print(
            f"automa design: cannot write the transcript `{args.record}`: "
            f"{error.strerror or error}",
            file=sys.stderr,
        )


def _check_output_path(path: str | None) -> None:
    if path and os.path.isdir(path):
        raise CommandError(f"-o `{path}` is a folder; pass a file name such as `{path}/task.hier`")


def run(args: argparse.Namespace) -> int:
    """Design, check and repair; write the result or report the last diagnostics."""
    from automa_dsl.design import AnswerTooLarge, run_design
    from automa_dsl.diagnostics import render_all
    from automa_dsl.files import atomic_write_text

    _check_output_path(args.output)
    request = _request(args)
    if args.show_prompt:
        return _show_prompt(args, request)
    backend = _backend(args, request)
    result = run_design(
        request,
        backend,
        rounds=args.rounds,
        max_answer_bytes=_max_answer_bytes(args),
        on_round=_progress,
    )
    if args.record:
        _record(args, request, backend, result)
    report: dict[str, Any] = {
        "ok": result.ok,
        "backend": backend.name,
        "rounds": [_round_json(r) for r in result.rounds],
    }
    if result.ok and result.hierarchy is not None and result.text is not None:
        report.update(name=result.hierarchy.name, hash=result.hierarchy.hash, file=args.output)
        if args.output:
            try:
                atomic_write_text(args.output, result.text)
            except OSError as error:
                raise CommandError(
                    f"cannot write `{args.output}`: {error.strerror or error}; "
                    "the design is in --record's transcript if you passed one"
                ) from None
        if args.json:
            if not args.output:
                report["text"] = result.text
            print(json.dumps(report, indent=2, ensure_ascii=False))
        elif not args.output:
            sys.stdout.write(result.text)
        if args.output:
            rounds = len(result.rounds)
            print(
                f"automa design: wrote {args.output} (hierarchy `{result.hierarchy.name}`, "
                f"{rounds} round{'s' * (rounds != 1)})",
                file=sys.stderr,
            )
        return EXIT_OK

    report["stopped"] = result.stopped
    if args.json:
        print(json.dumps(report, indent=2, ensure_ascii=False))
    elif result.rounds and not result.fatal:
        last = result.rounds[-1]
        shown = last.problem or render_all(last.errors, last.source, use_color(sys.stderr))
        print(shown, file=sys.stderr)
    message = result.stopped or "no valid hierarchy"
    if result.rounds and not result.fatal:
        where = "in the report's last round" if args.json else "above"
        message += f"; the last answer's problems are {where} (more --rounds may help)"
    if args.output:
        message += f"; `{args.output}` was not written"
    if result.fatal is not None and not isinstance(result.fatal, AnswerTooLarge):
        raise CommandError(message)
    raise CommandError(message, exit_code=EXIT_FAILED)
