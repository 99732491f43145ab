"""Benchmark the language server: per-request latency on the library's files, over stdio.

Run: .venv/bin/python bench/bench_lsp.py [--repeats 30]
Starts `automa lsp --stdio` as a subprocess and drives it as an editor would (JSON-RPC with
Content-Length framing), so each number is the whole round trip: framing, JSON, the
analysis and the answer. didOpen and didChange are timed until their diagnostics arrive.
Prints a table (ms; median, p95 and max over every file and repeat) and writes
bench/results/lsp.json. The budget is 100 ms for every request; the process's start-up
(imports, the parser's tables) is reported on its own line and is not a request.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from automa_dsl.files import atomic_write_text  # noqa: E402
from tests.lsp.client import Client, find, position_of  # noqa: E402

RESULTS = ROOT / "bench" / "results" / "lsp.json"
BUDGET_MS = 100.0
CAPABILITIES = {
    "textDocument": {
        "rename": {"prepareSupport": True},
        "completion": {"completionItem": {"snippetSupport": True}},
    }
}


def _requests(text: str, uri: str) -> dict[str, tuple[str, dict]]:
    """One request of each kind for a file, at places every library file has."""
    output = text[text.index("output ") + len("output ") :].split()[0]
    on_output = find(text, f"output {output}", 1, len("output ") + 1)
    source = find(text, "<- ", 1, len("<- "))
    document = {"uri": uri}
    return {
        "completion": ("textDocument/completion", {"textDocument": document, "position": source}),
        "hover": ("textDocument/hover", {"textDocument": document, "position": on_output}),
        "definition": (
            "textDocument/definition",
            {"textDocument": document, "position": on_output},
        ),
        "references": (
            "textDocument/references",
            {
                "textDocument": document,
                "position": on_output,
                "context": {"includeDeclaration": True},
            },
        ),
        "prepareRename": (
            "textDocument/prepareRename",
            {"textDocument": document, "position": on_output},
        ),
        "rename": (
            "textDocument/rename",
            {"textDocument": document, "position": on_output, "newName": "Renamed"},
        ),
        "formatting": (
            "textDocument/formatting",
            {"textDocument": document, "options": {"tabSize": 2, "insertSpaces": True}},
        ),
        "documentSymbol": ("textDocument/documentSymbol", {"textDocument": document}),
    }


def _timed(action: Callable[[], object]) -> float:
    start = time.perf_counter()
    action()
    return (time.perf_counter() - start) * 1000


def run(repeats: int, files: list[Path]) -> tuple[float, dict[str, dict[str, list[float]]]]:
    """Milliseconds from the start of the process to the answer to `initialize`, and
    milliseconds per request kind, per file."""
    times: dict[str, dict[str, list[float]]] = {}
    started = time.perf_counter()
    client = Client()
    try:
        client.initialize(CAPABILITIES)
        startup = (time.perf_counter() - started) * 1000
        version = 0
        for path in files:
            text = path.read_text()
            per_file: dict[str, list[float]] = {}
            times[path.name] = per_file
            for repeat in range(repeats):
                uri = f"file:///bench/{repeat}/{path.name}"
                version += 1
                per_file.setdefault("didOpen", []).append(
                    _timed(lambda: client.open(uri, text, version))  # noqa: B023
                )
                # Alternately add and remove a space at the end of the first item line.
                place = text.index("\n", text.index("version") if "version" in text else 0)
                space = {"start": position_of(text, place), "end": position_of(text, place)}
                for edit in ({"range": space, "text": " "}, None):
                    if edit is None:
                        end = dict(space["end"])
                        end["character"] += 1
                        edit = {"range": {"start": space["start"], "end": end}, "text": ""}
                    version += 1
                    per_file.setdefault("didChange", []).append(
                        _timed(lambda: client.change(uri, version, [edit]))  # noqa: B023
                    )
                for kind, (method, params) in _requests(text, uri).items():
                    per_file.setdefault(kind, []).append(
                        _timed(lambda: client.request(method, params))  # noqa: B023
                    )
                client.notify("textDocument/didClose", {"textDocument": {"uri": uri}})
        client.shutdown()
    finally:
        client.kill()
    return startup, times


def _p95(values: list[float]) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, round(0.95 * (len(ordered) - 1)))]


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark, print the table and write the JSON results."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=30, help="rounds per file (default 30)")
    parser.add_argument("--out", type=Path, default=RESULTS, help="the JSON results file")
    args = parser.parse_args(argv)
    files = sorted((ROOT / "hierarchies").glob("*.hier"))
    startup, times = run(args.repeats, files)
    kinds = list(next(iter(times.values())))
    rows = []
    print(f"{'request':<15} {'median':>8} {'p95':>8} {'max':>8}  slowest file")
    for kind in kinds:
        values = [v for per_file in times.values() for v in per_file[kind]]
        slowest = max(times, key=lambda name: max(times[name][kind]))
        row = {
            "request": kind,
            "median_ms": round(statistics.median(values), 3),
            "p95_ms": round(_p95(values), 3),
            "max_ms": round(max(values), 3),
            "slowest_file": slowest,
            "samples": len(values),
        }
        rows.append(row)
        print(
            f"{kind:<15} {row['median_ms']:>8.2f} {row['p95_ms']:>8.2f} {row['max_ms']:>8.2f}"
            f"  {slowest}"
        )
    worst = max(row["max_ms"] for row in rows)
    within = worst < BUDGET_MS
    print(
        f"slowest answer {worst:.1f} ms: "
        f"{'within' if within else 'over'} the {BUDGET_MS:.0f} ms budget"
    )
    report = {
        "benchmark": "lsp",
        "files": [path.name for path in files],
        "repeats": args.repeats,
        "budget_ms": BUDGET_MS,
        "within_budget": within,
        "startup_ms": round(startup, 1),
        "requests": rows,
        "per_file_max_ms": {
            name: {kind: round(max(values), 3) for kind, values in per_file.items()}
            for name, per_file in times.items()
        },
        "machine": {
            "python": platform.python_version(),
            "platform": platform.platform(),
            "cpus": os.cpu_count(),
            "load_average_1min": round(os.getloadavg()[0], 2),
        },
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, json.dumps(report, indent=2) + "\n")
    print(f"start-up (process start to the answer to initialize, once): {startup:.0f} ms")
    print(f"wrote {args.out}")
    return 0 if within else 1


if __name__ == "__main__":
    sys.exit(main())
