"""Closed-loop evaluation of a trained policy in robosuite.

`Policy` loads a checkpoint (AutoMA / ModAttn: `compiler.checkpoint`; Image-BC:
`compiler.baselines`) and turns live observations into actions exactly the way
`automa_robot.policy_data` turned recorded ones into training samples: the same input
bindings, the same canonical end-effector pose, the same normalisation stats (read from
the checkpoint). No language or vision foundation model runs here: the instruction goes
through the policy's own text encoder (frozen MiniLM or the learned fallback) and
nothing else. A policy whose output is `action(N, horizon=H)` predicts H steps at
every step and acts on their temporal ensemble (`automa_robot.chunks`).

`evaluate_policy` runs trials with seeds from a stream disjoint from the training
demos' seeds (checked against the seeds recorded in the checkpoint), writes one JSON
line per trial, optionally a GIF per trial with each localiser's attention drawn on the
frame, and reports the success rate with a 95% Wilson interval and the policy's
milliseconds per control step. Each trial line names the checkpoint that ran it, so an
evaluation can resume from its log without rerunning a trial. A policy can be averaged with
others (`average_with`): it acts on the mean of their action chunks, an ensemble of
training runs.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from automa_robot.chunks import DECAY, ChunkEnsemble
from automa_robot.policy_data import EEF_POSE_KEY, canonical_pose, z_parameters
from automa_robot.stages import StageTracker, stage_counts, tipped_count

# Evaluation seeds come from this stream; training demos use `collect`'s streams.
EVAL_STREAM = 7_000_001
LOCALISER_COLOURS = ((255, 64, 64), (64, 160, 255), (255, 200, 0), (80, 220, 120))


def wilson_interval(successes: int, trials: int, z: float = 1.96) -> tuple[float, float]:
    """The Wilson score interval of a success rate (95% for z = 1.96)."""
    if trials == 0:
        return 0.0, 1.0
    p = successes / trials
    denominator = 1.0 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denominator
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denominator
    return max(0.0, centre - half), min(1.0, centre + half)


def _steps(count: int) -> str:
    return f"{count} step{'s' if count != 1 else ''}"


class PolicyError(ValueError):
    """A checkpoint that cannot drive a rollout: one line with a fix."""


class TrialLogError(ValueError):
    """A per-trial log that an evaluation cannot resume from: one line with a fix."""


class Policy:
    """A trained policy with everything it needs to act on live observations."""

    def __init__(
        self, model: Any, dataset: Any, kind: str, path: str, ensemble_decay: float = DECAY
    ) -> None:
        import torch

        self.model = model.eval()
        self.plan = model.plan
        self.kind = kind
        self.path = path
        self.dataset = dataset
        details = dataset.details if dataset is not None else {}
        if details.get("kind") != "robot":
            raise PolicyError(
                f"`{path}` was not trained on a robot dataset ({getattr(dataset, 'source', '?')}"
                "); train it with `automa train X.hier --data DATASET`"
            )
        self.details = details
        self.bindings: dict[str, str] = details["bindings"]["inputs"]
        self.stats = dataset.normalisation
        self.action_mean, self.action_std = z_parameters(self.stats["action"])
        self.localisers = [
            head.module
            for head in self.plan.heads
            if head.type == "point2d"
            and any(
                self.plan.input(s).type.kind == "image"
                for s in self.plan.module(head.module).sources
                if s in {i.name for i in self.plan.inputs}
            )
        ]
        self.horizon = self.plan.output_horizon
        self.ensemble = ChunkEnsemble(self.horizon, ensemble_decay)
        # Policies whose action chunks this one averages with its own (`average_with`).
        self.partners: list[Policy] = []
        self._torch = torch

    def average_with(self, others: list[Policy]) -> None:
        """Act on the mean of this policy's action chunks and those of ``others``."""
        for other in others:
            mine = (self.horizon, len(self.action_mean))
            theirs = (other.horizon, len(other.action_mean))
            if theirs != mine:
                raise PolicyError(
                    f"`{other.path}` predicts {_steps(theirs[0])} of {theirs[1]} action values "
                    f"at a time, `{self.path}` {_steps(mine[0])} of {mine[1]}; average "
                    "policies whose output is the same `action(N, horizon=H)`"
                )
            for key, default in (("robot", "Panda"), ("camera", "agentview"), ("image_size", 128)):
                if other.details.get(key, default) != self.details.get(key, default):
                    raise PolicyError(
                        f"`{other.path}` was trained with {key} "
                        f"{other.details.get(key, default)!r}, `{self.path}` with "
                        f"{self.details.get(key, default)!r}; average policies trained on "
                        "the same robot, camera and image size"
                    )
        self.partners = list(others)

    def demo_seeds(self) -> set[int]:
        """The episode seeds of every demo this policy, and those it averages with, learnt from."""
        seeds = {int(s) for s in self.details.get("demo_seeds", [])}
        for other in self.partners:
            seeds |= other.demo_seeds()
        return seeds

    def extra_cameras(self) -> tuple[str, ...]:
        """The cameras besides the dataset's own that the policy's image inputs read."""
        primary = f"{self.details.get('camera', 'agentview')}_image"
        mine = tuple(
            self.bindings[item.name].removesuffix("_image")
            for item in self.plan.inputs
            if item.type.kind == "image" and self.bindings[item.name] != primary
        )
        theirs = (camera for other in self.partners for camera in other.extra_cameras())
        return tuple(dict.fromkeys((*mine, *theirs)))

    def reset(self) -> None:
        """Start a new episode: drop the action chunks of the last one."""
        self.ensemble.reset()

    @classmethod
    def load(cls, path: str | os.PathLike[str], ensemble_decay: float = DECAY) -> Policy:
        """Read a checkpoint written by `automa train --data`."""
        from compiler.baselines import BaselineCheckpointError, is_baseline_file, load_baseline
        from compiler.checkpoint import CheckpointError, DatasetInfo, read_checkpoint

        name = os.fspath(path)
        if is_baseline_file(name):
            model: Any
            try:
                model, meta = load_baseline(name)
            except BaselineCheckpointError as error:
                raise PolicyError(str(error)) from None
            dataset = DatasetInfo.model_validate(meta["dataset"])
            return cls(model, dataset, "image-bc", name, ensemble_decay)
        try:
            checkpoint = read_checkpoint(name)
            model = checkpoint.build_model()
        except CheckpointError as error:
            raise PolicyError(str(error)) from None
        kind = "modattn" if checkpoint.plan.mask_mode == "none" else "automa"
        return cls(model, checkpoint.meta.dataset, kind, name, ensemble_decay)

    # -- observations -> inputs -----------------------------------------------------
    def inputs(self, obs: dict[str, Any], instruction: str, task_env: Any) -> dict[str, Any]:
        """The model's inputs (batch of one) for the current observation."""
        torch = self._torch
        found: dict[str, Any] = {}
        for item in self.plan.inputs:
            key = self.bindings[item.name]
            kind = item.type.kind
            if kind == "text":
                found[item.name] = [instruction]
            elif kind == "image":
                image = np.ascontiguousarray(obs[key].transpose(2, 0, 1))[None]
                size = (item.type.height, item.type.width)  # type: ignore[union-attr,unused-ignore]
                tensor = torch.from_numpy(image)
                if tuple(tensor.shape[2:]) != size:
                    mode = "area" if size[0] < tensor.shape[2] else "bilinear"
                    tensor = (
                        torch.nn.functional.interpolate(tensor.float(), size=size, mode=mode)
                        .round()
                        .clamp(0, 255)
                        .to(torch.uint8)
                    )
                found[item.name] = tensor
            else:
                if key == EEF_POSE_KEY:
                    value = canonical_pose(eef_pose(task_env, obs))
                else:
                    value = np.asarray(obs["object-state" if key == "object" else key])
                mean, std = z_parameters(self.stats[f"obs/{item.name}"])
                found[item.name] = torch.from_numpy(
                    ((value.astype(np.float32) - mean) / std)[None].astype(np.float32)
                )
        return found

    def act(
        self, obs: dict[str, Any], instruction: str, task_env: Any, attention: bool = False
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """(action in the env's units, extras: attention maps, points, categories, vectors,
        the chunk this step added to the ensemble, and for an averaged policy each
        partner's readings)."""
        chunk, output = self.chunk(obs, instruction, task_env, attention)
        partner_readings: list[dict[str, Any]] = []
        if self.partners:
            chunks = [chunk]
            for partner in self.partners:
                partner_chunk, partner_output = partner.chunk(obs, instruction, task_env, attention)
                chunks.append(partner_chunk)
                if attention:
                    partner_readings.append(partner.readings(partner_output))
            chunk = np.mean(chunks, axis=0)
        action = np.clip(self.ensemble.step(chunk), -1.0, 1.0).astype(np.float32)
        extras = self.readings(output) if attention else {}
        if attention:
            # What this step added to the ensemble, beside what was acted on, for traces.
            extras["chunk"] = chunk
        if partner_readings:
            # Each averaged policy attends on its own, so the video draws every one of them.
            extras["partners"] = partner_readings
        return action, extras

    def readings(self, output: Any) -> dict[str, Any]:
        """What this policy's modules read in one step: attention, points, categories, vectors."""
        if self.kind == "image-bc":
            return {}
        return {
            "attention": {m: self.attention_map(output, m) for m in self.localisers},
            "points": {
                m: output.predictions[m][0].numpy().tolist()
                for m in self.localisers
                if m in output.predictions
            },
            # What each category module reads now, to tell in a trace which cue misled CTRL.
            "categories": {
                head.module: head.classes[int(output.predictions[head.module][0].argmax())]
                for head in self.plan.heads
                if head.type == "category" and head.module in output.predictions
            },
            "vectors": self.vector_readings(output),
        }

    def chunk(
        self, obs: dict[str, Any], instruction: str, task_env: Any, attention: bool = False
    ) -> tuple[np.ndarray, Any]:
        """This policy's own action chunk (horizon x width, the env's units) and model output."""
        torch = self._torch
        inputs = self.inputs(obs, instruction, task_env)
        with torch.no_grad():
            output = self.model(inputs, need_attention=attention and self.kind != "image-bc")
        width = len(self.action_mean)
        chunk = output.predictions[self.plan.output][0].numpy()[: width * self.horizon]
        return chunk.reshape(self.horizon, width) * self.action_std + self.action_mean, output

    def vector_readings(self, output: Any) -> dict[str, list[float]]:
        """Each field-labelled vector module's prediction, in the recorded field's units."""
        readings = {}
        for head in self.plan.heads:
            key = getattr(head.supervision, "key", None)
            stats = self.stats.get(f"field/{key}")
            if head.type != "vector" or stats is None or head.module not in output.predictions:
                continue
            mean, std = z_parameters(stats)
            value = output.predictions[head.module][0].numpy() * std + mean
            readings[head.module] = [float(v) for v in value]
        return readings

    def localiser_image(self, module: str) -> str:
        """The image input a localiser attends to."""
        image = self.plan.point_image(module)
        assert image is not None, f"{module} reads no image"
        return image

    def video_frame(
        self, obs: dict[str, Any], extras: dict[str, Any], caption: str | None = None
    ) -> np.ndarray | None:
        """Each camera the policy reads, side by side, with the localisers that attend to it;
        an averaged policy adds the panels of every policy it averages with."""
        panels = self.panels(obs, extras)
        given = extras.get("partners") or []
        for index, partner in enumerate(self.partners):
            # Without readings (the closing frames) a partner still gets its panels, so that
            # every frame of a video has the same size.
            panels += partner.panels(obs, given[index] if index < len(given) else {})
        if not panels:
            return None
        height = max(panel.shape[0] for panel in panels)
        panels = [
            np.pad(p, ((0, height - p.shape[0]), (0, 0), (0, 0)), constant_values=255)
            for p in panels
        ]
        return with_caption(np.concatenate(panels, axis=1), caption)

    def panels(self, obs: dict[str, Any], extras: dict[str, Any]) -> list[np.ndarray]:
        """One picture per camera this policy reads, its localisers drawn on it."""
        panels = []
        for item in self.plan.inputs:
            key = self.bindings.get(item.name)
            if item.type.kind != "image" or key not in obs:
                continue
            mine = [m for m in self.localisers if self.localiser_image(m) == item.name]
            shown = {
                part: {m: v for m, v in (extras.get(part) or {}).items() if m in mine}
                for part in ("attention", "points")
            }
            panels.append(draw_attention(obs[key], shown))
        return panels

    def attention_map(self, output: Any, module: str) -> np.ndarray | None:
        """A localiser's attention over its image's patches (mean over heads), rows x cols."""
        weights = output.attention.get(module)
        if weights is None:
            return None
        image = self.plan.input(self.localiser_image(module))
        rows, columns = image.type.grid  # type: ignore[union-attr,unused-ignore]
        block = weights[0, :, image.start : image.start + image.count].mean(0)
        return block.reshape(rows, columns).numpy()


def _grip_site(task_env: Any) -> int:
    robot = task_env.env.robots[0]
    return int(robot.eef_site_id[robot.arms[0]])


def grip_position(task_env: Any) -> np.ndarray:
    """World position (3,) of the hand's grip site, between the fingers."""
    return np.array(task_env.env.sim.data.site_xpos[_grip_site(task_env)])


def eef_pose(task_env: Any, obs: dict[str, Any]) -> np.ndarray:
    """The 7-wide pose `collect` records as obs/robot0_eef_pose: site position, site
    rotation as axis-angle, finger opening (automa_robot.episode.EpisodeRecorder.observe)."""
    from scipy.spatial.transform import Rotation

    env = task_env.env
    site = _grip_site(task_env)
    position = np.array(env.sim.data.site_xpos[site])
    rotation = Rotation.from_matrix(np.array(env.sim.data.site_xmat[site]).reshape(3, 3))
    opening = float(np.abs(obs["robot0_gripper_qpos"]).sum())
    return np.concatenate([position, rotation.as_rotvec(), [opening]]).astype(np.float32)


# -- drawing ----------------------------------------------------------------------------


def draw_attention(
    frame: np.ndarray, extras: dict[str, Any], scale: int = 3, caption: str | None = None
) -> np.ndarray:
    """The frame upscaled, each localiser's attention as a tinted heat map, its point as a
    ring, and an optional caption band."""
    from PIL import Image, ImageDraw

    height, width = frame.shape[:2]
    base: np.ndarray[Any, Any] = np.asarray(
        Image.fromarray(frame).resize((width * scale, height * scale), Image.Resampling.NEAREST)
    ).astype(np.float32)
    maps = extras.get("attention") or {}
    for index, heat in enumerate(maps.values()):
        if heat is None:
            continue
        tint = np.asarray(LOCALISER_COLOURS[index % len(LOCALISER_COLOURS)], np.float32)
        # Relative to the map's own range: uniform attention draws nothing.
        spread = float(heat.max() - heat.min())
        relative = (heat - heat.min()) / spread if spread > 1e-6 else np.zeros_like(heat)
        alpha = (
            np.asarray(
                Image.fromarray((relative * 255).astype(np.uint8)).resize(
                    (width * scale, height * scale), Image.Resampling.BILINEAR
                ),
                dtype=np.float32,
            )[..., None]
            / 255.0
        )
        base = base * (1 - 0.55 * alpha) + tint * 0.55 * alpha
    image = Image.fromarray(base.clip(0, 255).astype(np.uint8))
    pen = ImageDraw.Draw(image)
    for index, (module, point) in enumerate((extras.get("points") or {}).items()):
        colour = LOCALISER_COLOURS[index % len(LOCALISER_COLOURS)]
        x, y = (point[0] + 0.5) * scale, (point[1] + 0.5) * scale
        r = 2.5 * scale
        pen.ellipse([x - r - 1, y - r - 1, x + r + 1, y + r + 1], outline=(0, 0, 0), width=2)
        pen.ellipse([x - r, y - r, x + r, y + r], outline=colour, width=2)
        pen.text((x + r + 2, y - r - 2), module, fill=colour)
    return with_caption(np.asarray(image), caption)


def with_caption(frame: np.ndarray, caption: str | None) -> np.ndarray:
    """The frame with a white caption band on top (unchanged without a caption)."""
    from PIL import Image, ImageDraw

    if not caption:
        return frame
    band = Image.new("RGB", (frame.shape[1], 14), (255, 255, 255))
    ImageDraw.Draw(band).text((3, 1), caption, fill=(0, 0, 0))
    return np.concatenate([np.asarray(band), frame], axis=0)


def save_gif(path: Path, frames: list[np.ndarray], fps: int = 10) -> None:
    """An animated GIF (Pillow; no ffmpeg needed), written atomically."""
    import io

    from PIL import Image

    from automa_dsl.files import atomic_write_bytes

    images = [Image.fromarray(f) for f in frames]
    buffer = io.BytesIO()
    images[0].save(
        buffer,
        format="GIF",
        save_all=True,
        append_images=images[1:],
        duration=int(1000 / fps),
        loop=0,
    )
    atomic_write_bytes(path, buffer.getvalue())


# -- trials -----------------------------------------------------------------------------


@dataclass
class Trial:
    """One closed-loop episode."""

    trial: int
    seed: int
    instruction: str
    success: bool
    steps: int
    seconds: float
    policy_ms: float  # mean per control step
    video: str | None = None
    policy_id: str | None = None  # the checkpoint file's sha256 prefix: which policy ran it
    # How far it got (automa_robot.stages); None in logs written before stages were scored.
    stage: str | None = None
    closest_cm: float | None = None  # the hand's nearest approach to the named object's centre
    lift_cm: float | None = None  # the named object's greatest height above its start
    goal_cm: float | None = None  # nearest it came to its goal while lifted, seen from above
    # The hand's nearest approach to the object's box, which `reached` is scored on; None in
    # logs scored by the distance to the object's centre alone.
    gap_cm: float | None = None
    # The chunk ensemble's decay (`automa eval --ensemble-decay`); None in older logs, which
    # all ran the default.
    ensemble_decay: float | None = None
    # The most the named object tilted while down (stages.py); None in older logs.
    tilt_deg: float | None = None


@dataclass
class EvalReport:
    """What an evaluation found."""

    checkpoint: str
    kind: str
    task: str
    robot: str
    trials: int
    successes: int
    success_rate: float
    wilson_95: tuple[float, float]
    policy_ms_per_step: float
    policy_ms_p95: float
    env_steps: int
    seconds: float
    seed_stream: int
    trial_log: str | None
    videos: list[str] = field(default_factory=list)
    action_horizon: int = 1  # steps per predicted chunk; above 1 the chunks are ensembled
    ensemble_decay: float = DECAY  # how the chunks covering a step are weighted (chunks.py)
    resumed: int = 0  # trials taken from an earlier run's log (`--resume`), not rerun
    stages: dict[str, int] = field(default_factory=dict)  # trials that got as far as each
    # Trials whose named object was knocked over (tilted past stages.TIPPED_DEG while down).
    tipped: int | None = None
    averaged_with: list[str] = field(default_factory=list)  # checkpoints whose chunks it averaged

    def as_json(self) -> dict[str, Any]:
        """JSON-ready."""
        return asdict(self)


def trial_seeds(count: int, base: int, exclude: set[int]) -> list[int]:
    """`count` episode seeds from the evaluation stream, none of them a training seed."""
    from automa_robot.collect import episode_seed

    seeds: list[int] = []
    index = 0
    while len(seeds) < count:
        seed = episode_seed(EVAL_STREAM + base, index)
        index += 1
        if seed not in exclude:
            seeds.append(seed)
    return seeds


_worker: dict[str, Any] = {}


def policy_id(checkpoint: str | os.PathLike[str], *average_with: str) -> str:
    """A short fingerprint of the checkpoints a logged trial ran: one, or one averaged."""
    digest = hashlib.sha256()
    with open(checkpoint, "rb") as stream:
        for block in iter(lambda: stream.read(1 << 20), b""):
            digest.update(block)
    single = digest.hexdigest()[:16]
    if not average_with:
        return single
    # The partners' order does not change the mean, so it does not change the fingerprint.
    parts = sorted([single, *(policy_id(other) for other in average_with)])
    return hashlib.sha256(" ".join(parts).encode()).hexdigest()[:16]


def load_policy(
    checkpoint: str, average_with: tuple[str, ...] = (), ensemble_decay: float = DECAY
) -> Policy:
    """The policy in ``checkpoint``, averaged with those in ``average_with`` if any."""
    policy = Policy.load(checkpoint, ensemble_decay)
    if average_with:
        policy.average_with([Policy.load(other) for other in average_with])
    return policy


def resume_trials(
    path: str | os.PathLike[str], seeds: list[int], policy: str, ensemble_decay: float = DECAY
) -> list[Trial]:
    """The trials of an earlier run's log that this evaluation would run the same way.

    Trial i must have been run with this evaluation's i-th seed, with its ensemble decay
    and, where the log says which policy ran it, with this checkpoint. A last line cut off
    by a killed run is dropped (that trial runs again); anything else that does not fit is
    an error.
    """
    log = Path(path)
    if not log.exists():
        return []
    try:
        lines = log.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as error:
        raise TrialLogError(
            f"{log}: cannot read it as a trial log ({error}); --overwrite starts over"
        ) from None
    kept: dict[int, Trial] = {}
    names = set(Trial.__dataclass_fields__)
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
            trial = Trial(**{k: v for k, v in record.items() if k in names})
            if not (
                isinstance(trial.trial, int)
                and isinstance(trial.seed, int)
                and isinstance(trial.success, bool)
            ):
                raise TypeError("wrong field types")
        except (ValueError, TypeError, AttributeError):
            if number == len(lines):
                break  # the line a killed run was writing
            raise TrialLogError(
                f"{log}:{number}: not a trial record; resume from an `automa eval --log` "
                "file, or --overwrite starts over"
            ) from None
        where = f"{log}:{number}: trial {trial.trial}"
        if trial.trial in kept:
            raise TrialLogError(f"{where} appears twice; --overwrite starts over")
        if trial.policy_id is not None and trial.policy_id != policy:
            raise TrialLogError(
                f"{where} was run by another checkpoint ({trial.policy_id}, this one is "
                f"{policy}); give this evaluation its own --log, or --overwrite starts over"
            )
        logged_decay = DECAY if trial.ensemble_decay is None else trial.ensemble_decay
        if logged_decay != ensemble_decay:
            raise TrialLogError(
                f"{where} ran with --ensemble-decay {logged_decay:g}, this evaluation's is "
                f"{ensemble_decay:g}; give this evaluation its own --log, or --overwrite"
            )
        if not 0 <= trial.trial < len(seeds) or trial.seed != seeds[trial.trial]:
            expected = seeds[trial.trial] if 0 <= trial.trial < len(seeds) else "none"
            raise TrialLogError(
                f"{where} ran seed {trial.seed}, this evaluation's is {expected} "
                "(another --seed, checkpoint or --trials?); use the same flags, or --overwrite"
            )
        kept[trial.trial] = trial
    return [kept[index] for index in sorted(kept)]


def refuse_overwrite(path: str | os.PathLike[str]) -> None:
    """Stop an evaluation that would replace the trials an earlier one logged."""
    log = Path(path)
    if not log.is_file():
        return
    with open(log, "rb") as stream:
        records = sum(1 for line in stream if line.strip())
    if records:
        raise TrialLogError(
            f"{log} already holds {records} logged trial{'s' if records != 1 else ''}; "
            "--resume keeps them and runs the rest, --overwrite starts over, "
            "or give another --log"
        )


def _init(
    checkpoint: str,
    task: str,
    robot: str,
    image: int,
    camera: str,
    threads: int,
    extra_cameras: tuple[str, ...] = (),
    ensemble_decay: float = DECAY,
    average_with: tuple[str, ...] = (),
) -> None:
    import torch

    from automa_robot.tasks import TaskEnv

    torch.set_num_threads(threads)
    _worker["policy"] = load_policy(checkpoint, average_with, ensemble_decay)
    _worker["policy_id"] = policy_id(checkpoint, *average_with)
    _worker["warm"] = False
    _worker["env"] = TaskEnv(task, robot, image, camera, extra_cameras=extra_cameras)


def run_trial(
    index: int, seed: int, video_dir: str | None, max_steps: int | None = None
) -> tuple[Trial, list[np.ndarray]]:
    """One episode in this process's env; returns the trial and (with video) its frames."""
    policy: Policy = _worker["policy"]
    task_env = _worker["env"]
    episode = task_env.reset(seed)
    if not _worker.get("warm"):
        # The first call loads and caches the text encoder; keep it out of the timings.
        policy.act(task_env.last_obs, episode.instruction, task_env, attention=True)
        _worker["warm"] = True
    policy.reset()
    start = task_env.named_object_box()
    tracker = StageTracker(
        start.centre, task_env.goal_point() is not None, start_rotation=start.rotation
    )
    limit = max_steps or task_env.spec.max_steps
    frames: list[np.ndarray] = []
    timings: list[float] = []
    success = False
    begin = time.perf_counter()
    steps = 0
    for steps in range(1, limit + 1):
        obs = task_env.last_obs
        started = time.perf_counter()
        action, extras = policy.act(
            obs, episode.instruction, task_env, attention=video_dir is not None
        )
        timings.append((time.perf_counter() - started) * 1000.0)
        if video_dir is not None:
            frame = policy.video_frame(obs, extras, f"{episode.instruction}  t={steps - 1}")
            if frame is not None:
                frames.append(frame)
        task_env.step(action)
        success = task_env.success()
        tracker.observe(
            grip_position(task_env), task_env.named_object_box(), task_env.goal_point(), success
        )
        if success:
            break
    if video_dir is not None:
        last = policy.video_frame(
            task_env.last_obs, {}, f"{'success' if success else 'failure'} t={steps}"
        )
        if last is not None:
            frames.extend([last] * 5)
    video = None
    if video_dir is not None and frames:
        path = Path(video_dir) / f"trial_{index:03d}_{'ok' if success else 'fail'}.gif"
        path.parent.mkdir(parents=True, exist_ok=True)
        save_gif(path, frames)
        video = str(path)
    trial = Trial(
        index,
        seed,
        episode.instruction,
        success,
        steps,
        time.perf_counter() - begin,
        float(np.mean(timings)),
        video,
        _worker.get("policy_id"),
        tracker.stage,
        round(tracker.closest_m * 100.0, 2),
        round(tracker.highest_lift_m * 100.0, 2),
        round(tracker.nearest_goal_m * 100.0, 2) if math.isfinite(tracker.nearest_goal_m) else None,
        round(tracker.nearest_gap_m * 100.0, 2),
        policy.ensemble.decay,
        round(tracker.down_tilt_deg, 1),
    )
    return trial, frames


def _pool_trial(job: tuple[int, int, str | None, int | None]) -> tuple[Trial, list[float]]:
    index, seed, video_dir, max_steps = job
    trial, _ = run_trial(index, seed, video_dir, max_steps)
    return trial, [trial.policy_ms]


def evaluate_policy(
    checkpoint: str,
    task: str,
    trials: int,
    *,
    robot: str | None = None,
    video_dir: str | None = None,
    videos: int | None = None,
    trial_log: str | None = None,
    seed: int = 0,
    workers: int = 1,
    threads: int = 2,
    max_steps: int | None = None,
    on_trial: Any = None,
    keep_frames: bool = False,
    resume: bool = False,
    overwrite: bool = False,
    ensemble_decay: float = DECAY,
    average_with: tuple[str, ...] = (),
) -> tuple[EvalReport, list[Trial], list[np.ndarray]]:
    """Run `trials` episodes of `task` with the policy in `checkpoint`.

    With `average_with`, the policy acts on the mean of its action chunks and those of the
    policies in those checkpoints, and no trial seed is a demo seed of any of them.

    With `resume`, the trials already in `trial_log` (same seeds, same checkpoint) are kept
    and only the missing ones run, so a killed evaluation, or one extended to more trials,
    repeats nothing. Without it, a `trial_log` that holds trials is replaced only with
    `overwrite`: an hour of logged trials is not lost to a repeated command.
    """
    from automa_robot.tasks import task_spec

    # Fail early, in this process, on a bad checkpoint or policies that cannot be averaged.
    policy = load_policy(checkpoint, average_with)
    task_spec(task)
    details = policy.details
    robot = robot or details.get("robot", "Panda")
    image = int(details.get("image_size", 128))
    camera = details.get("camera", "agentview")
    extra_cameras = policy.extra_cameras()
    exclude = policy.demo_seeds()
    seeds = trial_seeds(trials, seed, exclude)
    with_video = (
        set(range(trials if videos is None else min(videos, trials))) if video_dir else set()
    )
    earlier: list[Trial] = []
    if resume and trial_log:
        earlier = resume_trials(
            trial_log, seeds, policy_id(checkpoint, *average_with), ensemble_decay
        )
    elif trial_log and not overwrite:
        refuse_overwrite(trial_log)
    done = {trial.trial for trial in earlier}
    jobs = [
        (i, s, video_dir if i in with_video else None, max_steps)
        for i, s in enumerate(seeds)
        if i not in done
    ]
    results: list[Trial] = list(earlier)
    first_frames: list[np.ndarray] = []
    log = None
    if trial_log:
        from automa_dsl.files import atomic_write_text

        # The kept trials are rewritten first (dropping a cut-off line), then appended to.
        try:
            atomic_write_text(trial_log, "".join(json.dumps(asdict(t)) + "\n" for t in earlier))
            log = open(trial_log, "a", encoding="utf-8")  # noqa: SIM115
        except OSError as error:
            raise TrialLogError(
                f"{trial_log}: cannot write the trial log ({error.strerror or error}); "
                "give --log a file path in a writable folder"
            ) from None
    begin = time.perf_counter()

    def record(trial: Trial) -> None:
        results.append(trial)
        if log is not None:
            log.write(json.dumps(asdict(trial)) + "\n")
            log.flush()
        if on_trial is not None:
            on_trial(trial, results)

    try:
        if workers <= 1:
            _init(
                checkpoint,
                task,
                robot,
                image,
                camera,
                threads,
                extra_cameras,
                ensemble_decay,
                average_with,
            )
            try:
                for job in jobs:
                    trial, frames = run_trial(*job)
                    if keep_frames and not first_frames and frames:
                        first_frames = frames
                    record(trial)
            finally:
                _worker["env"].close()
        else:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor
            from concurrent.futures.process import BrokenProcessPool

            from automa_robot.pools import (
                CRASH_CAUSE,
                WorkerCrashError,
                stop_pool,
                terminate_on_sigterm,
            )

            context = multiprocessing.get_context("spawn")
            per = max(1, threads // workers)
            with terminate_on_sigterm():
                pool = ProcessPoolExecutor(
                    workers,
                    mp_context=context,
                    initializer=_init,
                    initargs=(
                        checkpoint,
                        task,
                        robot,
                        image,
                        camera,
                        per,
                        extra_cameras,
                        ensemble_decay,
                        average_with,
                    ),
                )
                try:
                    for trial, _ in pool.map(_pool_trial, jobs):
                        record(trial)
                except BrokenProcessPool:
                    kept = (
                        f"they are in {trial_log}: the same command with --resume runs the rest"
                        if trial_log
                        else "give --log to keep finished trials across a rerun"
                    )
                    raise WorkerCrashError(
                        f"an evaluation worker crashed after {len(results)} of "
                        f"{trials} trials ({CRASH_CAUSE}); {kept}"
                    ) from None
                finally:
                    # Trials cut off here are not logged; --resume runs them again.
                    stop_pool(pool)
    finally:
        if log is not None:
            log.close()
    results.sort(key=lambda t: t.trial)
    successes = sum(t.success for t in results)
    timings = [t.policy_ms for t in results]
    report = EvalReport(
        checkpoint=str(checkpoint),
        kind=policy.kind,
        task=task,
        robot=robot,
        trials=len(results),
        successes=successes,
        success_rate=successes / max(1, len(results)),
        wilson_95=wilson_interval(successes, len(results)),
        policy_ms_per_step=float(np.mean(timings)) if timings else 0.0,
        policy_ms_p95=float(np.percentile(timings, 95)) if timings else 0.0,
        env_steps=sum(t.steps for t in results),
        seconds=time.perf_counter() - begin,
        seed_stream=EVAL_STREAM + seed,
        trial_log=trial_log,
        videos=[t.video for t in results if t.video],
        action_horizon=policy.horizon,
        ensemble_decay=ensemble_decay,
        resumed=len(earlier),
        stages=stage_counts([t.stage for t in results], bool(task_spec(task).goal)),
        tipped=tipped_count([t.tilt_deg for t in results]),
        averaged_with=list(average_with),
    )
    return report, results, first_frames
