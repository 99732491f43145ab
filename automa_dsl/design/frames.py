"""Frames of one expert demo from a robomimic-layout HDF5 file, as PNG images for the prompt."""

from __future__ import annotations

import base64
import hashlib
import os
import struct
import zlib
from dataclasses import dataclass
from typing import Any

from automa_dsl.design.errors import DesignError

DEFAULT_FRAME_COUNT = 4


@dataclass(frozen=True)
class Frame:
    """One RGB frame of a demo, PNG-encoded."""

    demo: str
    index: int
    key: str
    width: int
    height: int
    png: bytes

    @property
    def data_url(self) -> str:
        """The frame as a `data:` URL, the form chat-completions image parts take."""
        return "data:image/png;base64," + base64.b64encode(self.png).decode("ascii")

    @property
    def sha256(self) -> str:
        """Digest of the PNG bytes, to name the frame in transcripts without its pixels."""
        return hashlib.sha256(self.png).hexdigest()

    def describe(self) -> str:
        """A one-line description for printed prompts and transcripts."""
        return (
            f"{self.demo}/obs/{self.key} frame {self.index}, "
            f"{self.width}x{self.height} PNG, {len(self.png):,} bytes"
        )


@dataclass(frozen=True)
class DemoFrames:
    """The frames picked from one demo, with the demo's own instruction when it has one."""

    dataset: str
    demo: str
    length: int
    frames: tuple[Frame, ...]
    instruction: str | None = None


def encode_png(pixels: Any) -> bytes:
    """Encode an HxWx3 uint8 array as an 8-bit RGB PNG (no filtering; zlib level 6)."""
    import numpy as np

    array = np.ascontiguousarray(pixels, dtype=np.uint8)
    if array.ndim != 3 or array.shape[2] != 3:
        raise ValueError(f"expected an HxWx3 image, got shape {array.shape}")
    height, width, _ = array.shape
    # Each scanline starts with its filter type; 0 means "none".
    rows = np.concatenate([np.zeros((height, 1), dtype=np.uint8), array.reshape(height, -1)], 1)

    def chunk(kind: bytes, data: bytes) -> bytes:
        body = kind + data
        return struct.pack(">I", len(data)) + body + struct.pack(">I", zlib.crc32(body))

    header = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", header)
        + chunk(b"IDAT", zlib.compress(rows.tobytes(), 6))
        + chunk(b"IEND", b"")
    )


def pick_indices(length: int, count: int) -> list[int]:
    """`count` frame indices spread evenly from the first frame to the last."""
    if length <= 0 or count <= 0:
        return []
    if count == 1:
        return [0]
    count = min(count, length)
    return sorted({round(i * (length - 1) / (count - 1)) for i in range(count)})


def _image_keys(obs: Any) -> list[str]:
    keys = []
    for key in sorted(obs.keys()):
        item = obs[key]
        shape: tuple[int, ...] = tuple(getattr(item, "shape", ()))
        if len(shape) == 4 and shape[3] == 3 and str(getattr(item, "dtype", "")) == "uint8":
            keys.append(key)
    return keys


def _text(value: Any) -> str | None:
    if isinstance(value, bytes):
        return value.decode("utf-8", errors="replace")
    if isinstance(value, str):
        return value
    return None


def load_frames(
    dataset: str | os.PathLike[str],
    demo: int = 0,
    count: int = DEFAULT_FRAME_COUNT,
    image_key: str | None = None,
) -> DemoFrames:
    """Pick `count` frames of `data/demo_<demo>/obs/<image_key>`; raise DesignError if absent."""
    try:
        import h5py
    except ImportError:
        raise DesignError(
            "reading frames needs h5py; install it with `pip install 'automa[robot]'`"
        ) from None
    path = os.fspath(dataset)
    if not os.path.isfile(path):
        raise DesignError(f"no such dataset: `{path}`; pass an HDF5 file written by the robot side")
    try:
        handle = h5py.File(path, "r")
    except OSError as error:
        raise DesignError(
            f"cannot read `{path}` as HDF5 ({error}); is it a dataset file?"
        ) from None
    with handle:
        data = handle.get("data")
        if data is None:
            raise DesignError(f"`{path}` has no `data` group; it is not in robomimic layout")
        name = f"demo_{demo}"
        if name not in data:
            demos = sorted(k for k in data.keys() if k.startswith("demo_"))
            shown = ", ".join(demos[:5]) + (", ..." if len(demos) > 5 else "")
            raise DesignError(
                f"`{path}` has no `{name}`; it holds {len(demos)} demos ({shown or 'none'})"
            )
        group = data[name]
        obs = group.get("obs")
        keys = _image_keys(obs) if obs is not None else []
        if image_key is None:
            if not keys:
                raise DesignError(
                    f"`{path}:{name}/obs` holds no uint8 HxWx3 images; pass --image-key"
                )
            # Prefer the camera robomimic users most often train on, else the first in order.
            image_key = "agentview_image" if "agentview_image" in keys else keys[0]
        elif image_key not in keys:
            raise DesignError(
                f"`{path}:{name}/obs/{image_key}` is not an image stream; "
                f"images here: {', '.join(keys) or 'none'}"
            )
        assert obs is not None
        images = obs[image_key]
        length = int(images.shape[0])
        frames = []
        for index in pick_indices(length, count):
            pixels = images[index]
            frames.append(
                Frame(
                    name,
                    index,
                    image_key,
                    int(pixels.shape[1]),
                    int(pixels.shape[0]),
                    encode_png(pixels),
                )
            )
        instruction = _text(group.attrs.get("instruction"))
        return DemoFrames(path, name, length, tuple(frames), instruction)
