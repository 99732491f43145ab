"""Fuzzing: mutated library files must end as a hierarchy or as diagnostics, never a crash."""

from __future__ import annotations

import random
import re
from collections.abc import Callable, Iterator

import pytest

from automa_dsl import Hierarchy, HierError, load
from automa_dsl.diagnostics import Diagnostic, render
from automa_dsl.formatter import format_text
from automa_dsl.syntax import MAX_SOURCE_BYTES

from .support import LIBRARY

SEED = 20260611
MUTANTS = 10_000

_CHUNK = re.compile(
    rb'\s+|#[^\n]*|"(?:[^"\\\n]|\\.)*"|[A-Za-z_][A-Za-z0-9_]*|[0-9]+|<-|->|.', re.DOTALL
)
_CODE = re.compile(r"[EW]\d{3}\Z")
_WORDS = [b"module", b"input", b"reuse", b"from", b"output", b"hierarchy", b"freeze", b"@label"]
_INVALID_UTF8 = [b"\xff", b"\xc3", b"\xed\xa0\x80", b"\xf4\x90\x80\x80", b"\xe2\x82", b"\x80"]

Mutation = Callable[[random.Random, bytes], bytes]


def _chunks(data: bytes) -> list[bytes]:
    return _CHUNK.findall(data)


def _solid(chunks: list[bytes]) -> list[int]:
    return [i for i, chunk in enumerate(chunks) if not chunk.isspace()] or [0]


def delete_token(rng: random.Random, data: bytes) -> bytes:
    chunks = _chunks(data)
    del chunks[rng.choice(_solid(chunks))]
    return b"".join(chunks)


def duplicate_token(rng: random.Random, data: bytes) -> bytes:
    chunks = _chunks(data)
    index = rng.choice(_solid(chunks))
    chunks.insert(index, chunks[index] + rng.choice([b" ", b"", b"\n"]))
    return b"".join(chunks)


def swap_tokens(rng: random.Random, data: bytes) -> bytes:
    chunks = _chunks(data)
    solid = _solid(chunks)
    first, second = rng.choice(solid), rng.choice(solid)
    chunks[first], chunks[second] = chunks[second], chunks[first]
    return b"".join(chunks)


def delete_bytes(rng: random.Random, data: bytes) -> bytes:
    start = rng.randrange(len(data) or 1)
    return data[:start] + data[start + rng.randint(1, 8) :]


def duplicate_bytes(rng: random.Random, data: bytes) -> bytes:
    start = rng.randrange(len(data) or 1)
    piece = data[start : start + rng.randint(1, 16)]
    return data[:start] + piece + data[start:]


def swap_bytes(rng: random.Random, data: bytes) -> bytes:
    if len(data) < 2:
        return data
    buffer = bytearray(data)
    first, second = rng.randrange(len(buffer)), rng.randrange(len(buffer))
    buffer[first], buffer[second] = buffer[second], buffer[first]
    return bytes(buffer)


def insert_random_bytes(rng: random.Random, data: bytes) -> bytes:
    at = rng.randrange(len(data) + 1)
    return data[:at] + bytes(rng.randrange(256) for _ in range(rng.randint(1, 4))) + data[at:]


def insert_invalid_utf8(rng: random.Random, data: bytes) -> bytes:
    at = rng.randrange(len(data) + 1)
    return data[:at] + rng.choice(_INVALID_UTF8) + data[at:]


def insert_word(rng: random.Random, data: bytes) -> bytes:
    at = rng.randrange(len(data) + 1)
    return data[:at] + rng.choice(_WORDS) + data[at:]


def truncate(rng: random.Random, data: bytes) -> bytes:
    return data[: rng.randrange(len(data) + 1)]


MUTATIONS: list[Mutation] = [
    delete_token,
    duplicate_token,
    swap_tokens,
    delete_bytes,
    duplicate_bytes,
    swap_bytes,
    insert_random_bytes,
    insert_invalid_utf8,
    insert_word,
    truncate,
]


def mutants(rng: random.Random, sources: list[bytes], count: int) -> Iterator[bytes]:
    """`count` inputs, each a library file with one to four random mutations."""
    for _ in range(count):
        data = rng.choice(sources)
        for _ in range(rng.randint(1, 4)):
            if data:
                data = rng.choice(MUTATIONS)(rng, data)
        yield data


def assert_ends_well(data: bytes) -> Hierarchy | list[Diagnostic]:
    """Load `data`: a hierarchy (that formats and loads back to itself), or clean diagnostics."""
    text = data.decode("utf-8-sig", errors="replace")
    try:
        hierarchy = load(data)
    except HierError as error:
        assert error.diagnostics
        for diagnostic in error.diagnostics:
            assert _CODE.match(diagnostic.code), diagnostic
            assert diagnostic.severity in ("error", "warning")
            assert diagnostic.line >= 1 and diagnostic.column >= 1
            assert "\n" not in diagnostic.message and "\n" not in (diagnostic.hint or "")
            render(diagnostic, text)
        assert error.errors
        return error.diagnostics
    assert isinstance(hierarchy, Hierarchy)
    assert load(format_text(text)) == hierarchy
    return hierarchy


def test_ten_thousand_mutants_end_as_a_hierarchy_or_diagnostics() -> None:
    sources = [path.read_bytes() for path in sorted(LIBRARY.glob("*.hier"))]
    rng = random.Random(SEED)
    outcomes = [assert_ends_well(data) for data in mutants(rng, sources, MUTANTS)]
    valid = sum(isinstance(outcome, Hierarchy) for outcome in outcomes)
    # Both ends are exercised: some mutants stay valid (a swapped comment), most do not.
    assert 0 < valid < MUTANTS // 2
    codes = {d.code for outcome in outcomes if isinstance(outcome, list) for d in outcome}
    assert {"E001", "E102", "E101"} <= codes


def _library_file(name: str) -> str:
    return (LIBRARY / f"{name}.hier").read_text("utf-8")


def _padded_with_comments(size: int) -> bytes:
    text = _library_file("stack_dist")
    line = "# " + "x" * 76 + "\n"
    return (text + line * ((size - len(text)) // len(line))).encode("utf-8")


def _many_modules(size: int) -> bytes:
    head, tail = _library_file("lift").rsplit("  output CTRL", 1)
    lines = []
    total = len(head)
    while total < size - 200:
        line = f"  module M{len(lines)} : vector(3) <- EE ~ field(key{len(lines)})  # extra\n"
        lines.append(line)
        total += len(line)
    return (head + "".join(lines) + "  output CTRL" + tail).encode("utf-8")


EXTREMES: dict[str, Callable[[], bytes]] = {
    "1 MB of comments": lambda: _padded_with_comments(1_000_000),
    "a 1 MB doc string": lambda: (
        _library_file("lift")
        .replace('"Finds the red cube', '"' + "y" * 1_000_000 + " Finds the red cube")
        .encode("utf-8")
    ),
    "over the size limit": lambda: _padded_with_comments(MAX_SOURCE_BYTES + 100),
    "1 MB of random bytes": lambda: random.Random(SEED).randbytes(1_000_000),
    "1 MB of one name": lambda: b"a" * 1_000_000,
    "1 MB of newlines": lambda: b"\n" * 1_000_000,
    "10,000 parentheses": lambda: (
        _library_file("lift")
        .replace("category(red)", "category" + "(" * 10_000 + "red" + ")" * 10_000)
        .encode("utf-8")
    ),
    "10,000 braces": lambda: b"hierarchy deep " + b"{" * 10_000 + b"}" * 10_000,
    "10,000 arrows": lambda: _library_file("lift").replace("<- EE", "<-" * 10_000).encode(),
    "a 10,000-source module": lambda: (
        _library_file("lift")
        .replace("<- EE ", "<- " + ", ".join(["EE"] * 10_000) + " ")
        .encode("utf-8")
    ),
    "a 10,000-digit number": lambda: (
        _library_file("lift")
        .replace("vector(7)     <-", "vector(" + "9" * 10_000 + ") <-")
        .encode("utf-8")
    ),
    "250 KB of modules": lambda: _many_modules(250_000),
}


@pytest.mark.parametrize("name", list(EXTREMES))
def test_extreme_input_ends_as_a_hierarchy_or_diagnostics(name: str) -> None:
    outcome = assert_ends_well(EXTREMES[name]())
    if name == "over the size limit":
        assert isinstance(outcome, list) and "limit" in outcome[0].message


@pytest.mark.slow
def test_one_megabyte_of_modules_parses() -> None:
    assert isinstance(assert_ends_well(_many_modules(1_000_000)), Hierarchy)
