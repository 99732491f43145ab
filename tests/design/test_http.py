"""The real HTTP client against a local OpenAI-compatible server, with recorded answers."""

from __future__ import annotations

import socket
import time

import pytest

from automa_dsl import analyse_text, load
from automa_dsl.design import (
    AnswerTooLarge,
    BackendError,
    OpenAIBackend,
    chat_url,
    from_environment,
)
from automa_dsl.design.loop import run_design
from automa_dsl.design.prompt import DesignRequest
from automa_dsl.jsonio import json_schema, to_json

from .conftest import LIBRARY, STACK, recorded_answers
from .llm_server import ChatServer, Reply

LIFT = (LIBRARY / "lift.hier").read_text(encoding="utf-8")
HELLO = [{"role": "user", "content": "hello"}]


def client(server: ChatServer, **options: object) -> OpenAIBackend:
    options.setdefault("retry_delay", 0.01)
    return OpenAIBackend(server.url, "test-model", **options)  # type: ignore[arg-type]


def request(instruction: str = "lift the red block") -> DesignRequest:
    return DesignRequest(instruction, load(STACK), (LIBRARY / "stack.hier").read_text(), STACK)


def openai_flags(server: ChatServer) -> list[str]:
    return ["--backend", "openai", "--url", server.url, "--model", "m", "--retry-delay", "0.01"]


def test_loop_repairs_unknown_source_cycle_and_wrong_label_kind(
    run_cli, tmp_path, monkeypatch
) -> None:
    monkeypatch.setenv("AUTOMA_LLM_KEY", "sk-test")
    first, second = recorded_answers("repair_lift.json")
    out = tmp_path / "lift.hier"
    with ChatServer([Reply(first), Reply(second)]) as server:
        status, _, err = run_cli(
            "design",
            "lift the red block",
            "--example",
            STACK,
            *openai_flags(server),
            "-o",
            str(out),
        )
    assert status == 0, err
    assert "round 1: 3 errors (E102, E201, E301)" in err
    assert "round 2: checks" in err
    assert server.paths == ["/v1/chat/completions"] * 2
    assert server.headers[0]["Authorization"] == "Bearer sk-test"
    assert server.requests[0]["model"] == "m"
    # The follow-up holds the first answer as the model's turn, then the rendered diagnostics.
    follow_up = server.requests[1]["messages"]
    assert [m["role"] for m in follow_up] == ["system", "user", "assistant", "user"]
    assert follow_up[2]["content"] == first
    repair = follow_up[3]["content"]
    for expected in (
        "error[E102]: source `Gripper` is not defined",
        "error[E301]: the sources form a cycle",
        "error[E201]: a `slot` label does not fit the vector module `Arm`",
        "^^^^^^^",
    ):
        assert expected in repair
    written = out.read_text(encoding="utf-8")
    assert analyse_text(written).ok
    assert "Finds that block in the image" in written  # the model's rationale is kept
    assert "# where the hand is" in written
    assert run_cli("check", str(out))[0] == 0
    assert run_cli("fmt", "--check", str(out))[0] == 0


def test_loop_stops_after_n_rounds_with_the_last_diagnostics(run_cli, tmp_path) -> None:
    out = tmp_path / "stack.hier"
    out.write_text("# an earlier design, kept\n")
    answers = recorded_answers("never_valid.json")
    with ChatServer([Reply(a) for a in answers]) as server:
        status, stdout, err = run_cli(
            "design",
            "stack the red block on the green block",
            "--example",
            STACK,
            *openai_flags(server),
            "--rounds",
            "3",
            "-o",
            str(out),
        )
    assert status == 1
    assert stdout == ""
    assert len(server.requests) == 3
    assert "round 1: 1 error (E203)" in err and "round 2: 1 error (E202)" in err
    assert "error[E302]: the output `TopLoc` is a point2d module" in err
    assert err.rstrip().endswith(
        "no valid hierarchy after 3 rounds; the last answer's problems are above "
        f"(more --rounds may help); `{out}` was not written"
    )
    assert out.read_text() == "# an earlier design, kept\n"


def test_rounds_bound_the_requests(run_cli) -> None:
    answers = recorded_answers("never_valid.json")
    with ChatServer([Reply(a) for a in answers]) as server:
        status, _, err = run_cli(
            "design",
            "stack the red block on the green block",
            "--example",
            STACK,
            *openai_flags(server),
            "--rounds",
            "2",
            "--json",
        )
    assert status == 1
    assert len(server.requests) == 2
    assert "after 2 rounds" in err


def test_503_then_success_is_retried() -> None:
    with ChatServer([Reply(status=503), Reply(LIFT)]) as server:
        answer = client(server, retries=2).complete(HELLO)
    assert answer.content == LIFT
    assert len(server.requests) == 2


def test_429_honours_retry_after() -> None:
    with ChatServer([Reply(status=429, headers={"Retry-After": "0.2"}), Reply(LIFT)]) as server:
        started = time.monotonic()
        answer = client(server, retries=1).complete(HELLO)
    assert answer.content == LIFT
    assert time.monotonic() - started >= 0.2


def test_retries_run_out_with_a_clear_message() -> None:
    with ChatServer([Reply(status=503), Reply(status=502)]) as server:
        with pytest.raises(BackendError) as caught:
            client(server, retries=1).complete(HELLO)
    assert "HTTP 502" in str(caught.value) and "2 attempts" in str(caught.value)


def test_client_errors_are_not_retried() -> None:
    with ChatServer([Reply(status=401), Reply(LIFT)]) as server:
        with pytest.raises(BackendError, match=r"HTTP 401.*check the key"):
            client(server, retries=3).complete(HELLO)
    assert len(server.requests) == 1


def test_timeout_is_reported() -> None:
    with ChatServer([Reply(LIFT, delay=1.0)]) as server:
        started = time.monotonic()
        with pytest.raises(BackendError, match=r"no answer within 0.2 s.*raise --timeout"):
            client(server, timeout=0.2, retries=0).complete(HELLO)
    assert time.monotonic() - started < 0.9


def test_timeout_then_success_is_retried() -> None:
    with ChatServer([Reply(LIFT, delay=1.0), Reply(LIFT)]) as server:
        answer = client(server, timeout=0.2, retries=1).complete(HELLO)
    assert answer.content == LIFT


def test_unreachable_server() -> None:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    backend = OpenAIBackend(f"http://127.0.0.1:{port}", "m", retries=1, retry_delay=0.01)
    with pytest.raises(BackendError, match=r"cannot reach the server.*AUTOMA_LLM_URL"):
        backend.complete(HELLO)


@pytest.mark.parametrize("size", [5_000, 200_000])
def test_oversize_answer_is_refused(size: int) -> None:
    # 5 kB passes the envelope allowance and is caught on the content; 200 kB by its length.
    with ChatServer([Reply("#" * size)]) as server:
        with pytest.raises(AnswerTooLarge, match="over the 1,000-byte cap"):
            client(server, max_answer_bytes=1000).complete(HELLO)


def test_oversize_answer_fails_the_design_without_writing(run_cli, tmp_path) -> None:
    out = tmp_path / "lift.hier"
    with ChatServer([Reply("#" * 5000), Reply(LIFT)]) as server:
        status, _, err = run_cli(
            "design",
            "lift the red block",
            "--example",
            STACK,
            *openai_flags(server),
            "--max-answer-bytes",
            "1000",
            "-o",
            str(out),
        )
    assert status == 1
    assert "over the 1,000-byte cap" in err and "--max-answer-bytes" in err
    assert len(server.requests) == 1
    assert not out.exists()


def test_non_utf8_answer_goes_back_and_is_repaired() -> None:
    body = b'{"choices": [{"message": {"content": "hierarchy lift \xff {"}}]}'
    with ChatServer([Reply(body=body), Reply(LIFT)]) as server:
        result = run_design(request(), client(server), rounds=2)
    assert result.ok
    assert result.rounds[0].problem is not None
    assert "not valid UTF-8" in result.rounds[0].problem
    assert "not valid UTF-8" in server.requests[1]["messages"][-1]["content"]


def test_a_reply_that_is_not_chat_completions() -> None:
    with ChatServer([Reply(body=b"<html>It works!</html>")]) as server:
        with pytest.raises(BackendError, match="not a chat-completions answer"):
            client(server).complete(HELLO)


def test_structured_output_sends_the_schema_and_takes_json(run_cli, tmp_path) -> None:
    sort = load(LIBRARY / "sort.hier")
    out = tmp_path / "sort.hier"
    with ChatServer([Reply(to_json(sort))]) as server:
        status, _, err = run_cli(
            "design",
            "put the milk in its bin",
            "--example",
            STACK,
            *openai_flags(server),
            "--structured",
            "-o",
            str(out),
        )
    assert status == 0, err
    sent = server.requests[0]
    assert sent["response_format"]["type"] == "json_schema"
    assert sent["response_format"]["json_schema"]["schema"] == json_schema()
    prompt = sent["messages"][1]["content"]
    assert "follows this JSON Schema" in prompt and "The `.hier` language" not in prompt
    assert load(out) == sort


@pytest.mark.parametrize(
    ("base", "endpoint"),
    [
        ("http://127.0.0.1:8080", "http://127.0.0.1:8080/v1/chat/completions"),
        ("http://127.0.0.1:8080/v1/", "http://127.0.0.1:8080/v1/chat/completions"),
        ("http://localhost:11434/v1", "http://localhost:11434/v1/chat/completions"),
        ("https://api.example/v1/chat/completions", "https://api.example/v1/chat/completions"),
    ],
)
def test_chat_url(base: str, endpoint: str) -> None:
    assert chat_url(base) == endpoint


@pytest.mark.parametrize("base", ["file:///etc/passwd", "ftp://host/v1", "localhost:8080"])
def test_only_http_urls_are_accepted(base: str) -> None:
    with pytest.raises(BackendError, match="not an http"):
        chat_url(base)


def test_settings_come_from_the_environment(monkeypatch) -> None:
    with pytest.raises(BackendError, match="AUTOMA_LLM_URL"):
        from_environment(None, None, None)
    monkeypatch.setenv("AUTOMA_LLM_URL", "http://127.0.0.1:9/v1")
    with pytest.raises(BackendError, match="AUTOMA_LLM_MODEL"):
        from_environment(None, None, None)
    monkeypatch.setenv("AUTOMA_LLM_MODEL", "qwen")
    monkeypatch.setenv("AUTOMA_LLM_KEY", "sk-env")
    backend = from_environment(None, None, None)
    assert (backend.endpoint, backend.model, backend.key) == (
        "http://127.0.0.1:9/v1/chat/completions",
        "qwen",
        "sk-env",
    )
    assert from_environment("http://other:1", "m2", None).model == "m2"


def test_missing_server_settings_are_a_one_line_cli_error(run_cli) -> None:
    status, _, err = run_cli(
        "design", "lift the red block", "--example", STACK, "--backend", "openai"
    )
    assert status == 2
    assert err.count("\n") == 1 and "AUTOMA_LLM_URL" in err
