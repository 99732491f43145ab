"""``automa replay``: a demo's frames with its labels drawn, as a GIF or a PNG frame strip."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from automa_dsl.cli import CommandError


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``replay`` sub-command."""
    parser = subparsers.add_parser(
        "replay",
        help="draw a demo's labels on its frames (GIF, or a PNG strip)",
        description="Rings mark object labels (black-edged when visible, grey when hidden), "
        "a cross marks the end-effector. A .png output is a strip of --frames frames; "
        "several datasets give one strip per row.",
    )
    parser.add_argument("datasets", type=Path, nargs="+", metavar="DATASET")
    parser.add_argument("--demo", type=int, default=0, help="demo index (default 0)")
    parser.add_argument("-o", "--output", type=Path, required=True, help=".gif or .png")
    parser.add_argument("--frames", type=int, default=6, help="frames per PNG strip")
    parser.add_argument("--scale", type=int, default=3, help="upscale factor")
    parser.add_argument("--fps", type=float, default=20.0, help="GIF frame rate")
    parser.add_argument("--json", action="store_true", help="print what was written as JSON")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Render the GIF or strip."""
    import json

    import numpy as np

    from automa_robot.dataset import DatasetError, open_dataset
    from automa_robot.draw import caption, draw_frame, frame_strip, load_demo

    suffix = args.output.suffix.lower()
    if suffix not in (".gif", ".png"):
        raise CommandError(f"{args.output}: the output must end in .gif or .png")
    if suffix == ".gif" and len(args.datasets) != 1:
        raise CommandError("a GIF shows one demo; pass one DATASET (or write a .png strip)")
    demos = []
    try:
        for path in args.datasets:
            with open_dataset(path) as handle:
                demos.append((path, load_demo(handle, args.demo)))
    except DatasetError as error:
        raise CommandError(str(error)) from None
    except (IndexError, KeyError) as error:
        raise CommandError(f"{path}: {error.args[0]}") from None
    import imageio.v2 as imageio

    args.output.parent.mkdir(parents=True, exist_ok=True)
    temp = args.output.with_name(f".{args.output.name}.tmp{suffix}")
    if suffix == ".gif":
        frames = demos[0][1]
        images = [draw_frame(frames, t, args.scale) for t in range(len(frames.images))]
        imageio.mimsave(temp, images, duration=1000.0 / args.fps, loop=0)  # type: ignore[arg-type]
        count = len(images)
    else:
        rows = [caption(frame_strip(f, args.frames, args.scale), f.instruction) for _, f in demos]
        width = max(r.shape[1] for r in rows)
        rows = [
            np.pad(r, ((0, 0), (0, width - r.shape[1]), (0, 0)), constant_values=255) for r in rows
        ]
        imageio.imwrite(temp, np.concatenate(rows, axis=0))
        count = args.frames * len(rows)
    os.replace(temp, args.output)
    if args.json:
        print(json.dumps({"output": str(args.output), "frames": count}))
    else:
        print(f"wrote {args.output} ({count} frames)")
    return 0
