"""Hierarchies as JSON, both ways, and the JSON Schema for structured LLM output."""

from __future__ import annotations

import json

from pydantic import ValidationError
from pydantic_core import ErrorDetails

from automa_dsl.checker import check
from automa_dsl.diagnostics import Diagnostic, HierError
from automa_dsl.model import Hierarchy

MAX_JSON_BYTES = 1 << 20


def to_json(hierarchy: Hierarchy) -> str:
    """A hierarchy as indented JSON (the form `automa import` reads back)."""
    return hierarchy.model_dump_json(indent=2, exclude_defaults=False)


def json_schema() -> dict[str, object]:
    """The JSON Schema of a hierarchy."""
    schema = Hierarchy.model_json_schema()
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["title"] = "automa hierarchy"
    return schema


def _location(error: ErrorDetails) -> str:
    return ".".join(str(part) for part in error["loc"]) or "(top level)"


def from_json(text: str | bytes, file: str | None = None) -> Hierarchy:
    """Read and check a hierarchy from JSON; raise HierError with diagnostics."""
    if len(text) > MAX_JSON_BYTES:
        raise HierError(
            [Diagnostic("E001", f"the JSON is over {MAX_JSON_BYTES:,} bytes", file=file)]
        )
    try:
        data = json.loads(text)
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        line = getattr(error, "lineno", 1)
        column = getattr(error, "colno", 1)
        from automa_dsl.diagnostics import Span

        message = getattr(error, "msg", str(error))
        raise HierError(
            [
                Diagnostic(
                    "E001",
                    f"not valid JSON: {message}",
                    Span.point(line, column),
                    file=file,
                    hint="`automa import` reads the JSON that `automa export --json` writes",
                )
            ]
        ) from None
    try:
        hierarchy = Hierarchy.model_validate(data)
    except ValidationError as error:
        diagnostics = [
            Diagnostic(
                "E001",
                f"at `{_location(item)}`: {item['msg']}",
                file=file,
                hint="see `automa schema` for the expected shape",
            )
            for item in error.errors()[:20]
        ]
        raise HierError(diagnostics) from None
    found = [d.with_file(file) for d in check(hierarchy)]
    if any(d.severity == "error" for d in found):
        raise HierError(found)
    return hierarchy
