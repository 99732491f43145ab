"""Draw a demo's labels (object points, end-effector) on its frames."""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

import numpy as np
from PIL import Image, ImageDraw

from automa_robot.dataset import demo_names
from automa_robot.palette import PALETTE

EEF_COLOUR = (255, 255, 255)
PLACE_COLOUR = (255, 160, 0)
OBJECT_COLOUR = (255, 255, 255)


@dataclass
class DemoFrames:
    """A demo's frames and the labels to draw on them."""

    images: np.ndarray  # (T, H, W, 3) uint8
    object_names: list[str]
    object_uv: np.ndarray  # (T, K, 2), (u, v) = (column, row)
    object_visible: np.ndarray  # (T, K)
    eef_uv: np.ndarray  # (T, 2)
    eef_visible: np.ndarray  # (T,)
    instruction: str


def load_demo(handle: Any, index: int) -> DemoFrames:
    """Read demo ``index`` of an open dataset; IndexError if there is no such demo."""
    names = demo_names(handle)
    if not 0 <= index < len(names):
        raise IndexError(f"demo {index} out of range: the file has demos 0-{len(names) - 1}")
    demo = handle["data"][names[index]]
    image_keys = [k for k in demo["obs"] if k.endswith("_image")]
    if not image_keys:
        raise KeyError("the dataset has no image observations")
    return DemoFrames(
        images=demo["obs"][image_keys[0]][:],
        object_names=json.loads(demo.attrs["object_names"]),
        object_uv=demo["labels/object_uv"][:],
        object_visible=demo["labels/object_visible"][:],
        eef_uv=demo["labels/eef_uv"][:],
        eef_visible=demo["labels/eef_visible"][:],
        instruction=str(demo.attrs["instruction"]),
    )


def _marker_colour(name: str) -> tuple[int, int, int]:
    if name in PALETTE:
        return tuple(int(255 * c) for c in PALETTE[name])  # type: ignore[return-value]
    return PLACE_COLOUR if name == "bin" else OBJECT_COLOUR


def draw_frame(frames: DemoFrames, t: int, scale: int = 3) -> np.ndarray:
    """Frame ``t`` upscaled by ``scale`` with rings on objects and a cross on the eef."""
    image = Image.fromarray(frames.images[t]).resize(
        (frames.images.shape[2] * scale, frames.images.shape[1] * scale), Image.Resampling.NEAREST
    )
    pen = ImageDraw.Draw(image)
    radius = 2.2 * scale

    def centre(uv: np.ndarray) -> tuple[float, float]:
        # Pixel centres are at integer (u, v); scaled pixels span [c*s, (c+1)*s).
        return ((uv[0] + 0.5) * scale, (uv[1] + 0.5) * scale)

    for k, name in enumerate(frames.object_names):
        x, y = centre(frames.object_uv[t, k])
        width = 2 if frames.object_visible[t, k] else 1
        outline = (0, 0, 0) if frames.object_visible[t, k] else (128, 128, 128)
        pen.ellipse(
            [x - radius - 1, y - radius - 1, x + radius + 1, y + radius + 1],
            outline=outline,
            width=width,
        )
        pen.ellipse(
            [x - radius, y - radius, x + radius, y + radius],
            outline=_marker_colour(name),
            width=width,
        )
        pen.text((x + radius + 2, y - radius - 2), name, fill=(0, 0, 0))
    x, y = centre(frames.eef_uv[t])
    arm = radius * 1.2
    for dx, dy in ((arm, arm), (arm, -arm)):
        pen.line([x - dx, y - dy, x + dx, y + dy], fill=(0, 0, 0), width=3)
        pen.line([x - dx, y - dy, x + dx, y + dy], fill=EEF_COLOUR, width=1)
    return np.asarray(image)


def frame_strip(frames: DemoFrames, count: int, scale: int = 3) -> np.ndarray:
    """``count`` evenly spaced labelled frames side by side, first and last included."""
    steps = np.linspace(0, len(frames.images) - 1, count).round().astype(int)
    return np.concatenate([draw_frame(frames, int(t), scale) for t in steps], axis=1)


def caption(strip: np.ndarray, text: str) -> np.ndarray:
    """``strip`` with a white caption band above it."""
    band = Image.new("RGB", (strip.shape[1], 14), (255, 255, 255))
    ImageDraw.Draw(band).text((4, 1), text, fill=(0, 0, 0))
    return np.concatenate([np.asarray(band), strip], axis=0)
