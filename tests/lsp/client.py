"""A small LSP client for the tests: JSON-RPC with Content-Length framing over a subprocess."""

from __future__ import annotations

import json
import os
import queue
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
LIBRARY = ROOT / "hierarchies"
TIMEOUT = 20.0


class ServerError(Exception):
    """The server answered a request with an error."""

    def __init__(self, error: dict[str, Any]) -> None:
        super().__init__(error.get("message"))
        self.code = error.get("code")
        self.message = error.get("message")


def encode(message: dict[str, Any]) -> bytes:
    """One framed JSON-RPC message."""
    body = json.dumps(message).encode("utf-8")
    return b"Content-Length: " + str(len(body)).encode("ascii") + b"\r\n\r\n" + body


def read_message(stream: Any) -> dict[str, Any] | None:
    """The next framed message from `stream`, or None at its end."""
    length = None
    while True:
        line = stream.readline()
        if not line:
            return None
        line = line.strip()
        if not line:
            break
        name, _, value = line.decode("ascii").partition(":")
        if name.lower() == "content-length":
            length = int(value)
    if length is None:
        raise ValueError("a message without Content-Length")
    body = stream.read(length)
    return json.loads(body.decode("utf-8"))


def uri_of(path: Path) -> str:
    return path.resolve().as_uri()


class Client:
    """The real server as a subprocess, driven message by message."""

    def __init__(self, args: list[str] | None = None) -> None:
        env = dict(os.environ)
        env.pop("NO_COLOR", None)
        self.process = subprocess.Popen(
            args or [sys.executable, "-m", "automa_dsl.cli", "lsp", "--stdio"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            cwd=ROOT,
            env=env,
        )
        self.next_id = 0
        self.responses: dict[int, dict[str, Any]] = {}
        self.notifications: queue.Queue[dict[str, Any]] = queue.Queue()
        self.diagnostics: dict[str, list[dict[str, Any]]] = {}
        self.diagnostic_versions: dict[str, int | None] = {}
        self.condition = threading.Condition()
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()
        self.stderr_lines: list[bytes] = []
        self.stderr_reader = threading.Thread(target=self._read_stderr, daemon=True)
        self.stderr_reader.start()

    # --- the wire ------------------------------------------------------------

    def _read(self) -> None:
        assert self.process.stdout is not None
        while True:
            message = read_message(self.process.stdout)
            if message is None:
                break
            with self.condition:
                if "id" in message and "method" not in message:
                    self.responses[message["id"]] = message
                elif "id" in message:
                    # A request from the server (e.g. registering a capability): say yes.
                    self.send({"jsonrpc": "2.0", "id": message["id"], "result": None})
                else:
                    if message.get("method") == "textDocument/publishDiagnostics":
                        params = message["params"]
                        self.diagnostics[params["uri"]] = params["diagnostics"]
                        self.diagnostic_versions[params["uri"]] = params.get("version")
                    self.notifications.put(message)
                self.condition.notify_all()

    def _read_stderr(self) -> None:
        assert self.process.stderr is not None
        for line in self.process.stderr:
            self.stderr_lines.append(line)

    def send(self, message: dict[str, Any]) -> None:
        assert self.process.stdin is not None
        self.process.stdin.write(encode(message))
        self.process.stdin.flush()

    def notify(self, method: str, params: Any) -> None:
        self.send({"jsonrpc": "2.0", "method": method, "params": params})

    def request_async(self, method: str, params: Any) -> int:
        self.next_id += 1
        self.send({"jsonrpc": "2.0", "id": self.next_id, "method": method, "params": params})
        return self.next_id

    def wait_response(self, request_id: int, timeout: float = TIMEOUT) -> dict[str, Any]:
        deadline = time.monotonic() + timeout
        with self.condition:
            while request_id not in self.responses:
                left = deadline - time.monotonic()
                if left <= 0 or self.process.poll() is not None:
                    raise TimeoutError(f"no answer to request {request_id}: {self.stderr()}")
                self.condition.wait(min(left, 0.5))
            return self.responses.pop(request_id)

    def request(self, method: str, params: Any, timeout: float = TIMEOUT) -> Any:
        """Send a request and return its result; raise ServerError for an error answer."""
        response = self.wait_response(self.request_async(method, params), timeout)
        if "error" in response:
            raise ServerError(response["error"])
        return response.get("result")

    def stderr(self) -> str:
        return b"".join(self.stderr_lines).decode("utf-8", errors="replace")[-3000:]

    # --- the protocol ----------------------------------------------------------

    def initialize(self, capabilities: dict[str, Any] | None = None) -> dict[str, Any]:
        result = self.request(
            "initialize",
            {
                "processId": os.getpid(),
                "rootUri": uri_of(ROOT),
                "capabilities": capabilities if capabilities is not None else {},
            },
        )
        self.notify("initialized", {})
        return result

    def open(self, uri: str, text: str, version: int = 1) -> list[dict[str, Any]]:
        """Open a document and return the diagnostics published for it."""
        self.notify(
            "textDocument/didOpen",
            {"textDocument": {"uri": uri, "languageId": "hier", "version": version, "text": text}},
        )
        return self.wait_diagnostics(uri, version)

    def change(
        self, uri: str, version: int, changes: list[dict[str, Any]], wait: bool = True
    ) -> list[dict[str, Any]] | None:
        self.notify(
            "textDocument/didChange",
            {"textDocument": {"uri": uri, "version": version}, "contentChanges": changes},
        )
        return self.wait_diagnostics(uri, version) if wait else None

    def wait_diagnostics(
        self, uri: str, version: int | None, timeout: float = TIMEOUT
    ) -> list[dict[str, Any]]:
        deadline = time.monotonic() + timeout
        with self.condition:
            while self.diagnostic_versions.get(uri, -1) != version or uri not in self.diagnostics:
                left = deadline - time.monotonic()
                if left <= 0 or self.process.poll() is not None:
                    raise TimeoutError(f"no diagnostics for {uri} v{version}: {self.stderr()}")
                self.condition.wait(min(left, 0.5))
            return self.diagnostics[uri]

    def at(self, method: str, uri: str, line: int, character: int, **extra: Any) -> Any:
        params = {"textDocument": {"uri": uri}, "position": {"line": line, "character": character}}
        params.update(extra)
        return self.request(method, params)

    def shutdown(self, timeout: float = TIMEOUT) -> int:
        """shutdown, then exit; the server's exit status."""
        self.request("shutdown", None)
        self.notify("exit", None)
        return self.process.wait(timeout)

    def kill(self) -> None:
        if self.process.poll() is None:
            self.process.kill()
            self.process.wait(TIMEOUT)
        for stream in (self.process.stdin, self.process.stdout, self.process.stderr):
            if stream is not None:
                try:
                    stream.close()
                except OSError:
                    pass


def position_of(text: str, offset: int) -> dict[str, int]:
    """The LSP position (UTF-16 columns; lines broken at \\r\\n, \\r and \\n) of an offset.

    An offset between the two characters of a `\\r\\n` is the end of its line."""
    if 0 < offset < len(text) and text[offset - 1 : offset + 1] == "\r\n":
        offset -= 1
    line = 0
    line_start = 0
    index = 0
    while index < offset:
        char = text[index]
        if char == "\r" and index + 1 < len(text) and text[index + 1] == "\n":
            index += 2
            line += 1
            line_start = index
            continue
        if char in "\r\n":
            line += 1
            line_start = index + 1
        index += 1
    prefix = text[line_start:offset]
    return {"line": line, "character": len(prefix.encode("utf-16-le")) // 2}


def find(text: str, needle: str, occurrence: int = 1, shift: int = 0) -> dict[str, int]:
    """The LSP position of the n-th `needle` in `text` (plus `shift` characters)."""
    index = -1
    for _ in range(occurrence):
        index = text.index(needle, index + 1)
    return position_of(text, index + shift)


def offset_at(text: str, position: dict[str, int]) -> int:
    """The offset of an LSP position (UTF-16 columns) in `text`; the inverse of position_of."""
    starts = [0]
    index = 0
    while index < len(text):
        if text.startswith("\r\n", index):
            index += 2
            starts.append(index)
            continue
        if text[index] in "\r\n":
            starts.append(index + 1)
        index += 1
    line = position["line"]
    assert 0 <= line < len(starts), position
    start = starts[line]
    units = 0
    index = start
    while units < position["character"]:
        units += 2 if ord(text[index]) > 0xFFFF else 1
        index += 1
    return index
