"""Design rules the prompt states beyond the language's own checks."""

from __future__ import annotations

from automa_dsl.builder import SourceMap
from automa_dsl.diagnostics import Diagnostic
from automa_dsl.formatter import format_label
from automa_dsl.model import Hierarchy, Module

# Not a language code: `automa check` accepts such files, `automa design` asks for better.
DUPLICATE_PAIR = "D001"


def _signature(module: Module) -> tuple[frozenset[tuple[str, str | None]], str]:
    sources = frozenset((source.name, source.focus) for source in module.sources)
    label = format_label(module.label) if module.label is not None else f"none:{module.type.kind}"
    return sources, label


def design_rules(hierarchy: Hierarchy, source_map: SourceMap | None = None) -> list[Diagnostic]:
    """No two modules share the same (input, output) pair: same sources and same label."""
    spans = source_map or SourceMap()
    first: dict[tuple[frozenset[tuple[str, str | None]], str], str] = {}
    found = []
    for index, module in enumerate(hierarchy.modules):
        key = _signature(module)
        if not module.sources:
            continue
        if key in first:
            label = format_label(module.label) if module.label is not None else "no label"
            found.append(
                Diagnostic(
                    DUPLICATE_PAIR,
                    f"modules `{first[key]}` and `{module.name}` share the same (input, output) "
                    f"pair: the same sources and {label}",
                    spans.get("module", index, "name"),
                    hint=f"drop `{module.name}`, or give it other sources or another label",
                )
            )
        else:
            first[key] = module.name
    return found
