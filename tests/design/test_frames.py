"""Demo frames from an HDF5 dataset become PNG image parts of the prompt."""

from __future__ import annotations

import base64
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest

from automa_dsl.design import DesignError, encode_png, load_frames
from automa_dsl.design.frames import pick_indices

from .conftest import STACK
from .llm_server import ChatServer, Reply

h5py = pytest.importorskip("h5py")

LIFT_ANSWER = (Path(STACK).parent / "lift.hier").read_text(encoding="utf-8")


def decode_png(data: bytes) -> np.ndarray:
    """Decode the unfiltered 8-bit RGB PNGs that encode_png writes."""
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    position, chunks = 8, dict[bytes, bytes]()
    while position < len(data):
        (length,) = struct.unpack(">I", data[position : position + 4])
        kind = data[position + 4 : position + 8]
        body = data[position + 8 : position + 8 + length]
        (crc,) = struct.unpack(">I", data[position + 8 + length : position + 12 + length])
        assert crc == zlib.crc32(kind + body)
        chunks[kind] = chunks.get(kind, b"") + body
        position += 12 + length
    width, height, depth, colour = struct.unpack(">IIBB", chunks[b"IHDR"][:10])
    assert (depth, colour) == (8, 2)
    rows = np.frombuffer(zlib.decompress(chunks[b"IDAT"]), dtype=np.uint8)
    rows = rows.reshape(height, 1 + width * 3)
    assert not rows[:, 0].any()
    return rows[:, 1:].reshape(height, width, 3)


@pytest.fixture
def dataset(tmp_path: Path) -> Path:
    """A robomimic-layout file: two demos of 10 random 8x6 frames, with instructions."""
    path = tmp_path / "lift.hdf5"
    rng = np.random.default_rng(0)
    with h5py.File(path, "w") as handle:
        for k in range(2):
            demo = handle.create_group(f"data/demo_{k}")
            demo.attrs["instruction"] = "lift the red block"
            demo.create_dataset(
                "obs/agentview_image", data=rng.integers(0, 256, (10, 6, 8, 3), dtype=np.uint8)
            )
            demo.create_dataset("obs/robot0_eef_pos", data=np.zeros((10, 3)))
    return path


def test_png_round_trip() -> None:
    pixels = np.random.default_rng(1).integers(0, 256, (5, 7, 3), dtype=np.uint8)
    assert np.array_equal(decode_png(encode_png(pixels)), pixels)


def test_png_opens_in_pillow() -> None:
    image_module = pytest.importorskip("PIL.Image")
    import io

    pixels = np.arange(4 * 3 * 3, dtype=np.uint8).reshape(4, 3, 3)
    with image_module.open(io.BytesIO(encode_png(pixels))) as image:
        assert image.size == (3, 4) and image.mode == "RGB"
        assert np.array_equal(np.asarray(image), pixels)


@pytest.mark.parametrize(
    ("length", "count", "expected"),
    [(10, 4, [0, 3, 6, 9]), (3, 4, [0, 1, 2]), (10, 1, [0]), (0, 4, [])],
)
def test_frames_spread_from_first_to_last(length: int, count: int, expected: list[int]) -> None:
    assert pick_indices(length, count) == expected


def test_load_frames(dataset: Path) -> None:
    picked = load_frames(dataset, demo=1, count=3)
    assert [f.index for f in picked.frames] == [0, 4, 9]
    assert picked.instruction == "lift the red block"
    with h5py.File(dataset, "r") as handle:
        expected = handle["data/demo_1/obs/agentview_image"][4]
    assert np.array_equal(decode_png(picked.frames[1].png), expected)


@pytest.mark.parametrize(
    ("demo", "key", "says"),
    [
        (7, None, "has no `demo_7`; it holds 2 demos (demo_0, demo_1)"),
        (0, "robot0_eef_pos", "is not an image stream; images here: agentview_image"),
    ],
)
def test_missing_demo_or_stream(dataset: Path, demo: int, key: str | None, says: str) -> None:
    with pytest.raises(DesignError, match=says.replace("(", r"\(").replace(")", r"\)")):
        load_frames(dataset, demo=demo, image_key=key)


def test_not_a_dataset(tmp_path: Path) -> None:
    bogus = tmp_path / "notes.hdf5"
    bogus.write_text("not hdf5")
    with pytest.raises(DesignError, match="cannot read .* as HDF5"):
        load_frames(bogus)
    with pytest.raises(DesignError, match="no such dataset"):
        load_frames(tmp_path / "missing.hdf5")


def test_frames_go_to_the_model_as_image_parts(run_cli, dataset: Path) -> None:
    with ChatServer([Reply(LIFT_ANSWER)]) as server:
        status, _, err = run_cli(
            "design",
            "lift the red block",
            "--example",
            STACK,
            "--backend",
            "openai",
            "--url",
            server.url,
            "--model",
            "vision",
            "--frames",
            str(dataset),
            "--demo",
            "1",
        )
    assert status == 0, err
    content = server.requests[0]["messages"][1]["content"]
    assert content[0]["type"] == "text"
    assert "Frames 0, 3, 6, 9 of 10 from one expert demo (demo_1)" in content[0]["text"]
    assert 'Its instruction was "lift the red block"' in content[0]["text"]
    images = [part["image_url"]["url"] for part in content[1:]]
    assert len(images) == 4 and all(url.startswith("data:image/png;base64,") for url in images)
    first = decode_png(base64.b64decode(images[0].split(",", 1)[1]))
    with h5py.File(dataset, "r") as handle:
        assert np.array_equal(first, handle["data/demo_1/obs/agentview_image"][0])


def test_frame_flags_need_a_dataset(run_cli) -> None:
    status, _, err = run_cli("design", "lift the red block", "--example", STACK, "--demo", "2")
    assert status == 2 and "--demo needs --frames DATASET" in err
