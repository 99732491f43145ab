"""The growth chain on the synthetic squares: lift-like -> stack-like -> stack with distractors.

It mirrors the paper's Fig. 9 (h_lift -> h_stack -> h_stack_dist) without a
simulator. Every image is `SyntheticConfig.image_size` pixels with coloured squares:

- `lift`: one red square; "lift the red square"; the action is its centre.
- `stack`: a red and a green square; "stack the red square on the green square";
  the action is both centres (where to pick, where to place).
- `stack_dist`: four squares of four colours; two of them are named as the top and
  the bottom square, two are distractors; the action is the two named centres.

Actions are in [-1, 1] image coordinates (as in `compiler.synthetic`). A sample
succeeds when every point of the predicted action lies within a tolerance (in
pixels) of its target. The hierarchies are `hierarchies/synthetic_lift.hier`,
`synthetic_stack.hier` and `synthetic_stack_dist.hier`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from automa_dsl.model import ImageType
from compiler.batch import Demos
from compiler.synthetic import BACKGROUND, PALETTE, SyntheticConfig, place_squares

if TYPE_CHECKING:
    from automa_dsl.model import Hierarchy
    from compiler.model import PlanModel


@dataclass(frozen=True)
class GrowthTask:
    """One stage: which colours appear, which are named, and the instruction."""

    name: str
    instruction: str
    colours: tuple[str, ...]  # the colours on the table; `squares` of them per image
    squares: int
    points: int  # named squares: 1 (lift) or 2 (top, bottom)
    fixed: bool  # the named squares are the first colours, always (no language needed)


GROWTH_TASKS: dict[str, GrowthTask] = {
    "lift": GrowthTask("lift", "lift the {object} square", ("red",), 1, 1, fixed=True),
    "stack": GrowthTask(
        "stack", "stack the {top} square on the {bottom} square", ("red", "green"), 2, 2, True
    ),
    "stack_dist": GrowthTask(
        "stack_dist",
        "stack the {top} square on the {bottom} square",
        ("red", "green", "blue", "yellow"),
        4,
        2,
        fixed=False,
    ),
}
GROWTH_CHAIN: tuple[str, ...] = ("lift", "stack", "stack_dist")


def growth_task(name: str) -> GrowthTask:
    """The task called `name`, or a ValueError that lists the known ones."""
    task = GROWTH_TASKS.get(name)
    if task is None:
        raise ValueError(f"unknown growth task `{name}`; use one of {', '.join(GROWTH_TASKS)}")
    return task


def generate(task: str, count: int, seed: int, config: SyntheticConfig | None = None) -> Demos:
    """`count` samples of a growth task drawn from `seed`."""
    spec = growth_task(task)
    config = config or SyntheticConfig()
    rng = np.random.default_rng(seed)
    size, square = config.image_size, config.square
    images = np.empty((count, 3, size, size), dtype=np.uint8)
    images[:] = np.array(BACKGROUND, dtype=np.uint8)[None, :, None, None]
    instructions: list[str] = []
    objects: list[dict[str, tuple[float, float]]] = []
    actions = np.empty((count, 2 * spec.points), dtype=np.float32)
    for row in range(count):
        if spec.fixed:
            colours = list(spec.colours[: spec.squares])
        else:
            order = rng.permutation(len(spec.colours))[: spec.squares]
            colours = [spec.colours[int(i)] for i in order]
        placed: dict[str, tuple[float, float]] = {}
        for colour, (x, y) in zip(colours, place_squares(rng, config, spec.squares), strict=True):
            images[row, :, y : y + square, x : x + square] = np.array(PALETTE[colour])[
                :, None, None
            ]
            placed[colour] = (x + square / 2.0, y + square / 2.0)  # pixel i spans [i, i + 1)
        named = colours[: spec.points]
        if spec.points == 1:
            instructions.append(spec.instruction.format(object=named[0]))
        else:
            instructions.append(spec.instruction.format(top=named[0], bottom=named[1]))
        objects.append(placed)
        actions[row] = [value / size * 2.0 - 1.0 for colour in named for value in placed[colour]]
    return Demos(
        instructions=instructions,
        observations={config.image_input: images},
        actions=actions,
        objects=objects,
    )


def action_success(
    model: PlanModel, demos: Demos, tolerance: float = 3.0, batch_size: int = 256
) -> dict[str, float]:
    """Share of samples with every action point within `tolerance` pixels; mean pixel error."""
    import torch

    from compiler.batch import make_batch

    assert demos.actions is not None
    size = next(iter(demos.observations.values())).shape[-1]
    model.eval()
    hits = 0
    error_sum = 0.0
    points = 0
    with torch.no_grad():
        for begin in range(0, len(demos), batch_size):
            rows = list(range(begin, min(begin + batch_size, len(demos))))
            batch = make_batch(model.plan, demos, rows)
            predicted = model(batch.inputs).predictions[model.plan.output]
            target = torch.as_tensor(demos.actions[rows])
            error = ((predicted - target).reshape(len(rows), -1, 2) * (size / 2.0)).norm(dim=-1)
            hits += int((error <= tolerance).all(dim=1).sum())
            error_sum += float(error.sum())
            points += error.numel()
    return {"success": hits / len(demos), "action_px": error_sum / max(points, 1)}


# --- the growth experiment ---------------------------------------------------------


@dataclass(frozen=True)
class GrowthConfig:
    """One growth experiment: the accuracy to reach, the step budgets and the (small) model."""

    threshold: float = 0.9  # share of held-out samples whose action is within `tolerance`
    tolerance: float = 3.0  # pixels
    max_steps: int = 1200  # the cap, and the length of every run's learning-rate schedule
    parent_steps: int = 500  # a stage that the next one grows from trains this long
    ablation_steps: int = 600  # cap of the runs with the image encoder frozen
    ablation: bool = True
    eval_every: int = 25
    train_size: int = 2000  # a fixed, small training set per stage
    held_out: int = 256
    data_seed: int = 0
    seed: int = 0  # batch order; the model's initialisation seed is ModelConfig's (0)
    width: int = 64
    heads: int = 4
    batch_size: int = 32
    learning_rate: float = 1e-3
    threads: int = 1


@dataclass
class StageResult:
    """One training run of one stage: from scratch, or grown from the previous stage."""

    stage: str
    start: str  # "scratch" or the parent stage's name
    variant: str  # "file rules", or "Image freeze" for the ablation
    steps_to_threshold: int | None
    steps: int
    seconds: float
    metrics: dict[str, float]
    curve: list[tuple[int, float, float]]  # (step, success, mean action error in px)
    reuse: dict[str, int] | None
    image_contrast: dict[str, float] | None = None  # parents only: see `image_contrast`


@dataclass(frozen=True)
class _Planned:
    stage: str
    parent: str | None  # the stage it grows from; None: from scratch
    freeze_image: bool  # the ablation: `Image freeze` in place of the file's Image rule
    budget: bool  # train the full parent budget (the next stage grows from it)
    cap: int


def image_contrast(model: PlanModel, samples: int = 64, seed: int = 7) -> dict[str, float]:
    """How far, per colour, the image encoder's token of a square's patch is from the background's.

    The mean distance over `samples` four-colour images; a colour the encoder barely
    answers is nearly invisible to every localiser that reads a frozen copy of it.
    """
    import torch

    demos = generate("stack_dist", samples, seed)
    assert demos.objects is not None
    image = demos.observations["Image"]
    encoder = model.inputs["Image"]
    image_type = model.plan.input("Image").type
    assert isinstance(image_type, ImageType)
    patch = image_type.patch
    columns = image.shape[-1] // patch
    background = np.empty_like(image)
    background[:] = np.array(BACKGROUND, dtype=np.uint8)[None, :, None, None]
    with torch.no_grad():
        tokens, _ = encoder.encode(torch.from_numpy(image))
        empty, _ = encoder.encode(torch.from_numpy(background))
    distance = (tokens - empty).norm(dim=-1)
    found: dict[str, float] = {}
    for colour in GROWTH_TASKS["stack_dist"].colours:
        values = [
            float(distance[row, int(v) // patch * columns + int(u) // patch])
            for row, placed in enumerate(demos.objects)
            for u, v in [placed[colour]]
        ]
        found[colour] = round(sum(values) / len(values), 3)
    return found


def growth_runs(config: GrowthConfig) -> list[_Planned]:
    """The runs in order: each stage from scratch, grown, and grown with the image frozen."""
    runs = [_Planned("lift", None, False, True, config.parent_steps)]
    for parent, stage in zip(GROWTH_CHAIN, GROWTH_CHAIN[1:], strict=False):
        last = stage == GROWTH_CHAIN[-1]
        runs.append(_Planned(stage, None, False, False, config.max_steps))
        cap = config.max_steps if last else config.parent_steps
        runs.append(_Planned(stage, parent, False, not last, cap))
        if config.ablation:
            runs.append(_Planned(stage, parent, True, False, config.ablation_steps))
    return runs


def with_image_frozen(hierarchy: Hierarchy) -> Hierarchy:
    """The hierarchy with its reuse rule for `Image` replaced by `Image freeze`."""
    from automa_dsl.model import Reuse, ReuseRule

    assert hierarchy.reuse is not None
    rules = [rule for rule in hierarchy.reuse.rules if rule.target != "Image"]
    rules.append(ReuseRule(old="Image", mode="freeze"))
    reuse = Reuse(parent=hierarchy.reuse.parent, rules=tuple(rules))
    return hierarchy.model_copy(update={"reuse": reuse})


def run_growth(
    config: GrowthConfig,
    hierarchies: Path,
    workdir: Path,
    report: Callable[[str], None] = print,
) -> list[StageResult]:
    """Train lift, grow it to stack, grow that to stack_dist; each child also from scratch."""
    from automa_dsl import load
    from compiler.config import ModelConfig, TrainConfig
    from compiler.run import RunOptions, train_run
    from compiler.sources import SyntheticSource

    model = ModelConfig(width=config.width, heads=config.heads, text_encoder="learned")
    # One schedule length for every run, so that a run's learning rate at step k
    # does not depend on when it stops.
    train = TrainConfig(
        steps=config.max_steps,
        batch_size=config.batch_size,
        learning_rate=config.learning_rate,
        seed=config.seed,
        threads=config.threads,
    )
    chain: dict[str, Path] = {}  # stage -> the checkpoint the next stage grows from
    results: list[StageResult] = []
    for planned in growth_runs(config):
        hierarchy = load(hierarchies / f"synthetic_{planned.stage}.hier")
        if planned.freeze_image:
            hierarchy = with_image_frozen(hierarchy)
        source = SyntheticSource(
            planned.stage,
            config.train_size,
            config.held_out,
            config.data_seed,
            tolerance=config.tolerance,
        )
        reached: list[int] = []

        def stop(
            step: int, metrics: dict[str, float], run: _Planned = planned, hit: list[int] = reached
        ) -> bool:
            if metrics["success"] >= config.threshold and not hit:
                hit.append(step)
            return step >= run.cap or (bool(hit) and not run.budget)

        start = planned.parent or "scratch"
        variant = "Image freeze" if planned.freeze_image else "file rules"
        name = f"{planned.stage}-from-{start}" + ("-image-frozen" if planned.freeze_image else "")
        run = train_run(
            hierarchy,
            source,
            RunOptions(
                model=model,
                train=train,
                init_from=chain[planned.parent] if planned.parent else None,
                out=workdir / name,
                eval_every=config.eval_every,
                save_every=0,
                progress=False,
            ),
            stop=stop,
        )
        contrast = None
        if planned.budget and run.checkpoint is not None:
            chain[planned.stage] = run.checkpoint
            contrast = image_contrast(run.model)
        result = StageResult(
            stage=planned.stage,
            start=start,
            variant=variant,
            steps_to_threshold=reached[0] if reached else None,
            steps=run.steps,
            seconds=run.seconds,
            metrics=run.metrics,
            curve=[
                (int(e["step"]), round(e["success"], 4), round(e["action_px"], 3))
                for e in run.evaluations
            ],
            reuse=run.reuse.counts() if run.reuse is not None else None,
            image_contrast=contrast,
        )
        results.append(result)
        report(
            f"{planned.stage:<10} from {start:<7} {variant:<12} threshold at "
            f"{result.steps_to_threshold or 'never':<5} after {run.steps:>4} steps: "
            f"success {run.metrics['success']:.3f}, {run.metrics['action_px']:.2f} px, "
            f"{run.seconds:.0f} s" + (f"; image contrast {contrast}" if contrast else "")
        )
    return results
