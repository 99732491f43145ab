"""Compiler and model benchmarks: compile time, training throughput, latency, peak memory.

- compile time of generated hierarchies of 10, 100 and 1,000 modules (parse and check,
  lower to a plan, write the plan's JSON);
- training throughput (samples/s) of the compiled model against a dense transformer of
  the same width, depth and tokens, measured interleaved in one run, as a ratio;
- inference latency at batch 1 (ms per control step, median and p99);
- peak memory (max RSS) of training and of inference, each in a fresh process.

Prints tables and writes bench/results/compiler.json.

    .venv/bin/python bench/bench_compiler.py [--threads 2] [--quick]
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import torch  # noqa: E402
from torch import nn  # noqa: E402

from automa_dsl.checker import analyse  # noqa: E402
from automa_dsl.files import atomic_write_text  # noqa: E402
from automa_dsl.loader import load  # noqa: E402
from compiler.batch import make_batch  # noqa: E402
from compiler.config import LossConfig, ModelConfig, TrainConfig  # noqa: E402
from compiler.encoders import build_encoder  # noqa: E402
from compiler.lower import lower  # noqa: E402
from compiler.model import Head, Named, build_model  # noqa: E402
from compiler.plan import Plan  # noqa: E402
from compiler.synthetic import generate  # noqa: E402
from compiler.training import Trainer  # noqa: E402

HIERARCHIES = {"synthetic": ROOT / "hierarchies" / "synthetic.hier"}


# --- compile time ---------------------------------------------------------------


def generated_hierarchy(modules: int, layers: int = 6) -> str:
    """A valid hierarchy: `modules - 1` modules over at most `layers` layers, then CTRL.

    Each module of the first layer reads one input; each later module reads up to three
    modules of the layer before, so the depth stays fixed as the hierarchy grows.
    """
    lines = [
        f"hierarchy generated_{modules} {{",
        '  instruction "pick the {object}"',
        "  input Lang  : text(tokens=16)",
        "  input Image : image(128, patch=16)",
        "  input EE    : vector(7)",
    ]
    count = modules - 1
    depth = max(1, min(layers, count))
    by_layer: list[list[str]] = [[] for _ in range(depth)]
    for index in range(count):
        layer = index * depth // count
        name = f"M{index:04d}"
        if layer == 0:
            sources = ("Lang", "Image", "EE")[index % 3]
        else:
            previous = by_layer[layer - 1]
            sources = ", ".join(
                dict.fromkeys(previous[(index + k) % len(previous)] for k in range(3))
            )
        kind = ("category(a, b, c)", "point2d", "vector(4)", "latent")[index % 4]
        lines.append(f"  module {name} : {kind} <- {sources}")
        by_layer[layer].append(name)
    lines.append(f"  module CTRL : action(7) <- {', '.join(by_layer[-1][:8])} ~ action")
    lines += ["  output CTRL", "}"]
    return "\n".join(lines) + "\n"


def time_compile(modules: int, repeats: int) -> dict[str, float]:
    """Median seconds of each compile stage for a generated hierarchy."""
    text = generated_hierarchy(modules)
    stages: dict[str, list[float]] = {"parse_and_check": [], "lower": [], "json": []}
    plan = None
    for _ in range(repeats):
        start = time.perf_counter()
        hierarchy = load(text)
        checked = analyse(hierarchy)
        stages["parse_and_check"].append(time.perf_counter() - start)
        start = time.perf_counter()
        plan = lower(checked, "hard")
        stages["lower"].append(time.perf_counter() - start)
        start = time.perf_counter()
        payload = plan.to_json()
        stages["json"].append(time.perf_counter() - start)
    assert plan is not None
    result = {stage: statistics.median(values) for stage, values in stages.items()}
    result.update(
        modules=modules, depth=plan.depth, tokens=plan.token_count, json_bytes=len(payload)
    )
    return result


# --- the dense transformer of the same width, depth and tokens ------------------------


class DenseTransformer(nn.Module):
    """Every token a query, FFN on every token: a standard pre-norm encoder over the plan's
    tokens (input tokens, then one slot per module) with the same encoders and heads."""

    def __init__(self, plan: Plan, config: ModelConfig) -> None:
        super().__init__()
        self.plan = plan
        self.inputs = Named({item.name: build_encoder(item, config) for item in plan.inputs})
        self.slots = nn.Parameter(torch.randn(len(plan.modules), config.width) * 0.02)
        self.layers = nn.ModuleList(
            nn.TransformerEncoderLayer(
                config.width,
                config.heads,
                config.hidden,
                dropout=0.0,
                activation="gelu",
                batch_first=True,
                norm_first=True,
            )
            for _ in range(max(1, plan.depth))
        )
        self.heads = Named({head.module: Head(config.width, head) for head in plan.heads})
        self.index = {m.name: i for i, m in enumerate(plan.modules)}

    def forward(self, inputs: dict) -> dict[str, torch.Tensor]:
        tokens = [self.inputs[item.name].encode(inputs[item.name])[0] for item in self.plan.inputs]
        batch = tokens[0].shape[0]
        hidden = torch.cat([*tokens, self.slots.expand(batch, -1, -1)], dim=1)
        for layer in self.layers:
            hidden = layer(hidden)
        slots = hidden[:, -len(self.plan.modules) :]
        return {m: self.heads[m](slots[:, self.index[m]]) for m in self.heads.keys()}


def _dense_step(model: DenseTransformer, optimizer: torch.optim.Optimizer, batch) -> None:  # noqa: ANN001
    output = model(batch.inputs)
    loss = nn.functional.l1_loss(output[model.plan.output], batch.labels[model.plan.output])
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()


def _setup(name: str, width: int, heads: int, batch_size: int):  # noqa: ANN202
    plan = lower(load(HIERARCHIES[name]), "hard")
    config = ModelConfig(width=width, heads=heads, text_encoder="learned", text_buckets=256)
    demos = generate(batch_size * 4, seed=0)
    batches = [
        make_batch(plan, demos, list(range(i, i + batch_size)))
        for i in range(0, batch_size * 4, batch_size)
    ]
    return plan, config, batches


def throughput(
    name: str, width: int, heads: int, batch_size: int, rounds: int, steps: int
) -> dict[str, object]:
    """Samples/s of training steps, modular against dense, interleaved round by round."""
    plan, config, batches = _setup(name, width, heads, batch_size)
    variants = {}
    action_only = LossConfig(hierarchy_weight=0.0, subtask_weight=0.0)
    modular = build_model(plan, config)
    variants["modular (action loss, SDPA)"] = Trainer(
        modular, TrainConfig(steps=10**6, batch_size=batch_size, loss=action_only)
    ).step
    full = build_model(plan, config)
    variants["modular (L_h + L_sub + action)"] = Trainer(
        full, TrainConfig(steps=10**6, batch_size=batch_size)
    ).step
    # Without a mask every layer reads every token: no columns are pruned.
    soft = build_model(lower(load(HIERARCHIES[name]), "soft"), config)
    variants["modular, soft mask (L_h + L_sub + action)"] = Trainer(
        soft, TrainConfig(steps=10**6, batch_size=batch_size)
    ).step
    dense = DenseTransformer(plan, config)
    dense_optimizer = torch.optim.AdamW(dense.parameters(), lr=3e-4)
    variants["dense transformer (action loss)"] = lambda b: _dense_step(dense, dense_optimizer, b)
    times: dict[str, list[float]] = {k: [] for k in variants}
    for step in variants.values():  # warm up
        for batch in batches[:2]:
            step(batch)
    for _ in range(rounds):
        for label, step in variants.items():
            start = time.perf_counter()
            for index in range(steps):
                step(batches[index % len(batches)])
            times[label].append(batch_size * steps / (time.perf_counter() - start))
    rates = {label: statistics.median(values) for label, values in times.items()}
    dense_rate = rates["dense transformer (action loss)"]
    parameters = {
        "modular": sum(p.numel() for p in modular.parameters()),
        "dense": sum(p.numel() for p in dense.parameters()),
    }
    return {
        "hierarchy": name,
        "tokens": plan.token_count,
        "depth": plan.depth,
        "width": width,
        "batch_size": batch_size,
        "samples_per_second": rates,
        "ratio_to_dense": {label: rate / dense_rate for label, rate in rates.items()},
        "parameters": parameters,
        "rounds": times,
    }


@torch.no_grad()
def latency(name: str, width: int, heads: int, calls: int) -> dict[str, dict[str, float]]:
    """Batch-1 inference latency (ms), modular and dense, calls interleaved."""
    plan, config, batches = _setup(name, width, heads, 1)
    modular = build_model(plan, config).eval()
    dense = DenseTransformer(plan, config).eval()
    runs = {"modular": modular, "dense transformer": dense}
    samples: dict[str, list[float]] = {k: [] for k in runs}
    for model in runs.values():
        for _ in range(10):
            model(batches[0].inputs)
    for call in range(calls):
        for label, model in runs.items():
            inputs = batches[call % len(batches)].inputs
            start = time.perf_counter()
            model(inputs)
            samples[label].append((time.perf_counter() - start) * 1000.0)
    return {
        label: {
            "median_ms": statistics.median(values),
            "p99_ms": sorted(values)[max(0, int(len(values) * 0.99) - 1)],
        }
        for label, values in samples.items()
    }


# --- peak memory, each in a fresh process ------------------------------------------


def child(kind: str, name: str, width: int, heads: int, batch_size: int, threads: int) -> None:
    """Run one workload and print its peak RSS in MB (the parent reads it)."""
    torch.set_num_threads(threads)
    baseline = _high_water_mb()
    plan, config, batches = _setup(
        name, width, heads, batch_size if kind.startswith("train") else 1
    )
    if kind == "train-modular":
        trainer = Trainer(build_model(plan, config), TrainConfig(steps=100, batch_size=batch_size))
        for index in range(10):
            trainer.step(batches[index % len(batches)])
    elif kind == "train-dense":
        dense = DenseTransformer(plan, config)
        optimizer = torch.optim.AdamW(dense.parameters(), lr=3e-4)
        for index in range(10):
            _dense_step(dense, optimizer, batches[index % len(batches)])
    else:
        model = build_model(plan, config).eval()
        with torch.no_grad():
            for _ in range(20):
                model(batches[0].inputs)
    print(json.dumps({"peak_mb": _high_water_mb(), "before_model_mb": baseline}))


def _high_water_mb() -> float:
    """Peak resident memory of this process in MB.

    VmHWM starts afresh at exec; getrusage's ru_maxrss would carry the parent's peak
    over a fork.
    """
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def peak_memory(name: str, width: int, heads: int, batch_size: int, threads: int) -> dict:
    """Peak RSS (MB) of each workload in a fresh interpreter."""
    results = {}
    for kind in ("train-modular", "train-dense", "infer-modular"):
        command = [
            sys.executable,
            __file__,
            "--child",
            kind,
            "--width",
            str(width),
            "--heads",
            str(heads),
            "--batch-size",
            str(batch_size),
            "--threads",
            str(threads),
        ]
        out = subprocess.run(command, capture_output=True, text=True, check=True).stdout
        results[kind] = json.loads(out.strip().splitlines()[-1])
    return results


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--width", type=int, default=128)
    parser.add_argument("--heads", type=int, default=4)
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--quick", action="store_true", help="fewer repeats, for a smoke run")
    parser.add_argument("--child", help=argparse.SUPPRESS)
    parser.add_argument("--out", default=str(ROOT / "bench" / "results" / "compiler.json"))
    args = parser.parse_args()
    if args.child:
        child(args.child, "synthetic", args.width, args.heads, args.batch_size, args.threads)
        return 0
    torch.set_num_threads(args.threads)
    report: dict[str, object] = {
        "benchmark": "compiler",
        "machine": {
            "python": platform.python_version(),
            "torch": torch.__version__,
            "threads": args.threads,
            "processor": platform.machine(),
        },
    }

    print("compile time (median seconds)")
    header = ("modules", "depth", "tokens", "parse+check", "lower", "json", "JSON MB")
    print(" ".join(f"{h:>{w}}" for h, w in zip(header, (8, 6, 7, 12, 9, 9, 8), strict=True)))
    compile_rows = []
    for modules in (10, 100, 1000):
        row = time_compile(modules, repeats=3 if args.quick else 7)
        compile_rows.append(row)
        print(
            f"{modules:>8} {row['depth']:>6} {row['tokens']:>7} {row['parse_and_check']:>12.4f} "
            f"{row['lower']:>9.4f} {row['json']:>9.4f} {row['json_bytes'] / 1e6:>8.2f}"
        )
    for stage in ("parse_and_check", "lower"):
        growth = compile_rows[2][stage] / compile_rows[1][stage]
        print(f"  {stage}: 1,000 modules take {growth:.1f}x the time of 100 (linear: 10x)")
    report["compile"] = compile_rows

    rounds, steps = (2, 3) if args.quick else (5, 10)
    result = throughput("synthetic", args.width, args.heads, args.batch_size, rounds, steps)
    print(
        f"\ntraining throughput, synthetic plan ({result['tokens']} tokens, "
        f"depth {result['depth']}, width {args.width}, batch {args.batch_size}, "
        f"{args.threads} threads; interleaved)"
    )
    for label, rate in result["samples_per_second"].items():  # type: ignore[union-attr]
        ratio = result["ratio_to_dense"][label]  # type: ignore[index]
        print(f"  {label:<44} {rate:>8.0f} samples/s   {ratio:>5.2f}x dense")
    report["throughput"] = result

    timings = latency("synthetic", args.width, args.heads, calls=100 if args.quick else 500)
    print("\ninference latency, batch 1 (ms per control step)")
    for label, values in timings.items():
        print(f"  {label:<20} median {values['median_ms']:6.2f}   p99 {values['p99_ms']:6.2f}")
    report["latency"] = timings

    memory = peak_memory("synthetic", args.width, args.heads, args.batch_size, args.threads)
    print("\npeak memory (max RSS of a fresh process, MB)")
    for kind, values in memory.items():
        before = values["before_model_mb"]
        print(f"  {kind:<16} {values['peak_mb']:8.0f}   (interpreter and imports: {before:.0f})")
    report["peak_memory"] = memory

    atomic_write_text(args.out, json.dumps(report, indent=2) + "\n")
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
