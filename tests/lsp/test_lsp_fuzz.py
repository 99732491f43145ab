"""Random edits of library files, sent as didChange: the server stays up, in step, and answers."""

from __future__ import annotations

import random

from automa_dsl import analyse_text

from .client import LIBRARY, Client, ServerError, position_of
from .support import expected, published

SEED = 20260612
FILES = ["stack_dist.hier", "sort.hier", "tabletop.hier", "h1.hier"]
EDITS_PER_FILE = 100
BATCH = 20
SNIPPETS = [
    "module",
    "input",
    "output",
    "reuse",
    "from",
    "hierarchy",
    "freeze",
    " <- ",
    ", ",
    ",",
    "~ detect(",
    "~ slot(",
    "~",
    "@label",
    "@",
    ":",
    " : ",
    "(",
    ")",
    "{",
    "}",
    '"',
    '\\"',
    "#",
    "# note",
    "\n",
    "\r\n",
    "\r",
    "\t",
    "é",
    "🦾",
    "名前",
    "X",
    "Top",
    "Image",
    "->",
    "reuse from stack {\n",
    "  ",
    "0",
    "7",
    "999999999999",
    "\\",
    "category(a, b)",
    "point2d",
    "action(7, horizon=0)",
    "image(64, patch=7)",
    "text(tokens=",
    " module A : latent <- A\n",
]
REQUESTS = [
    "textDocument/hover",
    "textDocument/completion",
    "textDocument/definition",
    "textDocument/references",
    "textDocument/prepareRename",
    "textDocument/rename",
    "textDocument/formatting",
    "textDocument/documentSymbol",
]


def _offset(rng: random.Random, text: str) -> int:
    offset = rng.randint(0, len(text))
    # LSP has no position between the two characters of a `\r\n`.
    if 0 < offset < len(text) and text[offset - 1 : offset + 1] == "\r\n":
        offset -= 1
    return offset


def _edit(rng: random.Random, text: str) -> tuple[str, dict]:
    """One random change, as the new text and the LSP change that makes it."""
    if rng.random() < 0.02:
        other = (LIBRARY / rng.choice(FILES)).read_text()
        return other, {"text": other}
    start = _offset(rng, text)
    end = start
    roll = rng.random()
    if roll < 0.45:  # delete or replace a few characters
        end = min(len(text), start + rng.randint(1, 12))
        if 0 < end < len(text) and text[end - 1 : end + 1] == "\r\n":
            end -= 1
    new = "" if roll < 0.2 else rng.choice(SNIPPETS)
    if roll > 0.9 and text:  # move a line elsewhere
        lines = text.split("\n")
        new = rng.choice(lines) + "\n"
    change = {
        "range": {"start": position_of(text, start), "end": position_of(text, end)},
        "text": new,
    }
    return text[:start] + new + text[end:], change


def _request(client: Client, rng: random.Random, uri: str, text: str) -> None:
    method = rng.choice(REQUESTS)
    params: dict = {"textDocument": {"uri": uri}}
    if method == "textDocument/formatting":
        params["options"] = {"tabSize": 2, "insertSpaces": True}
    elif method != "textDocument/documentSymbol":
        params["position"] = position_of(text, _offset(rng, text))
    if method == "textDocument/references":
        params["context"] = {"includeDeclaration": True}
    if method == "textDocument/rename":
        params["newName"] = rng.choice(["Renamed", "module", "9x"])
    try:
        client.request(method, params)
    except ServerError as error:
        # Only a refused rename is an error answer; anything else would be a bug.
        assert method == "textDocument/rename", (method, error.message)
        assert error.code == -32602


def test_random_edits_keep_the_server_up_and_in_step(server: Client) -> None:
    rng = random.Random(SEED)
    version = 0
    for name in FILES:
        uri = f"file:///tmp/automa-lsp-fuzz/{name}"
        text = (LIBRARY / name).read_text()
        version += 1
        server.open(uri, text, version)
        for batch in range(EDITS_PER_FILE // BATCH):
            for _ in range(BATCH):
                changes = []
                for _ in range(1 if rng.random() < 0.8 else 3):
                    text, change = _edit(rng, text)
                    changes.append(change)
                version += 1
                server.change(uri, version, changes, wait=False)
            found = server.wait_diagnostics(uri, version)
            assert published(found) == expected(text, analyse_text(text).diagnostics), (
                name,
                batch,
                text,
            )
            for _ in range(3):
                _request(server, rng, uri, text)
    assert server.process.poll() is None
