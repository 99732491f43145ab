"""A robot dataset (+ optional labels file) -> the compiler's `Demos`, split by demo.

`RobotSource` is the robot counterpart of `compiler.sources.SyntheticSource`: a run asks
it for training and validation samples, a `DatasetInfo` record (fingerprint,
normalisation stats, how each input was bound) and validation metrics.

Bindings (what each of the plan's inputs reads, recorded in the checkpoint):
- a text input reads the demo's instruction;
- an image input reads `obs/<Name>_image` when the dataset has it (a camera added with
  `automa data add-camera`, such as `robot0_eye_in_hand`), else the dataset's own camera
  image (`obs/<camera>_image`), resized to the input's size when the two differ. A detect
  label is in the pixels of the camera its module's image source reads (an added camera's
  own `labels/<camera>/`), scaled with that image;
- a vector input reads `obs/<Name>` when the dataset has it, else `obs/robot0_eef_pose`
  for a 7-wide input, else the one observation of its width.

Normalisation: vector observations, vector `field(...)` labels and actions are z-scored
with the training set's mean and std (std floored at `STD_FLOOR`); the policy undoes it
at run time with the stats stored in the checkpoint. Images and pixel labels are raw,
including a point2d module's `field(...)` label (such as `eef_uv`), which is scaled
with the image like a `detect(...)` label. An output typed `action(N, horizon=H)` gets
chunks of the next H actions as its targets (`automa_robot.chunks`).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Collection, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from automa_dsl.model import CategoryType, DetectLabel, FieldLabel, Hierarchy, SlotLabel
from automa_robot.chunks import action_chunks
from automa_robot.image_store import IN_MEMORY, ImageStore, ImageStoreError
from automa_robot.memory import returning_freed_memory
from compiler.batch import Demos
from compiler.checkpoint import DatasetInfo, Stats
from compiler.plan import Plan

STD_FLOOR = 1e-2
EEF_POSE_KEY = "robot0_eef_pose"
IMITATE_KEY = "labels/imitate"  # written by `automa collect --mistakes`
# What training does with the steps of a deliberate miss (DataConfig.mistake_steps).
MISTAKE_STEPS = ("skip", "modules")
# A gripper pointing down is a half turn about a horizontal axis, where axis-angle jumps
# between +pi n and -pi n. Poses are read with the rotation vector on the side of this
# direction (angle in [0, 2 pi)), which is the same rotation and continuous there.
ROTVEC_SIDE = np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0)


def canonical_pose(pose: np.ndarray) -> np.ndarray:
    """(..., 7) eef poses (position, axis-angle, opening) with a continuous rotation vector."""
    pose = np.array(pose, dtype=np.float32, copy=True)
    rotvec = pose[..., 3:6].astype(np.float64)
    angle = np.linalg.norm(rotvec, axis=-1, keepdims=True)
    flip = (rotvec @ ROTVEC_SIDE)[..., None] < 0
    safe = np.where(angle > 1e-9, angle, 1.0)
    pose[..., 3:6] = np.where(flip, rotvec * (1.0 - 2.0 * np.pi / safe), rotvec)
    return pose


class PolicyDataError(ValueError):
    """The dataset cannot feed this plan: one line naming the problem and a fix."""


@dataclass
class DemoRecord:
    """One demo's arrays, before normalisation and splitting."""

    name: str
    seed: int
    instruction: str
    slots: dict[str, str]
    # By input name; emptied when the records become a `Demos` (`records_to_samples`).
    observations: dict[str, np.ndarray]
    actions: np.ndarray
    objects: list[dict[str, tuple[float, float]]]
    fields: dict[str, np.ndarray]
    # Per step, whether to learn from it (`labels/imitate`); None means every step.
    imitate: np.ndarray | None = None
    # As `objects`, in the pixels of each image input that reads an added camera.
    objects_by_image: dict[str, list[dict[str, tuple[float, float]]]] = field(default_factory=dict)
    # Where its images are held; the samples built from it hold theirs the same way.
    store: ImageStore = IN_MEMORY

    def imitated(self, horizon: int) -> np.ndarray:
        """Per step, whether its action chunk lies wholly outside a deliberate miss."""
        if self.imitate is None:
            return np.ones(len(self.actions), dtype=bool)
        covered = action_chunks(self.imitate.reshape(-1, 1), horizon).reshape(len(self.actions), -1)
        return np.asarray(covered.all(axis=1))

    def kept_rows(self, horizon: int) -> np.ndarray:
        """The steps to train on: those whose action chunk lies wholly outside a deliberate miss."""
        return np.flatnonzero(self.imitated(horizon))


@dataclass
class Bindings:
    """Which dataset array each input reads, and the image geometry."""

    inputs: dict[str, str]  # input name -> dataset key (`instruction` for text)
    dataset_image: int  # the dataset's image side
    resize: dict[str, tuple[int, int]] = field(default_factory=dict)  # image input -> (H, W)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {
            "inputs": dict(self.inputs),
            "dataset_image": self.dataset_image,
            "resize": {k: list(v) for k, v in self.resize.items()},
        }


def bind_inputs(
    plan: Plan, obs_keys: dict[str, tuple[int, ...]], camera: str, image: int
) -> Bindings:
    """Choose the dataset key of every input of `plan` (see the module docstring)."""
    inputs: dict[str, str] = {}
    resize: dict[str, tuple[int, int]] = {}
    image_key = f"{camera}_image"
    for item in plan.inputs:
        kind = item.type.kind
        if kind == "text":
            inputs[item.name] = "instruction"
        elif kind == "image":
            if f"{item.name}_image" in obs_keys:
                inputs[item.name] = f"{item.name}_image"
            elif image_key not in obs_keys:
                raise PolicyDataError(
                    f"input `{item.name}` is an image, but the dataset has no `obs/{image_key}`; "
                    "collect it with a camera (automa collect --image 128)"
                )
            else:
                inputs[item.name] = image_key
            size = (item.type.height, item.type.width)  # type: ignore[union-attr]
            if size != (image, image):
                resize[item.name] = size
        else:
            width = item.type.size  # type: ignore[union-attr]
            if item.name in obs_keys and obs_keys[item.name] == (width,):
                inputs[item.name] = item.name
            elif width == 7 and obs_keys.get(EEF_POSE_KEY) == (7,):
                inputs[item.name] = EEF_POSE_KEY
            else:
                same = [k for k, shape in obs_keys.items() if shape == (width,)]
                if len(same) != 1:
                    found = ", ".join(f"{k} {list(s)}" for k, s in sorted(obs_keys.items()))
                    raise PolicyDataError(
                        f"input `{item.name}` is vector({width}), and the dataset has "
                        f"{'no' if not same else 'several'} observation of that width "
                        f"({found}); name the input after the observation it reads"
                    )
                inputs[item.name] = same[0]
    on_camera = [
        i.name for i in plan.inputs if i.type.kind == "image" and inputs[i.name] == image_key
    ]
    if len(on_camera) > 1:
        raise PolicyDataError(
            f"image inputs {', '.join(f'`{n}`' for n in on_camera)} would all read "
            f"`obs/{image_key}`; name each further input after the camera it reads "
            "(`obs/<Name>_image`), adding it with `automa data add-camera` if the dataset lacks it"
        )
    return Bindings(inputs, image, resize)


def _field_keys(plan: Plan, head_type: str) -> set[str]:
    return {
        head.supervision.key
        for head in plan.heads
        if head.type == head_type and isinstance(head.supervision, FieldLabel)
    }


def pixel_field_keys(plan: Plan) -> set[str]:
    """The `field(...)` keys that label point2d modules: pixel locations, never z-scored."""
    return _field_keys(plan, "point2d")


def pixel_field_images(plan: Plan) -> dict[str, str | None]:
    """Each point2d `field(...)` key, with the image input whose pixels its module is in."""
    images: dict[str, str | None] = {}
    readers: dict[str, str] = {}
    for head in plan.heads:
        if head.type != "point2d" or not isinstance(head.supervision, FieldLabel):
            continue
        key, image = head.supervision.key, plan.point_image(head.module)
        if key in images and images[key] != image:
            raise PolicyDataError(
                f"field({key}) labels `{readers[key]}` in pixels of `{images[key]}` and "
                f"`{head.module}` in pixels of `{image}`; a recorded pixel is in one image's "
                f"pixels, so label `{head.module}` from a field of its own image"
            )
        images[key], readers[key] = image, head.module
    return images


def category_field_keys(plan: Plan) -> set[str]:
    """The `field(...)` keys that label category modules: class indices, never z-scored."""
    return _field_keys(plan, "category")


def _resize_images(images: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """(T, 3, h, w) uint8 -> (T, 3, H, W) uint8 with area/bilinear interpolation."""
    import torch
    import torch.nn.functional as F

    tensor = torch.from_numpy(images).float()
    mode = "area" if size[0] < images.shape[2] else "bilinear"
    out = F.interpolate(tensor, size=size, mode=mode)
    return out.round().clamp(0, 255).to(torch.uint8).numpy()


def _open_dataset(path: Path) -> Any:
    from automa_robot.dataset import DatasetError, open_dataset

    try:
        return open_dataset(Path(path))
    except DatasetError as error:
        raise PolicyDataError(f"{error}; pass a dataset written by `automa collect`") from None


def _damaged(path: Path, error: Exception) -> PolicyDataError:
    return PolicyDataError(
        f"{path}: damaged or incomplete dataset ({type(error).__name__}: {error}); collect it again"
    )


@returning_freed_memory()
def read_demos(
    path: Path,
    hierarchy: Hierarchy,
    plan: Plan,
    labels: Path | None = None,
    max_demos: int | None = None,
    occluded_points: bool = False,
    names: Collection[str] | None = None,
    images: str = "auto",
) -> tuple[list[DemoRecord], Bindings, dict[str, Any]]:
    """Every demo of the dataset (or those of `names`) as arrays for `plan`, with its settings.

    With `occluded_points`, a simulator detect label also counts where its object is in frame
    but hidden (by default only where it is seen). `images` says where the images are held
    (`automa_robot.image_store`: auto, memory or disk).
    """
    from automa_robot.dataset import demo_names, read_meta
    from automa_robot.labels import LabelError, module_targets
    from automa_robot.projection import in_frame

    handle = _open_dataset(path)
    label_handle = None
    try:
        meta = read_meta(handle)
        wanted = None if names is None else set(names)
        names = [n for n in demo_names(handle) if wanted is None or n in wanted]
        if max_demos is not None:
            names = names[:max_demos]
        if not names:
            raise PolicyDataError(f"{path} holds no demos; collect some with `automa collect`")
        first = handle["data"][names[0]]
        obs_keys = {k: tuple(first["obs"][k].shape[1:]) for k in first["obs"]}
        bindings = bind_inputs(plan, obs_keys, meta.camera, meta.image_size)
        store = ImageStore.choose(images, _image_bytes(handle, names, plan, bindings, obs_keys))
        if labels is not None:
            label_handle = _open_labels(Path(labels), hierarchy)
        detect_modules = {m.name: m for m in hierarchy.modules if isinstance(m.label, DetectLabel)}
        field_keys = sorted(
            {m.label.key for m in hierarchy.modules if isinstance(m.label, FieldLabel)}
        )
        records: list[DemoRecord] = []
        for name in names:
            group = handle["data"][name]
            try:
                targets = module_targets(hierarchy, group)
            except LabelError as error:
                raise PolicyDataError(
                    f"{path} {name}: {error}; run `automa check {hierarchy.name}.hier --data "
                    f"{path}` for the details"
                ) from None
            if occluded_points:
                for module_name in detect_modules:
                    if module_name in targets:
                        target = targets[module_name]
                        target.mask[:] = in_frame(target.target, meta.image_size, meta.image_size)
            if label_handle is not None:
                targets.update(_stored_targets(label_handle, name, path))
            records.append(
                _record(
                    group,
                    name,
                    hierarchy,
                    plan,
                    bindings,
                    targets,
                    detect_modules,
                    field_keys,
                    store,
                )
            )
        settings = {
            "task": meta.task,
            "robot": meta.robot,
            "camera": meta.camera,
            "image_size": meta.image_size,
            "env_name": meta.env_args.get("env_name"),
        }
        return records, bindings, settings
    except ImageStoreError as error:
        raise PolicyDataError(f"{path}: {error}") from None
    except (KeyError, OSError) as error:
        raise _damaged(path, error) from None
    finally:
        handle.close()
        if label_handle is not None:
            label_handle.close()


def _image_bytes(
    handle: Any, names: list[str], plan: Plan, bindings: Bindings, obs_keys: dict[str, tuple]
) -> int:
    """The bytes the demos' images will take once read for `plan` (resized where bound so)."""
    steps = sum(int(handle["data"][name].attrs["num_samples"]) for name in names)
    per_step = 0
    for item in plan.inputs:
        if item.type.kind != "image":
            continue
        if item.name in bindings.resize:
            per_step += 3 * int(np.prod(bindings.resize[item.name]))
        else:
            per_step += int(np.prod(obs_keys[bindings.inputs[item.name]]))
    return steps * per_step


def demo_seeds(path: Path) -> dict[str, int]:
    """The episode seed of every demo of the dataset, by demo name, reading no arrays."""
    from automa_robot.dataset import demo_names

    handle = _open_dataset(path)
    try:
        return {n: int(handle["data"][n].attrs.get("seed", -1)) for n in demo_names(handle)}
    except (KeyError, OSError) as error:
        raise _damaged(path, error) from None
    finally:
        handle.close()


def _open_labels(path: Path, hierarchy: Hierarchy) -> Any:
    import h5py

    from automa_robot.labels import FORMAT

    if not path.exists():
        raise PolicyDataError(f"{path}: no such labels file; write it with `automa label`")
    try:
        handle = h5py.File(path, "r")
    except OSError:
        raise PolicyDataError(f"{path}: not a readable HDF5 labels file") from None
    if handle.attrs.get("automa_format") != FORMAT:
        handle.close()
        raise PolicyDataError(f"{path}: not an automa labels file (automa_format={FORMAT!r})")
    if handle.attrs.get("hierarchy_hash") != hierarchy.hash:
        handle.close()
        raise PolicyDataError(
            f"{path} was labelled for another version of `{handle.attrs.get('hierarchy')}`; "
            f"label again: automa label DATASET --hierarchy {hierarchy.name}.hier -o {path}"
        )
    return handle


def _stored_targets(handle: Any, name: str, path: Path) -> dict[str, Any]:
    from automa_robot.labels import Target

    if name not in handle:
        raise PolicyDataError(f"the labels file has no `{name}`; label the dataset {path} again")
    found = {}
    for module, entry in handle[name].items():
        classes = tuple(json.loads(entry.attrs["classes"])) if "classes" in entry.attrs else None
        found[module] = Target(
            str(entry.attrs["kind"]), entry["target"][:], entry["mask"][:].astype(bool), classes
        )
    return found


def _record(
    group: Any,
    name: str,
    hierarchy: Hierarchy,
    plan: Plan,
    bindings: Bindings,
    targets: dict[str, Any],
    detect_modules: dict[str, Any],
    field_keys: list[str],
    store: ImageStore = IN_MEMORY,
) -> DemoRecord:
    from automa_robot.labels import _field, label_camera

    steps = int(group.attrs["num_samples"])
    slots = json.loads(group.attrs["slots"])
    observations: dict[str, np.ndarray] = {}
    scales: dict[str, tuple[float, float]] = {}  # image input -> resize factor (x, y)
    for item in plan.inputs:
        key = bindings.inputs[item.name]
        if item.type.kind == "text":
            continue
        array = np.asarray(group["obs"][key][:])
        if item.type.kind == "image":
            array = np.ascontiguousarray(array.transpose(0, 3, 1, 2))
            if item.name in bindings.resize:
                height, width = bindings.resize[item.name]
                scales[item.name] = (width / array.shape[3], height / array.shape[2])
                array = _resize_images(array, (height, width))
            observations[item.name] = store.hold(array)
        else:
            array = array.astype(np.float32)
            observations[item.name] = canonical_pose(array) if key == EEF_POSE_KEY else array
    objects: list[dict[str, tuple[float, float]]] = [{} for _ in range(steps)]
    objects_by_image: dict[str, list[dict[str, tuple[float, float]]]] = {}
    for module_name, module in detect_modules.items():
        target = targets.get(module_name)
        source = hierarchy.module(module.label.module)
        if target is None or source is None or not isinstance(source.label, SlotLabel):
            continue
        object_name = str(slots[source.label.slot])
        image = plan.point_image(module_name) or ""
        camera = label_camera(hierarchy, module, group)
        table = (
            objects
            if camera is None
            else objects_by_image.setdefault(image, [{} for _ in range(steps)])
        )
        uv = np.asarray(target.target, dtype=np.float64)
        # Pixel centres at integers: scaling maps centre c of w pixels to (c + .5) s - .5.
        uv = (uv + 0.5) * np.asarray(scales.get(image, (1.0, 1.0))) - 0.5
        for step in np.flatnonzero(target.mask):
            table[step][object_name] = (float(uv[step, 0]), float(uv[step, 1]))
    fields = {key: _field(group, key).astype(np.float32).reshape(steps, -1) for key in field_keys}
    for key, field_image in pixel_field_images(plan).items():
        if key in fields:
            factor = np.asarray(scales.get(field_image or "", (1.0, 1.0)), dtype=np.float32)
            fields[key] = ((fields[key] + 0.5) * factor - 0.5).astype(np.float32)
    if EEF_POSE_KEY in fields and fields[EEF_POSE_KEY].shape[1] == 7:
        fields[EEF_POSE_KEY] = canonical_pose(fields[EEF_POSE_KEY])
    return DemoRecord(
        name=name,
        seed=int(group.attrs.get("seed", -1)),
        instruction=str(group.attrs["instruction"]),
        slots=slots,
        observations=observations,
        actions=np.asarray(group["actions"][:], dtype=np.float32),
        objects=objects,
        fields=fields,
        imitate=np.asarray(group[IMITATE_KEY][:], dtype=bool) if IMITATE_KEY in group else None,
        objects_by_image=objects_by_image,
        store=store,
    )


def split_demos(
    episode_seeds: Sequence[int], fraction: float, split_seed: int
) -> tuple[list[int], list[int]]:
    """(training, validation) demo indices, whole demos on each side, chosen by episode seed.

    Each episode seed's keyed hash decides its side, so the split does not depend on the
    order demos lie in the file, and a dataset grown by more episodes keeps the demos it held
    out. The share held out is ``fraction`` on average, and at least one demo on each side.
    """
    count = len(episode_seeds)
    if count < 2 or fraction <= 0:
        return list(range(count)), []
    draws = [_split_draw(seed, split_seed) for seed in episode_seeds]
    held = {i for i, draw in enumerate(draws) if draw < fraction}
    ranked = sorted(range(count), key=lambda i: (draws[i], i))
    if not held:
        held.add(ranked[0])
    if len(held) == count:
        held.discard(ranked[-1])
    return [i for i in range(count) if i not in held], sorted(held)


def _split_draw(episode_seed: int, split_seed: int) -> float:
    """A uniform number in [0, 1) fixed by the two seeds."""
    digest = hashlib.blake2b(f"{split_seed}:{episode_seed}".encode(), digest_size=8).digest()
    return int.from_bytes(digest, "big") / 2.0**64


def _stats(value: np.ndarray) -> Stats:
    value = np.asarray(value, dtype=np.float64).reshape(len(value), -1)
    return Stats(
        mean=tuple(float(v) for v in value.mean(axis=0)),
        std=tuple(float(v) for v in value.std(axis=0)),
        min=tuple(float(v) for v in value.min(axis=0)),
        max=tuple(float(v) for v in value.max(axis=0)),
    )


def _field_stats(key: str, value: np.ndarray) -> Stats:
    """`_stats` of a vector field over its finite rows: a row with a NaN is unlabelled."""
    value = np.asarray(value, dtype=np.float64).reshape(len(value), -1)
    labelled = np.isfinite(value).all(axis=1)
    if not labelled.any():
        raise PolicyDataError(
            f"field({key}) has no step without a NaN in the training demos, so the module "
            "it labels has nothing to learn from; write the field's values, or drop the module"
        )
    return _stats(value[labelled])


def z_parameters(stats: Stats) -> tuple[np.ndarray, np.ndarray]:
    """(mean, std) as float32 arrays, std floored so a constant dimension stays finite."""
    mean = np.asarray(stats.mean, dtype=np.float32)
    std = np.maximum(np.asarray(stats.std, dtype=np.float32), STD_FLOOR)
    return mean, std


def _take(values: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """``values[rows]``, without copying when every row is kept (a demo with no miss)."""
    return values if len(rows) == len(values) else values[rows]


def _move_rows(
    kept: list[tuple[DemoRecord, np.ndarray]], name: str, store: ImageStore = IN_MEMORY
) -> np.ndarray:
    """Every record's kept rows of observation `name` in one array of `store`, emptying the records.

    Each record's array is let go as soon as it is copied, so a dataset's images are held
    once (plus one demo), not twice, while the training set is built.
    """
    first = kept[0][0].observations[name]
    shape = (sum(len(rows) for _, rows in kept), *first.shape[1:])
    try:
        out = store.empty(shape, first.dtype)
    except ImageStoreError as error:
        raise PolicyDataError(str(error)) from None
    at = 0
    for record, rows in kept:
        part = _take(record.observations.pop(name), rows)
        out[at : at + len(part)] = part
        at += len(part)
    return out


@returning_freed_memory()
def records_to_samples(
    records: list[DemoRecord], plan: Plan, stats: dict[str, Stats], mistake_steps: str = "skip"
) -> Demos:
    """The records as normalised samples for `plan`; their observations move in (`_move_rows`).

    ``mistake_steps`` "skip" leaves out the steps of deliberate misses; "modules" keeps them
    with their action marked absent (`Demos.action_present`), so only the other heads learn.
    """
    if mistake_steps not in MISTAKE_STEPS:
        raise ValueError(f"mistake_steps must be one of {MISTAKE_STEPS}, got {mistake_steps!r}")
    if not records:
        return Demos([], {}, None, [], {})
    horizon = plan.output_horizon
    action_present = None
    if mistake_steps == "skip":
        kept = [(r, r.kept_rows(horizon)) for r in records]
    else:
        kept = [(r, np.arange(len(r.actions))) for r in records]
        action_present = np.concatenate([r.imitated(horizon) for r in records])
    instructions = [r.instruction for r, rows in kept for _ in rows]
    observations: dict[str, np.ndarray] = {}
    for item in plan.inputs:
        if item.type.kind == "text":
            continue
        store = records[0].store if item.type.kind == "image" else IN_MEMORY
        value = _move_rows(kept, item.name, store)
        if item.type.kind == "vector":
            mean, std = z_parameters(stats[f"obs/{item.name}"])
            value = ((value - mean) / std).astype(np.float32)
        observations[item.name] = value
    mean, std = z_parameters(stats["action"])
    actions = np.concatenate(
        [_take(action_chunks(r.actions, plan.output_horizon), rows) for r, rows in kept]
    )
    actions = ((actions - mean) / std).astype(np.float32)
    objects = [r.objects[step] for r, rows in kept for step in rows]
    objects_by_image = {
        image: [r.objects_by_image[image][step] for r, rows in kept for step in rows]
        for image in records[0].objects_by_image
    }
    fields = {}
    # Pixels keep their units and a category's field holds class indices; only a vector's
    # reals are z-scored.
    raw = pixel_field_keys(plan) | category_field_keys(plan)
    for key in records[0].fields:
        value = np.concatenate([_take(r.fields[key], rows) for r, rows in kept])
        if key in raw:
            fields[key] = value.astype(np.float32)
            continue
        mean, std = z_parameters(stats[f"field/{key}"])
        fields[key] = ((value - mean) / std).astype(np.float32)
    return Demos(
        instructions,
        observations,
        actions,
        objects,
        fields,
        objects_by_image=objects_by_image,
        action_present=action_present,
    )


def _fingerprint(records: list[DemoRecord]) -> str:
    """A digest of the demos' names, instructions, actions and a sample of their observations."""
    digest = hashlib.sha256()
    digest.update(str([r.name for r in records]).encode())
    for record in records:
        digest.update(record.instruction.encode())
        digest.update(np.ascontiguousarray(record.actions).tobytes())
        for key in sorted(record.observations):
            value = np.ascontiguousarray(record.observations[key])
            digest.update(value[:: max(1, len(value) // 8)].tobytes())
    return digest.hexdigest()


def one_class_warnings(hierarchy: Hierarchy, records: list[DemoRecord]) -> list[str]:
    """A warning for every category module of several classes whose training labels are
    all one of them (Sort's four-object hierarchy on can-only demos, say)."""
    warnings = []
    for module in hierarchy.modules:
        if not isinstance(module.type, CategoryType) or not records:
            continue
        classes = module.type.classes
        if isinstance(module.label, SlotLabel):
            seen = {str(r.slots.get(module.label.slot)) for r in records}
        elif isinstance(module.label, FieldLabel) and module.label.key in records[0].fields:
            key = module.label.key
            indices = np.unique(np.concatenate([r.fields[key].ravel() for r in records]))
            seen = {classes[int(i)] if 0 <= int(i) < len(classes) else str(i) for i in indices}
        else:
            continue
        if len(classes) > 1 and len(seen) == 1:
            only = next(iter(seen))
            warnings.append(
                f"module {module.name}: every training label is {only!r} of its "
                f"{len(classes)} classes ({', '.join(classes)}), so it cannot learn to tell "
                "them apart here; add demos of the others, or fine-tune it later on data "
                "that has them"
            )
    return warnings


class RobotSource:
    """A robot dataset as a data source: training and validation demos, stats, metrics."""

    def __init__(
        self,
        path: str | Path,
        hierarchy: Hierarchy,
        plan: Plan,
        *,
        labels: str | Path | None = None,
        val_fraction: float = 0.1,
        split_seed: int = 0,
        max_demos: int | None = None,
        occluded_points: bool = False,
        images: str = "auto",
        mistake_steps: str = "skip",
    ) -> None:
        self.path = Path(path)
        self.plan = plan
        self.labels = Path(labels) if labels is not None else None
        records, self.bindings, self.settings = read_demos(
            self.path, hierarchy, plan, self.labels, max_demos, occluded_points, images=images
        )
        train_rows, val_rows = split_demos([r.seed for r in records], val_fraction, split_seed)
        self.train_records = [records[i] for i in train_rows]
        self.val_records = [records[i] for i in val_rows]
        self.split_seed = split_seed
        self.val_fraction = val_fraction
        self.all_seeds = sorted(r.seed for r in records)
        self.stats = self._stats()
        self._fingerprint = _fingerprint(self.train_records)  # before the images move out
        self.warnings = one_class_warnings(hierarchy, self.train_records)
        self._train = records_to_samples(self.train_records, plan, self.stats, mistake_steps)
        self._val = records_to_samples(self.val_records, plan, self.stats, mistake_steps)

    def _stats(self) -> dict[str, Stats]:
        records = self.train_records
        stats = {"action": _stats(np.concatenate([r.actions for r in records]))}
        for item in self.plan.inputs:
            if item.type.kind == "vector":
                stats[f"obs/{item.name}"] = _stats(
                    np.concatenate([r.observations[item.name] for r in records])
                )
        for key in set(records[0].fields) - pixel_field_keys(self.plan):
            values = np.concatenate([r.fields[key] for r in records])
            stats[f"field/{key}"] = _field_stats(key, values)
        return stats

    def training(self) -> Demos:
        """Samples of the training demos (normalised)."""
        return self._train

    def held_out(self) -> Demos:
        """Samples of the validation demos (the training ones if there are none)."""
        return self._val if len(self._val) else self._train

    def info(self) -> DatasetInfo:
        """The record that goes into checkpoints."""
        return DatasetInfo(
            source=str(self.path),
            fingerprint=self._fingerprint,
            samples=len(self._train),
            details={
                "kind": "robot",
                **self.settings,
                "labels": str(self.labels) if self.labels else None,
                "bindings": self.bindings.to_dict(),
                "train_demos": [r.name for r in self.train_records],
                "val_demos": [r.name for r in self.val_records],
                "val_samples": len(self._val),
                "split_seed": self.split_seed,
                "val_fraction": self.val_fraction,
                "demo_seeds": self.all_seeds,
                "normalised": sorted(self.stats),
                "std_floor": STD_FLOOR,
                "canonical_pose": {"key": EEF_POSE_KEY, "rotvec_side": ROTVEC_SIDE.tolist()},
            },
            normalisation=self.stats,
        )

    def metrics(self, model: Any, demos: Demos) -> dict[str, float]:
        """Validation metrics: the compiler's per-head ones, or the action error of a baseline."""
        return validation_metrics(model, demos)


def validation_metrics(model: Any, demos: Demos, batch_size: int = 128) -> dict[str, float]:
    """Per-head metrics (`compiler.training.evaluate`) and `action_l1` (normalised units)."""
    import torch

    from compiler.batch import make_batch
    from compiler.model import PlanModel
    from compiler.training import evaluate

    found: dict[str, float] = {}
    plan = model.plan
    if isinstance(model, PlanModel):
        found.update(evaluate(model, demos, batch_size))
        # The output's mean absolute error is `action_l1` already; a second pass over the
        # held-out set would double the time validation takes.
        if f"mae/{plan.output}" in found:
            found["action_l1"] = found[f"mae/{plan.output}"]
            return found
    model.eval()
    total, count = 0.0, 0
    with torch.no_grad():
        for begin in range(0, len(demos), batch_size):
            rows = list(range(begin, min(begin + batch_size, len(demos))))
            batch = make_batch(plan, demos, rows)
            prediction = model(batch.inputs).predictions[plan.output]
            error = (prediction - batch.labels[plan.output]).abs().mean(-1)
            present = batch.present.get(plan.output)
            if present is not None:
                error = error[present]
            total += float(error.sum())
            count += len(error)
    found["action_l1"] = total / max(1, count)
    return found
