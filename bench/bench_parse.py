"""Benchmark the front end on a generated 1,000-module hierarchy: ms per file for each stage.

Run: .venv/bin/python bench/bench_parse.py [--modules 1000] [--repeats 7]
Prints a table and writes bench/results/parse.json. The reference row parses the same text
with lark's own contextual lexer into a plain lark tree, side by side in the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import random
import statistics
import sys
import time
from collections.abc import Callable
from importlib import resources
from pathlib import Path

from lark import Lark

from automa_dsl.builder import build
from automa_dsl.checker import check
from automa_dsl.files import atomic_write_text
from automa_dsl.formatter import format_text
from automa_dsl.loader import analyse_text
from automa_dsl.syntax import parse

RESULTS = Path(__file__).resolve().parent / "results" / "parse.json"


def generate(modules: int, seed: int = 0) -> str:
    """A valid hierarchy with `modules` modules of every type, with comments and doc strings."""
    rng = random.Random(seed)
    lines = [
        f"# A generated hierarchy of {modules} modules for the parse benchmark.",
        "hierarchy generated {",
        "  version 1",
        '  instruction "{task} the {object} next to the {place}"',
        "",
        "  input Lang  : text(tokens=16)",
        "  input Image : image(128, patch=16)  # 64 patch tokens",
        "  input EE    : vector(7)",
        "",
    ]
    categories: list[str] = []
    earlier: list[str] = ["Lang", "EE"]
    slots = ["task", "object", "place"]
    for index in range(modules - 1):
        name = f"M{index}"
        kind = ("category", "point2d", "vector", "latent")[index % 4]
        if kind == "category" or not categories:
            classes = ", ".join(f"c{k}" for k in range(rng.randint(2, 5)))
            label = f"slot({slots[index % 3]})" if index < 3 else f'ask("which class is {name}?")'
            line = f"  module {name} : category({classes}) <- Lang@label ~ {label}"
            categories.append(name)
        elif kind == "point2d":
            target = rng.choice(categories)
            line = f"  module {name} : point2d <- Image@label, {target} ~ detect({target})"
        else:
            sources = ", ".join(rng.sample(earlier, min(len(earlier), rng.randint(1, 3))))
            label = f" ~ field(key_{index})" if kind == "vector" else ""
            line = f"  module {name} : {'vector(3)' if kind == 'vector' else 'latent'} <- {sources}"
            line += label
        if index % 10 == 0:
            line += "  # every tenth module has a comment"
        lines.append(line)
        if index % 25 == 0:
            lines.append(f'    "Module {name}: a doc string, as an LLM writes its rationale."')
        earlier.append(name)
    lines.append(f"  module CTRL : action(7, horizon=4) <- {', '.join(earlier[-3:])} ~ action")
    lines += ["", "  output CTRL", "}", ""]
    return "\n".join(lines)


def _lark_reference() -> Callable[[str], object]:
    grammar = resources.files("automa_dsl.grammars").joinpath("hier.lark").read_text("utf-8")
    parser = Lark(grammar, parser="lalr", lexer="contextual", propagate_positions=True)
    return parser.parse


def measure(run: Callable[[], object], repeats: int) -> tuple[list[float], list[float]]:
    """Wall and CPU times in milliseconds, after one warm-up run.

    On a shared machine the wall time includes waiting for a core; the CPU time of this
    process does not, so it is the better estimate of the speed on an idle machine.
    """
    run()
    wall, cpu = [], []
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        run()
        wall.append((time.perf_counter() - start) * 1000)
        cpu.append((time.process_time() - start_cpu) * 1000)
    return wall, cpu


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark, print the table and write the JSON results."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--modules", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)

    text = generate(args.modules)
    parsed = parse(text)
    assert parsed.document is not None, parsed.diagnostics
    built = build(parsed.document)
    assert built.hierarchy is not None, built.diagnostics
    analysis = analyse_text(text)
    assert analysis.ok, analysis.errors[:3]
    reference = _lark_reference()

    stages: list[tuple[str, Callable[[], object]]] = [
        ("parse: text -> syntax tree", lambda: parse(text)),
        ("build: syntax tree -> typed hierarchy", lambda: build(parsed.document)),  # type: ignore[arg-type]
        ("check: every rule of section 4", lambda: check(built.hierarchy, built.source_map)),  # type: ignore[arg-type]
        ("parse + check (analyse_text)", lambda: analyse_text(text)),
        ("fmt (format_text, comments kept)", lambda: format_text(text)),
        ("reference: lark lexer + lark tree only", lambda: reference(text)),
    ]
    results = {}
    print(
        f"{args.modules} modules, {len(text):,} bytes, {text.count(chr(10)):,} lines; "
        f"{args.repeats} repeats after a warm-up"
    )
    print(
        f"{'stage (ms per file)':<42} {'wall min':>9} {'median':>8} {'max':>8} {'CPU median':>11}"
    )
    for name, run in stages:
        wall, cpu = measure(run, args.repeats)
        results[name] = {
            "min_ms": round(min(wall), 1),
            "median_ms": round(statistics.median(wall), 1),
            "max_ms": round(max(wall), 1),
            "cpu_median_ms": round(statistics.median(cpu), 1),
        }
        row = results[name]
        print(
            f"{name:<42} {row['min_ms']:>9} {row['median_ms']:>8} {row['max_ms']:>8} "
            f"{row['cpu_median_ms']:>11}"
        )
    ratio = results["reference: lark lexer + lark tree only"]["median_ms"] / max(
        results["parse: text -> syntax tree"]["median_ms"], 1e-9
    )
    print(f"parse vs the lark reference (median, same run): {ratio:.2f}x faster")
    report = {
        "benchmark": "parse",
        "modules": args.modules,
        "bytes": len(text),
        "lines": text.count("\n"),
        "repeats": args.repeats,
        "stages": results,
        "parse_speedup_over_lark_reference": round(ratio, 2),
        "python": platform.python_version(),
        "cpus": os.cpu_count(),
        "load_average": [round(x, 2) for x in os.getloadavg()],
    }
    atomic_write_text(args.out, json.dumps(report, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
