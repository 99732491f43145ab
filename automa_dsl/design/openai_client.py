"""An OpenAI-compatible chat-completions client on the standard library.

It works against OpenAI, llama.cpp's `llama-server`, vLLM and ollama: all serve
`POST <base>/chat/completions` with the same request and reply shapes.
"""

from __future__ import annotations

import http.client
import json
import os
import time
import urllib.error
import urllib.parse
import urllib.request
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from automa_dsl.design.backends import Answer
from automa_dsl.design.errors import AnswerTooLarge, BackendError
from automa_dsl.design.prompt import Message
from automa_dsl.jsonio import json_schema

ENV_URL = "AUTOMA_LLM_URL"
ENV_MODEL = "AUTOMA_LLM_MODEL"
ENV_KEY = "AUTOMA_LLM_KEY"

DEFAULT_TIMEOUT = 120.0
DEFAULT_RETRIES = 3
DEFAULT_RETRY_DELAY = 1.0
DEFAULT_MAX_ANSWER_BYTES = 256 * 1024
MAX_RETRY_DELAY = 30.0
# The reply envelope around the answer: ids, usage, JSON escapes of non-ASCII text.
_ENVELOPE_BYTES = 64 * 1024
_RETRY_STATUS = frozenset({408, 409, 429, 500, 502, 503, 504})
_CHUNK = 64 * 1024


def chat_url(base: str) -> str:
    """The chat-completions endpoint for a base URL (`.../v1`) or the endpoint itself."""
    parsed = urllib.parse.urlsplit(base.strip())
    if parsed.scheme not in ("http", "https") or not parsed.netloc:
        raise BackendError(
            f"`{base}` is not an http(s) URL; pass e.g. --url http://127.0.0.1:8080/v1"
        )
    path = parsed.path.rstrip("/")
    if not path.endswith("/chat/completions"):
        # A bare host means the server's default mount point, as in llama.cpp and ollama.
        path = (path or "/v1") + "/chat/completions"
    return urllib.parse.urlunsplit((parsed.scheme, parsed.netloc, path, parsed.query, ""))


def _server_message(body: bytes) -> str:
    """The error text a server put in its reply, if any, on one line and short."""
    text = body[:2000].decode("utf-8", errors="replace")
    try:
        data = json.loads(text)
    except ValueError:
        return " ".join(text.split())[:200]
    error = data.get("error") if isinstance(data, dict) else None
    if isinstance(error, dict):
        error = error.get("message")
    return " ".join(str(error or data).split())[:200]


def _status_hint(status: int) -> str:
    if status in (401, 403):
        return f"check the key (--key or {ENV_KEY})"
    if status == 404:
        return f"check the URL and model (--url/{ENV_URL}, --model/{ENV_MODEL})"
    if status == 400:
        return "the server refused the request; a text-only model cannot take --frames"
    return "see the server's log"


def _retry_after(headers: Any) -> float | None:
    value = headers.get("Retry-After") if headers is not None else None
    try:
        return max(0.0, float(value)) if value is not None else None
    except ValueError:
        return None  # an HTTP date: fall back to our own backoff


@dataclass
class OpenAIBackend:
    """Chat completions over HTTP, with timeouts, retries with backoff and an answer size cap."""

    url: str
    model: str
    key: str | None = None
    timeout: float = DEFAULT_TIMEOUT
    retries: int = DEFAULT_RETRIES
    retry_delay: float = DEFAULT_RETRY_DELAY
    max_answer_bytes: int = DEFAULT_MAX_ANSWER_BYTES
    structured: bool = False
    temperature: float | None = 0.2
    max_tokens: int | None = None
    log: Callable[[str], None] = field(default=lambda message: None, repr=False)
    name: str = "openai"

    def __post_init__(self) -> None:
        self.endpoint = chat_url(self.url)

    def payload(self, messages: list[Message]) -> dict[str, Any]:
        """The request body for `messages`."""
        body: dict[str, Any] = {"model": self.model, "messages": messages, "stream": False}
        if self.temperature is not None:
            body["temperature"] = self.temperature
        if self.max_tokens is not None:
            body["max_tokens"] = self.max_tokens
        if self.structured:
            body["response_format"] = {
                "type": "json_schema",
                "json_schema": {"name": "hierarchy", "schema": json_schema(), "strict": False},
            }
        return body

    def complete(self, messages: list[Message]) -> Answer:
        """Send the conversation; retry on 429, 5xx, timeouts and refused connections."""
        data = json.dumps(self.payload(messages)).encode("utf-8")
        headers = {"Content-Type": "application/json", "Accept": "application/json"}
        if self.key:
            headers["Authorization"] = f"Bearer {self.key}"
        attempt = 0
        while True:
            try:
                return self._parse(self._post(data, headers))
            except _Retryable as problem:
                if attempt >= self.retries:
                    raise BackendError(
                        f"{problem.reason} ({self.endpoint}, {attempt + 1} attempt"
                        f"{'s' * (attempt > 0)}); {problem.hint}"
                    ) from None
                delay = min(self.retry_delay * 2**attempt, MAX_RETRY_DELAY)
                if problem.retry_after is not None:
                    delay = min(max(delay, problem.retry_after), MAX_RETRY_DELAY)
                attempt += 1
                self.log(f"{problem.reason}; retry {attempt}/{self.retries} in {delay:.1f} s")
                time.sleep(delay)

    def _post(self, data: bytes, headers: dict[str, str]) -> bytes:
        request = urllib.request.Request(self.endpoint, data=data, headers=headers, method="POST")
        deadline = time.monotonic() + self.timeout
        try:
            with urllib.request.urlopen(request, timeout=self.timeout) as response:
                return self._read_capped(response, deadline)
        except urllib.error.HTTPError as error:
            body = error.read(4096) if error.fp is not None else b""
            reason = f"the server answered HTTP {error.code}"
            message = _server_message(body)
            if message:
                reason += f": {message}"
            if error.code in _RETRY_STATUS:
                raise _Retryable(reason, "try again later", _retry_after(error.headers)) from None
            raise BackendError(f"{reason} ({self.endpoint}); {_status_hint(error.code)}") from None
        except TimeoutError:
            raise _Retryable(
                f"no answer within {self.timeout:g} s",
                "raise --timeout for a slow model, or check that the server is working",
            ) from None
        except urllib.error.URLError as error:
            cause = error.reason
            if isinstance(cause, TimeoutError):
                raise _Retryable(
                    f"no answer within {self.timeout:g} s",
                    "raise --timeout for a slow model, or check that the server is working",
                ) from None
            raise _Retryable(
                f"cannot reach the server: {getattr(cause, 'strerror', None) or cause}",
                f"is it running? Set --url or {ENV_URL}",
            ) from None
        except (ConnectionError, http.client.HTTPException) as error:
            raise _Retryable(
                f"the connection broke: {error.__class__.__name__}", "try again later"
            ) from None

    def _read_capped(self, response: Any, deadline: float) -> bytes:
        cap = self.max_answer_bytes + _ENVELOPE_BYTES
        length = response.headers.get("Content-Length")
        if length is not None and length.isdigit() and int(length) > cap:
            raise AnswerTooLarge(int(length), self.max_answer_bytes)
        chunks: list[bytes] = []
        size = 0
        while True:
            if time.monotonic() > deadline:
                raise _Retryable(
                    f"the answer took longer than {self.timeout:g} s to arrive",
                    "raise --timeout for a slow model",
                )
            chunk = response.read(_CHUNK)
            if not chunk:
                return b"".join(chunks)
            size += len(chunk)
            if size > cap:
                raise AnswerTooLarge(size, self.max_answer_bytes)
            chunks.append(chunk)

    def _parse(self, body: bytes) -> Answer:
        # Undecodable bytes are kept as surrogates so that the answer's own check can name them.
        text = body.decode("utf-8", errors="surrogateescape")
        try:
            data = json.loads(text)
            choice = data["choices"][0]
            content = choice["message"]["content"]
            finish = choice.get("finish_reason")
        except (ValueError, KeyError, IndexError, TypeError):
            raise BackendError(
                f"the reply from {self.endpoint} is not a chat-completions answer "
                f"({_server_message(body) or 'empty'}); is --url an OpenAI-compatible server?"
            ) from None
        if content is None:
            content = ""
        if not isinstance(content, str):
            raise BackendError("the reply's message content is not text; use a chat model")
        size = len(content.encode("utf-8", errors="surrogatepass"))
        if size > self.max_answer_bytes:
            raise AnswerTooLarge(size, self.max_answer_bytes)
        return Answer(content, finish if isinstance(finish, str) else None)


class _Retryable(Exception):
    def __init__(self, reason: str, hint: str, retry_after: float | None = None) -> None:
        super().__init__(reason)
        self.reason = reason
        self.hint = hint
        self.retry_after = retry_after


def from_environment(
    url: str | None, model: str | None, key: str | None, **options: Any
) -> OpenAIBackend:
    """A client whose URL, model and key come from the flags, else from the environment."""
    url = url or os.environ.get(ENV_URL)
    model = model or os.environ.get(ENV_MODEL)
    key = key or os.environ.get(ENV_KEY)
    if not url:
        raise BackendError(
            f"no server URL: pass --url or set {ENV_URL}, e.g. http://127.0.0.1:8080/v1 "
            "for llama.cpp's llama-server"
        )
    if not model:
        raise BackendError(
            f"no model: pass --model or set {ENV_MODEL} (llama.cpp accepts any name, "
            "ollama wants e.g. `qwen2.5vl:7b`)"
        )
    return OpenAIBackend(url, model, key, **options)
