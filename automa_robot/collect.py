"""Collect expert demos into a dataset: resumable, crash-safe, optionally in worker processes.

Each successful demo is first written as its own complete file in ``<out>.parts/``
(temp file + rename), then merged into ``<out>`` by building the new file beside it and
renaming it over the old one. A kill at any moment leaves ``<out>`` whole and every
finished demo on disk; the next run merges what is there and collects the rest.
"""

from __future__ import annotations

import fcntl
import json
import multiprocessing
import os
import signal
import time
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from automa_robot.dataset import (
    DatasetError,
    DatasetMeta,
    merge_parts,
    open_dataset,
    read_meta,
    stored_episodes,
    write_demo_file,
)
from automa_robot.pools import CRASH_CAUSE, stop_pool, terminate_on_sigterm
from automa_robot.sim import configure_runtime
from automa_robot.tasks import DEFAULT_CAMERA, TASKS, build_env_kwargs, env_class_name, task_spec

MERGE_EVERY = 25  # demos between merges while the dataset is small
# Each merge copies the whole dataset, so fixed batches would copy O(n^2) bytes. Waiting for a
# batch of a quarter of what is stored keeps the copies to a few times the final size.
MERGE_GROWTH = 4
MERGE_INTERVAL = 120.0  # seconds after which a small dataset takes its waiting demos anyway
FAILED_LOG = "failed.txt"
MAX_ACTION_NOISE = 1.0  # the OSC action's own range: more noise than signal past it
# MuJoCo's offscreen renderer now and then kills a worker (a segfault after some hundred
# episodes); the pool is started again and the lost episodes run again, up to this often.
MAX_WORKER_RESTARTS = 20


@dataclass(frozen=True)
class CollectConfig:
    """What to collect and where."""

    task: str
    out: Path
    demos: int
    robot: str = "Panda"
    image_size: int = 128
    seed: int = 0
    workers: int = 1
    camera: str = DEFAULT_CAMERA
    merge_every: int = MERGE_EVERY
    action_noise: float = 0.0  # sd of the drift added to executed actions (DART); 0 is exact
    mistakes: float = 0.0  # share of episodes whose first placement or grasp misses on purpose
    grasp_turn: str = "mesh"  # Sort's expert's rule for the yaw it grasps at (GRASP_TURNS)
    turn_mistakes: float = 0.0  # share of Sort episodes whose first approach turns short
    turn_first: bool = False  # Sort's expert turns to its grasp yaw in place before moving
    top_mistakes: float = 0.0  # share of Sort episodes whose first descent lands on the top
    open_low: bool = False  # Sort's deliberate miss opens where it closed, before rising
    grasp_jitter: float = 0.0  # share of Sort episodes whose first grasp closes off-centre
    # A checkpoint that drives every episode while the state-reactive expert labels it
    # (DAgger); every episode is kept, failed ones most of all.
    dagger: Path | None = None
    expert_share: float = 0.0  # with --dagger, the share of steps the expert drives instead

    def __post_init__(self) -> None:
        if self.task not in TASKS:
            raise DatasetError(
                f"unknown task {self.task!r}; use one of: {', '.join(TASKS)} (`automa tasks`)"
            )
        if not 0.0 <= self.expert_share <= 1.0:
            raise DatasetError(
                f"expert share is a share of steps in [0, 1], got {self.expert_share}"
            )
        if self.dagger is not None:
            from automa_robot.dagger import REACTIVE_TASKS

            if self.task not in REACTIVE_TASKS:
                raise DatasetError(
                    f"--dagger needs a state-reactive expert, which {self.task!r} has not; "
                    f"use one of: {', '.join(REACTIVE_TASKS)}"
                )
        if not 0.0 <= self.action_noise <= MAX_ACTION_NOISE:
            raise DatasetError(
                f"action noise must be in [0, {MAX_ACTION_NOISE}] action units, got "
                f"{self.action_noise}; 0.1-0.3 drifts the hand by about 1 cm"
            )
        if not 0.0 <= self.mistakes <= 1.0:
            raise DatasetError(f"mistakes is a share of episodes in [0, 1], got {self.mistakes}")
        from automa_robot.experts import GRASP_TURNS

        if self.grasp_turn not in GRASP_TURNS:
            raise DatasetError(
                f"grasp turn must be one of: {', '.join(GRASP_TURNS)}; got {self.grasp_turn!r}"
            )
        if not 0.0 <= self.turn_mistakes <= 1.0:
            raise DatasetError(
                f"turn mistakes is a share of episodes in [0, 1], got {self.turn_mistakes}"
            )
        if not 0.0 <= self.top_mistakes <= 1.0:
            raise DatasetError(
                f"top mistakes is a share of episodes in [0, 1], got {self.top_mistakes}"
            )
        if not 0.0 <= self.grasp_jitter <= 1.0:
            raise DatasetError(
                f"grasp jitter is a share of episodes in [0, 1], got {self.grasp_jitter}"
            )
        # Settings of Sort's expert, with why they mean nothing to the cube tasks.
        sort_only = {
            "--grasp-turn": (self.grasp_turn != "mesh", "whose objects differ in symmetry"),
            "--turn-mistakes": (bool(self.turn_mistakes), "whose grasps turn the hand"),
            "--turn-first": (self.turn_first, "whose grasps turn the hand"),
            "--top-mistakes": (bool(self.top_mistakes), "whose objects are tall enough to land on"),
            "--open-low": (self.open_low, "whose misses rise to a travel height first"),
            "--grasp-jitter": (bool(self.grasp_jitter), "whose grasps can hold off-centre"),
        }
        if task_spec(self.task).family != "sort":
            for flag, (given, why) in sort_only.items():
                if given:
                    raise DatasetError(
                        f"{flag} applies to the sort tasks, {why}; "
                        f"{self.task!r} grasps cubes; leave it out"
                    )
        if self.turn_mistakes and self.dagger is not None:
            raise DatasetError(
                "--turn-mistakes sets the scripted expert's first approach; with --dagger the "
                "policy drives; leave it out"
            )
        if self.top_mistakes and self.dagger is not None:
            raise DatasetError(
                "--top-mistakes sets the scripted expert's first descent; with --dagger the "
                "policy drives; leave it out"
            )
        if self.turn_first and self.turn_mistakes:
            raise DatasetError(
                "--turn-first turns in place before the approach, so no approach turns short; "
                "leave out --turn-mistakes or --turn-first"
            )
        if self.open_low and not self.mistakes:
            raise DatasetError(
                "--open-low sets where the deliberate miss opens, and with --mistakes 0 "
                "there is none; add --mistakes P or leave out --open-low"
            )
        if self.grasp_jitter and self.dagger is not None:
            raise DatasetError(
                "--grasp-jitter sets the scripted expert's first grasp; with --dagger the "
                "policy drives; leave it out"
            )
        if self.open_low and self.dagger is not None:
            raise DatasetError(
                "--open-low sets the scripted expert's miss; with --dagger the policy drives; "
                "leave it out"
            )
        if self.turn_first and self.dagger is not None:
            raise DatasetError(
                "--turn-first sets the scripted expert's order; with --dagger the policy drives "
                "and the state-reactive expert labels; leave it out"
            )
        if self.grasp_turn != "mesh" and self.dagger is not None:
            raise DatasetError(
                "--grasp-turn sets the scripted expert's rule; with --dagger the state-reactive "
                "expert labels, and it always turns only as far as the grasp needs; leave it out"
            )


@dataclass
class Attempt:
    """The outcome of one episode (the expert's, or with --dagger the policy's)."""

    episode: int
    success: bool
    steps: int
    seconds: float
    kept: bool = False  # written to the dataset: a success, or any DAgger episode


@dataclass
class CollectReport:
    """What a collect run did."""

    out: str
    demos: int
    already: int
    attempts: int = 0
    successes: int = 0
    steps: int = 0
    seconds: float = 0.0
    steps_per_demo: list[int] = field(default_factory=list)
    dagger: str | None = None  # the policy that drove the episodes, with --dagger
    worker_restarts: int = 0  # times a crashed worker pool was started again

    def as_json(self) -> dict[str, Any]:
        """The report as JSON-able data, with rates."""
        data = asdict(self)
        data.pop("steps_per_demo")
        data["success_rate"] = self.successes / self.attempts if self.attempts else None
        data["mean_steps"] = float(np.mean(self.steps_per_demo)) if self.steps_per_demo else None
        data["env_steps_per_s"] = self.steps / self.seconds if self.seconds else None
        return data


def parts_dir(out: Path) -> Path:
    """Where finished-but-unmerged demos of ``out`` wait."""
    return out.with_name(out.name + ".parts")


def episode_seed(base_seed: int, episode: int) -> int:
    """A well-mixed seed for episode ``episode`` of a run seeded ``base_seed``."""
    return int(np.random.SeedSequence([base_seed, episode]).generate_state(1)[0])


def dataset_meta(config: CollectConfig) -> DatasetMeta:
    """The dataset-wide settings (robomimic ``env_args``) for ``config``."""
    configure_runtime()
    import robosuite

    kwargs = build_env_kwargs(config.task, config.robot, config.image_size, config.camera)
    env_args = {
        "env_name": env_class_name(config.task),
        "env_version": robosuite.__version__,
        "type": 1,  # robomimic's EnvType.ROBOSUITE_TYPE
        "env_kwargs": kwargs,
        "automa_task": config.task,
    }
    return DatasetMeta(
        config.task,
        config.robot,
        config.camera,
        config.image_size,
        env_args,
        config.action_noise,
        config.mistakes,
        config.grasp_turn,
        config.turn_mistakes,
        config.turn_first,
        config.top_mistakes,
        config.open_low,
        config.grasp_jitter,
    )


# -- worker side ---------------------------------------------------------------------------
_worker: dict[str, Any] = {}


def _init_worker(config: CollectConfig, meta: DatasetMeta, parent: int | None) -> None:
    from automa_robot.tasks import TaskEnv

    if parent is not None:
        # The parent handles Ctrl-C and shuts workers down itself.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    _worker.clear()
    _worker.update(
        config=config,
        meta=meta,
        parent=parent,
        env=TaskEnv(config.task, config.robot, config.image_size, config.camera),
    )
    if config.dagger is not None:
        import torch

        from automa_robot.rollout import Policy

        # Each worker simulates and runs the policy; split the cores between them.
        torch.set_num_threads(max(1, (os.cpu_count() or 1) // max(1, config.workers)))
        _worker["policy"] = Policy.load(config.dagger)


def _run_attempt(episode: int) -> Attempt:
    from automa_robot.episode import run_episode

    if _worker["parent"] is not None and os.getppid() != _worker["parent"]:
        os._exit(1)  # orphaned by a killed parent: stop rather than keep simulating
    config: CollectConfig = _worker["config"]
    started = time.perf_counter()
    seed = episode_seed(config.seed, episode)
    if config.dagger is not None:
        from automa_robot.dagger import run_dagger_episode

        demo = run_dagger_episode(_worker["env"], _worker["policy"], seed, config.expert_share)
    else:
        demo = run_episode(
            _worker["env"],
            seed,
            config.action_noise,
            config.mistakes,
            config.grasp_turn,
            config.turn_mistakes,
            config.turn_first,
            config.top_mistakes,
            config.open_low,
            config.grasp_jitter,
        )
    demo.episode.extra["episode"] = episode
    kept = demo.success or config.dagger is not None
    if kept:
        path = parts_dir(config.out) / f"episode_{episode:08d}.h5"
        write_demo_file(path, demo, _worker["meta"])
    return Attempt(episode, demo.success, demo.num_samples, time.perf_counter() - started, kept)


# -- parent side ---------------------------------------------------------------------------
@contextmanager
def _exclusive(out: Path) -> Iterator[None]:
    lock_path = out.with_name(out.name + ".lock")
    with open(lock_path, "w") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise DatasetError(
                f"{out}: another collect is writing this file; wait for it or use another --out"
            ) from None
        try:
            yield
        finally:
            lock_path.unlink(missing_ok=True)


def _check_compatible(out: Path, meta: DatasetMeta, dagger: bool = False) -> DatasetMeta:
    """The meta new demos of ``out`` are written with: ``meta``, or with --dagger the file's."""
    if not out.exists():
        return meta
    with open_dataset(out) as handle:
        have = read_meta(handle)
    names = ["task", "robot", "camera", "image_size"]
    if not dagger:
        # DAgger episodes are added to the demos the policy learnt from, however those
        # were collected; the file's settings keep describing its expert demos.
        names += [
            "action_noise",
            "mistakes",
            "grasp_turn",
            "turn_mistakes",
            "turn_first",
            "top_mistakes",
            "open_low",
            "grasp_jitter",
        ]
    for name in names:
        if getattr(have, name) != getattr(meta, name):
            raise DatasetError(
                f"{out} holds {name}={getattr(have, name)!r}, not {getattr(meta, name)!r}; "
                "use another --out to start a new dataset"
            )
    return have if dagger else meta


def check_dagger_policy(config: CollectConfig) -> None:
    """DatasetError (one line) unless ``config.dagger`` is a policy that can drive this task."""
    from automa_robot.rollout import Policy, PolicyError

    assert config.dagger is not None
    if not Path(config.dagger).is_file():
        raise DatasetError(f"--dagger {config.dagger}: no such checkpoint; train one first")
    try:
        policy = Policy.load(config.dagger)
    except PolicyError as error:
        raise DatasetError(f"--dagger: {error}") from None
    trained = policy.details
    for name, value in (("task", config.task), ("camera", config.camera)):
        if trained.get(name) != value:
            raise DatasetError(
                f"--dagger {config.dagger} was trained on {name} {trained.get(name)!r}, not "
                f"{value!r}; collect with its {name}"
            )
    if policy.extra_cameras():
        raise DatasetError(
            f"--dagger {config.dagger} reads cameras {', '.join(policy.extra_cameras())} "
            "besides the dataset's; drive with a policy on the dataset camera alone and add "
            "the others afterwards with `automa data add-camera`"
        )


def _pending_parts(parts: Path, stored: set[int], workers_running: bool) -> list[Path]:
    """Finished part files not yet merged; stale temp files from a kill are removed."""
    import h5py

    if not parts.is_dir():
        return []
    pending = []
    for path in sorted(parts.iterdir()):
        if path.name.startswith("."):
            # While workers run, a temp file is a demo being written, not a leftover.
            if not workers_running:
                path.unlink(missing_ok=True)
        elif path.suffix == ".h5":
            episode = int(path.stem.split("_")[-1])
            if episode in stored:
                path.unlink(missing_ok=True)
                continue
            try:
                with h5py.File(path, "r") as handle:
                    handle["data/demo_0"].attrs["episode"]
            except (OSError, KeyError):
                path.unlink(missing_ok=True)  # cannot happen after a rename, but never trust it
                continue
            pending.append(path)
    return pending


def _failed_episodes(parts: Path) -> set[int]:
    log = parts / FAILED_LOG
    if not log.exists():
        return set()
    # A kill can cut the last line short; anything unparsable is just retried.
    return {int(line) for line in log.read_text().split() if line.isdigit()}


def merge_due(waiting: int, stored: int, merge_every: int, since_merge: float) -> bool:
    """Whether `waiting` finished demos should be merged into the `stored` ones now."""
    if waiting <= 0:
        return False
    if waiting >= max(merge_every, stored // MERGE_GROWTH):
        return True
    # A waiting demo is already safe in its part file; the interval only keeps a small
    # dataset current for readers, where a copy is cheap.
    return since_merge > MERGE_INTERVAL and stored < MERGE_GROWTH * merge_every


def _merge(
    config: CollectConfig, meta: DatasetMeta, parts: Path, workers_running: bool = False
) -> int:
    stored = stored_episodes(config.out)
    pending = _pending_parts(parts, stored, workers_running)
    if not pending and config.out.exists():
        return len(stored)
    count = merge_parts(config.out, pending, meta, config.demos)
    for path in pending:
        path.unlink(missing_ok=True)
    return count


ProgressHook = Callable[[CollectReport, Attempt], None]


def collect(config: CollectConfig, on_attempt: ProgressHook | None = None) -> CollectReport:
    """Collect until ``config.out`` holds ``config.demos`` successful demos."""
    config = CollectConfig(**{**asdict(config), "out": Path(config.out)})
    config.out.parent.mkdir(parents=True, exist_ok=True)
    meta = dataset_meta(config)
    if config.dagger is not None:
        check_dagger_policy(config)
    with _exclusive(config.out):
        meta = _check_compatible(config.out, meta, dagger=config.dagger is not None)
        parts = parts_dir(config.out)
        parts.mkdir(exist_ok=True)
        have = _merge(config, meta, parts)
        report = CollectReport(
            out=str(config.out),
            demos=have,
            already=have,
            dagger=None if config.dagger is None else str(config.dagger),
        )
        if have < config.demos:
            seen = stored_episodes(config.out) | _failed_episodes(parts)
            first = max(seen, default=-1) + 1
            _run_attempts(config, meta, parts, report, first, on_attempt)
            report.demos = _merge(config, meta, parts)
        _cleanup(parts)
    return report


def _cleanup(parts: Path) -> None:
    (parts / FAILED_LOG).unlink(missing_ok=True)
    try:
        parts.rmdir()
    except OSError:
        pass


def _run_attempts(
    config: CollectConfig,
    meta: DatasetMeta,
    parts: Path,
    report: CollectReport,
    first_episode: int,
    on_attempt: ProgressHook | None,
) -> None:
    started = time.perf_counter()
    last_merge = started
    have = report.demos
    unmerged = 0

    def record(attempt: Attempt) -> None:
        nonlocal have, unmerged, last_merge
        report.attempts += 1
        report.steps += attempt.steps
        report.seconds = time.perf_counter() - started
        report.successes += attempt.success
        if attempt.kept:
            report.steps_per_demo.append(attempt.steps)
            have += 1
            unmerged += 1
        else:
            with open(parts / FAILED_LOG, "a") as log:
                log.write(f"{attempt.episode}\n")
        report.demos = min(have, config.demos)
        if on_attempt is not None:
            on_attempt(report, attempt)
        since_merge = time.perf_counter() - last_merge
        if merge_due(unmerged, have - unmerged, config.merge_every, since_merge):
            _merge(config, meta, parts, workers_running=config.workers > 1)
            unmerged, last_merge = 0, time.perf_counter()

    episodes = iter(range(first_episode, 2**31))
    if config.workers <= 1:
        _init_worker(config, meta, parent=None)
        try:
            while have < config.demos:
                record(_run_attempt(next(episodes)))
        finally:
            _worker["env"].close()
        return
    with terminate_on_sigterm():
        context = multiprocessing.get_context("spawn")

        def start_pool() -> ProcessPoolExecutor:
            return ProcessPoolExecutor(
                config.workers,
                mp_context=context,
                initializer=_init_worker,
                initargs=(config, meta, os.getpid()),
            )

        pool = start_pool()
        running: dict[Future, int] = {}  # future -> its episode
        lost: list[int] = []  # episodes of a crashed pool, to run again first
        try:
            while have < config.demos:
                # Queue one episode ahead per worker, but never more than the demos still
                # missing: an episode that finishes after the file is full is wasted work.
                crashed = False
                while len(running) < min(config.workers * 2, config.demos - have):
                    episode = lost.pop(0) if lost else next(episodes)
                    try:
                        running[pool.submit(_run_attempt, episode)] = episode
                    except BrokenProcessPool:
                        crashed = True
                        lost.append(episode)
                        break
                done = set() if crashed else wait(running, return_when=FIRST_COMPLETED).done
                for future in done:
                    episode = running.pop(future)
                    try:
                        record(future.result())
                    except BrokenProcessPool:
                        crashed = True
                        lost.append(episode)
                if crashed:
                    lost += running.values()
                    stop_pool(pool, set(running))
                    running = {}
                    lost = _rerun_or_record(sorted(set(lost)), parts, record)
                    report.worker_restarts += 1
                    if report.worker_restarts > MAX_WORKER_RESTARTS:
                        raise DatasetError(
                            f"{config.out}: collection workers crashed ({CRASH_CAUSE}) "
                            f"{report.worker_restarts} times; the {have} demos so far are "
                            "kept; run the same command again to collect the rest"
                        )
                    pool = start_pool()
        finally:
            # A worker mid-episode would otherwise finish it; its part file is disposable.
            stop_pool(pool, set(running))


def _rerun_or_record(
    episodes: list[int], parts: Path, record: Callable[[Attempt], None]
) -> list[int]:
    """The lost episodes to run again: those a crashed worker had not written to a part."""
    again = []
    for episode in episodes:
        part = parts / f"episode_{episode:08d}.h5"
        if not part.exists():
            again.append(episode)
            continue
        # Finished before the crash but never reported: its part is whole (temp + rename).
        with open_dataset(part) as handle:
            attrs = handle["data/demo_0"].attrs
            success = bool(attrs.get("policy_success", True))
            record(Attempt(episode, success, int(attrs["num_samples"]), 0.0, kept=True))
    return again


def describe(report: CollectReport) -> str:
    """One-line human summary of a collect run."""
    data = report.as_json()
    rate = data["success_rate"]
    return (
        f"{report.out}: {report.demos} demos ({report.demos - report.already} new); "
        + ("the policy succeeded in " if report.dagger else "")
        + f"{report.successes}/{report.attempts} episodes"
        + ("" if report.dagger else " succeeded")
        + (f" ({rate:.0%})" if rate is not None else "")
        + (f", {data['mean_steps']:.0f} steps/demo" if data["mean_steps"] else "")
        + (f", {data['env_steps_per_s']:.1f} env steps/s" if data["env_steps_per_s"] else "")
        + (
            f"; workers crashed and were started again {report.worker_restarts} times"
            if report.worker_restarts
            else ""
        )
    )


def report_json(report: CollectReport) -> str:
    """The report as a JSON string."""
    return json.dumps(report.as_json(), indent=2)
