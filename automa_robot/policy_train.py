"""Train a policy on a robot dataset: typed config, validation split, latest + best
checkpoints, JSON-lines log, exact resume, and data-parallel training under torchrun.

Run folder:
  config.json        the resolved, validated run config (and what it was run on)
  log.jsonl          one line per step (loss terms, lr), and `{"step", "eval": {...}}` lines
  tensorboard/       the same scalars as TensorBoard events, when tensorboard is installed
  latest.ckpt        the latest weights (compiler.checkpoint format; Image-BC: its own key)
  best.ckpt          the weights with the lowest validation action error so far
  state/step_N.safetensors   optimiser state, RNG state and the best-so-far record at step N
  run.json           a summary, written when the run ends

Exact resume: batch k is a pure function of (seed, k) (seeded epochs over the training
rows, augmentation shifts drawn from (seed, k)); the optimiser moments, its step and
torch's RNG state are stored beside latest.ckpt in safetensors (never pickle). Under
`torchrun` (WORLD_SIZE > 1) each rank takes its slice of the same global batch, and
DDP averages the gradients: the same model as one process with that global batch.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import signal
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from automa_dsl.files import atomic_write_text
from automa_dsl.model import Hierarchy
from automa_robot.image_store import IMAGE_STORES
from automa_robot.policy_data import MISTAKE_STEPS
from compiler.baselines import ImageBCConfig
from compiler.batch import Batch, Demos, make_batch
from compiler.config import ConfigError, CurriculumStage, LossConfig, ModelConfig, TrainConfig
from compiler.plan import Plan
from compiler.run_log import RunLog

BASELINES = ("modattn", "image-bc")
STATE_KEY = "automa_state"
CONFIG_FILE = "config.json"
IMAGE_BC_SHIFT = 4  # pixels; the usual random-crop augmentation of image policies
SHIFT_FOR = ("all", "modules")


@dataclass(frozen=True)
class DataConfig:
    """How the dataset is split and augmented."""

    val_fraction: float = 0.1  # of the demos, whole demos
    split_seed: int = 0
    max_demos: int | None = None  # use the first N demos only
    # Random-shift augmentation of images, in pixels (0: off). None picks per model: 4 for
    # Image-BC, 0 for the compiled model, whose controller reads the localiser's absolute
    # point beside the unshifted end-effector pose (a shift teaches it that a few pixels of
    # cube offset do not matter, and the hand closes beside the cube).
    shift: int | None = None
    # What the shift is for. "all": every row is shifted and teaches every module. "modules":
    # the share `shift_share` of the rows is shifted and teaches every module but the
    # controller, so a localiser learns the objects' looks rather than the training layouts
    # while the controller reads only unshifted points beside the unshifted hand.
    shift_for: str = "all"
    shift_share: float = 1.0  # of the rows in each batch, drawn per row from (seed, step)
    # A shifted row is a copy added to the batch, and the row itself stays as recorded: with
    # shift_for = "modules" the controller then learns from every row of every batch, as
    # in a run without the shift, at the cost of the longer batch.
    shift_copies: bool = False
    labels: str | None = None  # an `automa label` file; default: the simulator's labels
    # Also supervise localisers where their object is in frame but hidden (the hand over the
    # cube); by default a simulator detect label counts only where the object is seen.
    occluded_points: bool = False
    # Gaussian noise added to vector inputs while training, per dimension, as a share of that
    # dimension's spread in the data: {EE = [0, 0, 0, 0, 0, 0, 0.5]} blurs the finger opening
    # alone, so a controller cannot key on the exact width of the expert's grasp.
    input_noise: dict[str, tuple[float, ...]] = field(default_factory=dict)
    # Where the images are held while training: "memory", "disk" (temporary files the OS
    # pages in, for datasets larger than memory) or "auto" (disk when the images would take
    # more than half the memory available). Either way the run trains to the same weights.
    images: str = "auto"
    # The steps of a deliberate miss (`automa collect --mistakes`): "skip" leaves them out;
    # "modules" trains every module on them but the controller, whose labels there are the
    # miss. The other labels hold wherever the hand is, and only on the misses do the demos
    # show a hand low and off the object: without them a module reading how far the hand is
    # from the object learns that a hand going down is above it.
    mistake_steps: str = "skip"

    def __post_init__(self) -> None:
        if not isinstance(self.input_noise, dict):
            raise ConfigError(
                "data.input_noise must map input names to lists of standard deviations, "
                f"got {self.input_noise!r}"
            )
        noise = {}
        for name, deviations in self.input_noise.items():
            values = tuple(deviations) if isinstance(deviations, (list, tuple)) else None
            if not values or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and 0 <= v < 1e3
                for v in values
            ):
                raise ConfigError(
                    f"data.input_noise.{name} must be a list of standard deviations >= 0, one "
                    f"per dimension of the input, got {deviations!r}"
                )
            noise[str(name)] = tuple(float(v) for v in values)
        object.__setattr__(self, "input_noise", noise)
        if not 0.0 <= self.val_fraction < 1.0:
            raise ConfigError(f"data.val_fraction must be in [0, 1), got {self.val_fraction}")
        if self.max_demos is not None and self.max_demos < 1:
            raise ConfigError(f"data.max_demos must be at least 1, got {self.max_demos}")
        if not isinstance(self.occluded_points, bool):
            raise ConfigError(
                f"data.occluded_points must be true or false, got {self.occluded_points!r}"
            )
        if self.shift is not None and self.shift < 0:
            raise ConfigError(f"data.shift must be >= 0 pixels, got {self.shift}")
        if self.shift_for not in SHIFT_FOR:
            raise ConfigError(
                f"data.shift_for must be one of {', '.join(SHIFT_FOR)}, got {self.shift_for!r}"
            )
        share = self.shift_share
        if isinstance(share, bool) or not isinstance(share, (int, float)) or not 0 < share <= 1:
            raise ConfigError(f"data.shift_share must be a number in (0, 1], got {share!r}")
        object.__setattr__(self, "shift_share", float(share))
        if self.shift_for == "modules" and not self.shift:
            raise ConfigError(
                'data.shift_for = "modules" needs a shift; set data.shift, e.g. 4 (pixels)'
            )
        if not isinstance(self.shift_copies, bool):
            raise ConfigError(f"data.shift_copies must be true or false, got {self.shift_copies!r}")
        if self.shift_copies and not self.shift:
            raise ConfigError("data.shift_copies needs a shift; set data.shift, e.g. 4 (pixels)")
        if self.shift_for == "modules" and self.shift_share == 1.0 and not self.shift_copies:
            raise ConfigError(
                'data.shift_for = "modules" with every row shifted leaves the controller '
                "nothing to learn from; set data.shift_share below 1, e.g. 0.5, or "
                "data.shift_copies = true"
            )
        if self.images not in IMAGE_STORES:
            raise ConfigError(
                f"data.images must be one of {', '.join(IMAGE_STORES)}, got {self.images!r}"
            )
        if self.mistake_steps not in MISTAKE_STEPS:
            raise ConfigError(
                f"data.mistake_steps must be one of {', '.join(MISTAKE_STEPS)}, "
                f"got {self.mistake_steps!r}"
            )


def _robot_train_defaults() -> TrainConfig:
    return TrainConfig(steps=3000, batch_size=64, learning_rate=3e-4, warmup_steps=100, threads=2)


@dataclass(frozen=True)
class RunConfig:
    """Everything a robot training run depends on; saved as config.json in the run."""

    model: ModelConfig = field(default_factory=ModelConfig)
    train: TrainConfig = field(default_factory=_robot_train_defaults)
    data: DataConfig = field(default_factory=DataConfig)
    mask: str = "hard"
    baseline: str | None = None  # None (AutoMA), "modattn" or "image-bc"
    image_bc: ImageBCConfig = field(default_factory=ImageBCConfig)
    eval_every: int = 250  # validation (and best.ckpt) every N steps; 0: at the end only
    save_every: int = 250  # latest.ckpt + state every N steps; 0: at the end only

    def __post_init__(self) -> None:
        if self.mask not in ("hard", "soft", "none"):
            raise ConfigError(f"mask must be hard, soft or none, got {self.mask!r}")
        if self.baseline is not None and self.baseline not in BASELINES:
            raise ConfigError(
                f"baseline must be one of {', '.join(BASELINES)} (or absent), got {self.baseline!r}"
            )
        for name in ("eval_every", "save_every"):
            if getattr(self, name) < 0:
                raise ConfigError(f"{name} must be 0 or more, got {getattr(self, name)}")

    def effective(self) -> RunConfig:
        """The config a baseline implies: ModAttn is mask `none` with the action loss only."""
        if self.data.shift is None:
            shift = IMAGE_BC_SHIFT if self.baseline == "image-bc" else 0
            data = dataclasses.replace(self.data, shift=shift)
            return dataclasses.replace(self, data=data).effective()
        if self.baseline == "modattn":
            loss = dataclasses.replace(
                self.train.loss, hierarchy_weight=0.0, subtask_weight=0.0, curriculum=()
            )
            return dataclasses.replace(
                self, mask="none", train=dataclasses.replace(self.train, loss=loss)
            )
        if self.baseline == "image-bc":
            loss = dataclasses.replace(
                self.train.loss, hierarchy_weight=0.0, subtask_weight=0.0, curriculum=()
            )
            return dataclasses.replace(
                self, mask="none", train=dataclasses.replace(self.train, loss=loss)
            )
        return self

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        data = asdict(self)
        data["train"]["loss"] = self.train.loss.to_dict()
        # Left out when unused, so the configs (and digests) of earlier runs stay as they were.
        for name in DATA_KEPT_OUT_AT_DEFAULT:
            if data["data"][name] == _DATA_DEFAULTS[name]:
                del data["data"][name]
        return data


# DataConfig fields added after the first runs were saved.
DATA_KEPT_OUT_AT_DEFAULT = (
    "input_noise",
    "images",
    "mistake_steps",
    "shift_for",
    "shift_share",
    "shift_copies",
)
_DATA_DEFAULTS = asdict(DataConfig())


_SECTIONS = {
    "model": ModelConfig,
    "train": TrainConfig,
    "data": DataConfig,
    "image_bc": ImageBCConfig,
}


def _build(cls: type, values: dict[str, Any], where: str) -> Any:
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ConfigError(
            f"{where}: unknown key{'s' * (len(unknown) > 1)} {', '.join(unknown)}; "
            f"known: {', '.join(sorted(known))}"
        )
    try:
        return cls(**values)
    except TypeError as error:
        raise ConfigError(f"{where}: {error}") from None


def config_from_dict(data: dict[str, Any], where: str = "config") -> RunConfig:
    """A validated RunConfig from nested dicts (the shape of config.json / a TOML file)."""
    data = dict(data)
    parts: dict[str, Any] = {}
    for name, cls in _SECTIONS.items():
        if name not in data:
            continue
        values = dict(data.pop(name) or {})
        if name == "train":
            loss = dict(values.pop("loss", {}) or {})
            stages = loss.pop("curriculum", ()) or ()
            curriculum = tuple(
                _build(CurriculumStage, dict(s), f"{where} [train.loss.curriculum]") for s in stages
            )
            values["loss"] = _build(
                LossConfig, {**loss, "curriculum": curriculum}, f"{where} [train.loss]"
            )
            values = {**asdict(_robot_train_defaults()), **values}
            values["loss"] = (
                values["loss"]
                if isinstance(values["loss"], LossConfig)
                else LossConfig(**values["loss"])
            )
        parts[name] = _build(cls, values, f"{where} [{name}]")
    return _build(RunConfig, {**data, **parts}, where)


def load_config(path: str | Path) -> RunConfig:
    """A RunConfig from a TOML or JSON file; ConfigError (one line) when it is invalid."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as error:
        raise ConfigError(f"cannot read config `{path}`: {error.strerror}") from None
    try:
        if path.suffix == ".json":
            data = json.loads(text)
        else:
            import tomllib

            data = tomllib.loads(text)
    except (ValueError, json.JSONDecodeError) as error:
        raise ConfigError(f"`{path}` is not valid {path.suffix[1:] or 'TOML'}: {error}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"`{path}`: the config must be a table/object at the top")
    return config_from_dict(data, str(path))


def check_action_weights(loss: LossConfig, plan: Plan) -> None:
    """A one-line error when a per-dimension loss weight does not match the output's width."""
    head = next(head for head in plan.heads if head.output)
    per_dim = {"action_dim_weights": loss.action_dim_weights}
    if loss.magnitude_per_dim:
        per_dim["action_magnitude_weight"] = loss.magnitude_weights
    for name, weights in per_dim.items():
        if weights and len(weights) != head.step_dim:
            raise ConfigError(
                f"[train.loss] {name} has {len(weights)} weights, but `{head.module}` "
                f"predicts {head.step_dim} action dimensions; give {head.step_dim} weights"
            )


def config_digest(config: RunConfig) -> str:
    """sha256 of the config's JSON form."""
    return hashlib.sha256(json.dumps(config.to_dict(), sort_keys=True).encode()).hexdigest()


# --- distributed ------------------------------------------------------------------


@dataclass(frozen=True)
class World:
    """This process's place in a data-parallel run (rank 0 of 1 without torchrun)."""

    rank: int = 0
    size: int = 1

    @property
    def main(self) -> bool:
        """Whether this process writes files and shows progress."""
        return self.rank == 0


def init_world() -> World:
    """Join the torchrun process group if WORLD_SIZE > 1 (gloo on CPU, NCCL on GPU)."""
    size = int(os.environ.get("WORLD_SIZE", "1"))
    if size <= 1:
        return World()
    import torch.distributed as dist

    if not dist.is_initialized():
        backend = "nccl" if torch.cuda.is_available() else "gloo"
        dist.init_process_group(backend)
    return World(dist.get_rank(), dist.get_world_size())


# --- batches ----------------------------------------------------------------------


class BatchPlan:
    """Global batch k: rows from seeded epochs, then this rank's slice, then augmentation."""

    def __init__(
        self, plan: Any, demos: Demos, config: RunConfig, world: World, action_only: bool
    ) -> None:
        self.plan = plan
        self.demos = demos
        self.batch_size = config.train.batch_size
        self.seed = config.train.seed
        shift = config.effective().data.shift
        assert shift is not None  # effective() picks one per model
        self.shift = shift
        self.shift_for = config.data.shift_for
        self.shift_share = config.data.shift_share
        self.shift_copies = config.data.shift_copies
        self.world = world
        self.action_only = action_only
        modules_learn = config.effective().train.loss.subtask_weight > 0 and not action_only
        if self.shift_for == "modules" and not modules_learn:
            # The shifted rows would teach nothing: only the modules learn from them.
            raise ConfigError(
                'data.shift_for = "modules" trains the modules on the shifted rows, and this '
                'model trains its action alone; use data.shift_for = "all"'
            )
        if len(demos) == 0:
            raise ConfigError("the training split is empty; collect more demos")
        if self.batch_size % world.size:
            raise ConfigError(
                f"train.batch_size={self.batch_size} does not split over {world.size} "
                f"processes; use a multiple of {world.size}"
            )
        self._order: list[int] = []
        self._generator = np.random.default_rng(self.seed)
        self._image_inputs = [i.name for i in plan.inputs if i.type.kind == "image"]
        self._points = [h.module for h in plan.heads if h.type == "point2d"]
        self.noise = {
            name: np.asarray(deviations, dtype=np.float32)
            for name, deviations in config.data.input_noise.items()
        }
        vectors = {i.name: i for i in plan.inputs if i.type.kind == "vector"}
        for name, deviations in self.noise.items():
            if name not in vectors:
                raise ConfigError(
                    f"data.input_noise.{name}: the hierarchy has no vector input `{name}`; "
                    f"its vector inputs: {', '.join(vectors) or 'none'}"
                )
            width = int(np.asarray(demos.observations[name]).shape[-1])
            if len(deviations) != width:
                raise ConfigError(
                    f"data.input_noise.{name} lists {len(deviations)} deviations; "
                    f"`{name}` has {width} dimensions"
                )

    def rows(self, step: int) -> list[int]:
        """Global rows of batch `step` (0-based)."""
        needed = (step + 1) * self.batch_size
        while len(self._order) < needed:
            self._order.extend(self._generator.permutation(len(self.demos)).tolist())
        return self._order[step * self.batch_size : needed]

    def __call__(self, step: int) -> Batch:
        rows = self.rows(step)
        shifts = np.random.default_rng([self.seed, step, 7]).integers(
            0, 2 * self.shift + 1, size=(len(rows), 2)
        )
        per = self.batch_size // self.world.size
        part = slice(self.world.rank * per, (self.world.rank + 1) * per)
        # The batch's rows, each as an index into this process's part of the global batch:
        # the part itself, then (with shift_copies) a copy of each row drawn for a shift.
        source = np.arange(per)
        shifted = np.zeros(per, dtype=bool)
        if self.shift and (self.shift_share < 1.0 or self.shift_copies):
            # Its own draw, so the shifts of a run shifting every row are as they were.
            draw = np.random.default_rng([self.seed, step, 13]).random(len(rows))
            drawn = (draw < self.shift_share)[part]
            if self.shift_copies:
                source = np.concatenate([source, np.flatnonzero(drawn)])
                shifted = np.concatenate([shifted, np.ones(int(drawn.sum()), dtype=bool)])
            else:
                shifted = drawn
        elif self.shift:
            shifted[:] = True
        local = rows[part]
        batch = make_batch(self.plan, self.demos, [local[i] for i in source])
        if self.shift:
            row_shifts = shifts[part][source]
            row_shifts[~shifted] = self.shift  # a crop at (shift, shift) is the image itself
            self._augment(batch, row_shifts)
            if self.shift_for == "modules":
                output = self.plan.output
                batch.present[output] = batch.present[output] & torch.from_numpy(~shifted)
        # Drawn for the global batch from (seed, step), as the shifts: resumable and the same
        # under any number of processes.
        for index, (name, deviations) in enumerate(self.noise.items()):
            draw = np.random.default_rng([self.seed, step, 11, index]).standard_normal(
                (len(rows), len(deviations))
            )
            values = batch.inputs[name]
            assert isinstance(values, torch.Tensor)
            noise = torch.from_numpy((draw[part][source] * deviations).astype(np.float32))
            batch.inputs[name] = values + noise
        if self.action_only:
            output = self.plan.output
            batch.labels = {output: batch.labels[output]}
            batch.present = {output: batch.present[output]}
            batch.label_spans = {}
        return batch

    def _augment(self, batch: Batch, shifts: np.ndarray) -> None:
        """Random shift: pad by `shift` (edge pixels), crop back; point labels move with it."""
        s = self.shift
        for name in self._image_inputs:
            images = batch.inputs[name]
            assert isinstance(images, torch.Tensor)
            height, width = images.shape[2:]
            padded = torch.nn.functional.pad(images.float(), (s, s, s, s), mode="replicate")
            out = torch.empty_like(images)
            for i, (ox, oy) in enumerate(shifts.tolist()):
                out[i] = padded[i, :, oy : oy + height, ox : ox + width].to(images.dtype)
            batch.inputs[name] = out
        move = torch.tensor(s - shifts, dtype=torch.float32)  # (u, v) += s - offset
        for module in self._points:
            if module in batch.labels:
                batch.labels[module] = batch.labels[module] + move


# --- state sidecar ----------------------------------------------------------------


def _state_path(out: Path, step: int) -> Path:
    return out / "state" / f"step_{step:08d}.safetensors"


def save_state(
    out: Path, step: int, optimizer: torch.optim.Optimizer, extra: dict[str, Any]
) -> Path:
    """Optimiser moments, torch's RNG and `extra` (JSON) at `step`, atomically."""
    from safetensors.torch import save

    from automa_dsl.files import atomic_write_bytes

    state = optimizer.state_dict()
    tensors: dict[str, torch.Tensor] = {"rng.torch": torch.get_rng_state().clone()}
    layout: dict[str, list[str]] = {}
    scalars: dict[str, dict[str, float]] = {}
    for index, values in state["state"].items():
        for key, value in values.items():
            if isinstance(value, torch.Tensor):
                tensors[f"optim.{index}.{key}"] = value.detach().cpu().contiguous().clone()
                layout.setdefault(str(index), []).append(key)
            else:
                scalars.setdefault(str(index), {})[key] = float(value)
    groups = [
        {k: v for k, v in g.items() if k != "params"} | {"params": g["params"]}
        for g in state["param_groups"]
    ]
    meta = {"step": step, "param_groups": groups, "layout": layout, "scalars": scalars, **extra}
    path = _state_path(out, step)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, save(tensors, metadata={STATE_KEY: json.dumps(meta)}))
    return path


def load_state(path: Path) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """The tensors and metadata of a state sidecar."""
    from safetensors import safe_open

    try:
        with safe_open(str(path), framework="pt") as handle:
            meta = json.loads((handle.metadata() or {})[STATE_KEY])
            tensors = {key: handle.get_tensor(key) for key in handle.keys()}
    except Exception as error:  # noqa: BLE001 - safetensors raises several kinds
        raise ConfigError(
            f"cannot resume: the training state `{path}` is unreadable "
            f"({str(error).splitlines()[0][:60]}); start a new run without --resume"
        ) from None
    return tensors, meta


def optimizer_state(tensors: dict[str, torch.Tensor], meta: dict[str, Any]) -> dict[str, Any]:
    """The optimiser's state_dict rebuilt from a sidecar."""
    state: dict[int, dict[str, Any]] = {}
    for index, keys in meta["layout"].items():
        state[int(index)] = {key: tensors[f"optim.{index}.{key}"] for key in keys}
    for index, values in meta.get("scalars", {}).items():
        state.setdefault(int(index), {}).update(values)
    return {"state": state, "param_groups": meta["param_groups"]}


# --- the run ----------------------------------------------------------------------


class Interrupted(Exception):
    """SIGINT or SIGTERM stopped the run; latest.ckpt holds the step it stopped at."""

    def __init__(self, step: int, out: Path) -> None:
        super().__init__(f"interrupted at step {step}")
        self.step = step
        self.out = out


@dataclass
class PolicyRun:
    """What a run did."""

    out: Path
    steps: int
    seconds: float
    resumed_from: int
    best: dict[str, Any]
    metrics: dict[str, float]
    latest: Path
    best_path: Path | None
    samples: int
    val_samples: int
    world: int = 1
    steps_per_second: float = 0.0
    # What the data means for the run that is worth a look (a category trained on one class).
    warnings: list[str] = field(default_factory=list)


def _terms(scalars: dict[str, float]) -> dict[str, str]:
    shown = {"L_h": scalars.get("hierarchy", 0.0)}
    for key, value in scalars.items():
        if key.startswith("subtask/"):
            shown[key.split("/", 1)[1]] = value
    shown["action"] = scalars.get("action", 0.0)
    return {key: f"{value:.3g}" for key, value in shown.items()}


def build_policy(
    hierarchy: Hierarchy, config: RunConfig, init_from: str | None = None
) -> tuple[Any, Any]:
    """(model, reuse plan or None) for the run's config."""
    from compiler.lower import lower
    from compiler.run import resolve_model_config, start_model

    if config.baseline == "image-bc":
        from compiler.baselines import build_image_bc

        if init_from is not None:
            raise ConfigError("--init-from applies to AutoMA and ModAttn, not to Image-BC")
        plan = lower(hierarchy, "none")
        return build_image_bc(plan, config.image_bc), None
    started = start_model(
        hierarchy,
        config.mask,  # type: ignore[arg-type]
        resolve_model_config(config.model),
        init_from,
    )
    return started.model, started.reuse


def save_weights(
    path: Path,
    model: Any,
    config: RunConfig,
    info: Any,
    step: int,
    metrics: dict[str, float],
    reuse: Any = None,
) -> None:
    """latest/best in the checkpoint format (Image-BC: the baseline framing)."""
    from compiler.checkpoint import save_checkpoint

    if config.baseline == "image-bc":
        from compiler.baselines import save_baseline

        plan = model.plan
        save_baseline(
            path,
            model,
            hierarchy={
                "name": plan.hierarchy,
                "hash": plan.hash,
                "canonical_text": plan.canonical_text,
            },
            training=config.train.to_dict(),
            dataset=info.model_dump(mode="json"),
            step=step,
            metrics=metrics,
        )
        return
    save_checkpoint(
        path, model, training=config.train, dataset=info, step=step, metrics=metrics, reuse=reuse
    )


def load_weights(path: Path, model: Any) -> tuple[int, str | None]:
    """Load weights written by `save_weights` into `model`; return their step and the
    fingerprint of the training demos they were trained on."""
    from compiler.baselines import is_baseline_file, load_baseline
    from compiler.checkpoint import read_checkpoint

    if is_baseline_file(path):
        trained, meta = load_baseline(path)
        model.load_state_dict(trained.state_dict())
        return int(meta.get("step", 0)), (meta.get("dataset") or {}).get("fingerprint")
    checkpoint = read_checkpoint(path)
    model.load_state_dict(checkpoint.tensors, strict=True)
    dataset = checkpoint.meta.dataset
    return checkpoint.meta.step, dataset.fingerprint if dataset else None


def train_policy(
    hierarchy: Hierarchy,
    dataset: str | Path,
    config: RunConfig,
    out: Path,
    *,
    resume: bool = False,
    init_from: str | None = None,
    progress: bool = True,
    stop_after: int | None = None,
) -> PolicyRun:
    """Train `hierarchy` on a robot dataset into `out` (see the module docstring)."""
    from automa_robot.policy_data import RobotSource
    from compiler.training import Trainer

    world = init_world()
    out = Path(out)
    config_path = out / CONFIG_FILE
    record: dict[str, Any]
    if resume:
        if not config_path.exists() or not (out / "latest.ckpt").exists():
            raise ConfigError(
                f"cannot resume: `{out}` has no {CONFIG_FILE} and latest.ckpt; "
                "start the run without --resume"
            )
        record = json.loads(config_path.read_text(encoding="utf-8"))
        config = config_from_dict(record["config"], str(config_path))
        if record["hierarchy"]["hash"] != hierarchy.hash:
            raise ConfigError(
                f"cannot resume: `{out}` trained `{record['hierarchy']['name']}` "
                f"({record['hierarchy']['hash'][:12]}), not this hierarchy; use another --out"
            )
        dataset = record["dataset"]
        init_from = record.get("init_from")
    elif (out / "latest.ckpt").exists():
        raise ConfigError(
            f"`{out}` already holds a run; continue it with --resume or choose another --out"
        )
    run_config = config.effective()
    threads = run_config.train.threads or 2
    torch.set_num_threads(max(1, threads // world.size))
    model, reuse = build_policy(hierarchy, run_config, init_from)
    source = RobotSource(
        dataset,
        hierarchy,
        model.plan,
        labels=run_config.data.labels,
        val_fraction=run_config.data.val_fraction,
        split_seed=run_config.data.split_seed,
        max_demos=run_config.data.max_demos,
        occluded_points=run_config.data.occluded_points,
        images=run_config.data.images,
        mistake_steps=run_config.data.mistake_steps,
    )
    if world.main:
        # Before the progress bar: a run this says something about may not be worth waiting for.
        for warning in source.warnings:
            print(f"automa train: warning: {warning}", file=sys.stderr)
    info = source.info()
    train_demos, val_demos = source.training(), source.held_out()
    image_bc = run_config.baseline == "image-bc"
    batches = BatchPlan(model.plan, train_demos, run_config, world, action_only=image_bc)
    batches(0)  # data that does not fit the plan fails before anything is written
    check_action_weights(run_config.train.loss, model.plan)
    trainer = Trainer(model, dataclasses.replace(run_config.train, threads=None))
    if world.size > 1:
        from torch.nn.parallel import DistributedDataParallel

        trainer.model = DistributedDataParallel(  # type: ignore[assignment]
            model, find_unused_parameters=True, broadcast_buffers=False
        )

    best: dict[str, Any] = {"metric": "action_l1", "value": None, "step": None}
    start = 0
    if resume:
        start, trained_on = load_weights(out / "latest.ckpt", model)
        if trained_on is not None and trained_on != info.fingerprint:
            # Exact resume replays the data order, which is only the same on the same demos.
            raise ConfigError(
                f"cannot resume: the training demos of `{dataset}` are not the ones `{out}` "
                "started on (the dataset or its split changed); resume on the dataset as it "
                "was, or start a new run"
            )
        tensors, meta = load_state(_state_path(out, start))
        if meta.get("config_sha256") != config_digest(config):
            raise ConfigError(f"cannot resume: the state in `{out}` is for another config")
        trainer.optimizer.load_state_dict(optimizer_state(tensors, meta))
        torch.set_rng_state(tensors["rng.torch"])
        trainer.step_count = start
        best = meta.get("best", best)
    elif world.main:
        out.mkdir(parents=True, exist_ok=True)
        record = {
            "hierarchy": {"name": hierarchy.name, "hash": hierarchy.hash},
            "dataset": str(dataset),
            "init_from": init_from,
            "config": config.to_dict(),
            "effective": run_config.to_dict(),
            "world_size": world.size,
            "data": {
                "samples": len(train_demos),
                "val_samples": len(source._val),
                "train_demos": len(source.train_records),
                "val_demos": len(source.val_records),
            },
        }
        atomic_write_text(config_path, json.dumps(record, indent=2) + "\n")
        atomic_write_text(out / "hierarchy.hier", hierarchy_text(model))

    log = RunLog(out, start) if world.main else None
    bar = None
    if progress and world.main:
        from tqdm import tqdm

        label = run_config.baseline or hierarchy.name
        bar = tqdm(
            total=run_config.train.steps,
            initial=start,
            desc=label,
            unit="step",
            file=sys.stderr,
            dynamic_ncols=True,
            smoothing=0.1,
        )
    metrics: dict[str, float] = {}
    step = start

    def save(at: int) -> None:
        if not world.main:
            return
        extra = {"config_sha256": config_digest(config), "best": best}
        save_state(out, at, trainer.optimizer, extra)
        save_weights(out / "latest.ckpt", model, run_config, info, at, metrics, reuse)
        for old in (out / "state").glob("step_*.safetensors"):
            if old != _state_path(out, at):
                old.unlink(missing_ok=True)
        if log is not None:
            log.flush()

    def evaluate(at: int) -> None:
        nonlocal metrics
        if not world.main:
            return
        from automa_robot.policy_data import validation_metrics

        metrics = validation_metrics(model, val_demos)
        if log is not None:
            log.evaluation(at, metrics)
        if best["value"] is None or metrics["action_l1"] < best["value"]:
            best.update(value=metrics["action_l1"], step=at)
            save_weights(out / "best.ckpt", model, run_config, info, at, metrics, reuse)

    stop = _StopFlag()
    previous = stop.install()
    begin = time.perf_counter()
    try:
        for step in range(start + 1, run_config.train.steps + 1):
            if stop.raised:
                step -= 1
                raise KeyboardInterrupt
            scalars = trainer.step(batches(step - 1))
            if log is not None:
                lr = trainer.optimizer.param_groups[0]["lr"]
                log.step(step, {**scalars, "lr": lr})
            if bar is not None:
                bar.set_postfix(_terms(scalars), refresh=False)
                bar.update(1)
            if run_config.eval_every and step % run_config.eval_every == 0:
                evaluate(step)
            if run_config.save_every and step % run_config.save_every == 0:
                save(step)
            if stop_after is not None and step >= stop_after:
                break
            if stop.raised:
                raise KeyboardInterrupt
        if not (run_config.eval_every and step % run_config.eval_every == 0) or not metrics:
            evaluate(step)
        save(step)
    except KeyboardInterrupt:
        if world.main and step > start:
            save(step)
        raise Interrupted(step, out) from None
    finally:
        stop.restore(previous)
        if bar is not None:
            bar.close()
        if log is not None:
            log.close()
    seconds = time.perf_counter() - begin
    result = PolicyRun(
        out=out,
        steps=step,
        seconds=seconds,
        resumed_from=start,
        best=best,
        metrics=metrics,
        latest=out / "latest.ckpt",
        best_path=out / "best.ckpt" if best["step"] else None,
        samples=len(train_demos),
        val_samples=len(source._val),
        world=world.size,
        steps_per_second=(step - start) / seconds if seconds > 0 else 0.0,
        warnings=list(source.warnings),
    )
    if world.main:
        summary = {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(result).items()}
        summary["hierarchy"] = hierarchy.name
        summary["baseline"] = run_config.baseline
        atomic_write_text(out / "run.json", json.dumps(summary, indent=2) + "\n")
    if world.size > 1:
        import torch.distributed as dist

        dist.barrier()
    return result


def hierarchy_text(model: Any) -> str:
    """The canonical text of the hierarchy the model was compiled from."""
    return model.plan.canonical_text


class _StopFlag:
    """SIGINT and SIGTERM ask the run to stop after the step in progress, so the state it
    saves is never half an optimiser update."""

    def __init__(self) -> None:
        self.raised = False

    def _handler(self, signum: int, frame: Any) -> None:
        self.raised = True

    def install(self) -> dict[int, Any]:
        previous: dict[int, Any] = {}
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                previous[sig] = signal.signal(sig, self._handler)
            except ValueError:  # not the main thread
                pass
        return previous

    def restore(self, previous: dict[int, Any]) -> None:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
