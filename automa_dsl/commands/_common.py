"""Helpers shared by the sub-commands."""

from __future__ import annotations

import os
import sys
from pathlib import Path

from automa_dsl.cli import CommandError
from automa_dsl.files import MissingPath, collect_hier_files


def use_color(stream: object | None = None) -> bool:
    """Colour only for a terminal (stdout by default), and never when NO_COLOR is set."""
    isatty = getattr(stream if stream is not None else sys.stdout, "isatty", None)
    return bool(isatty and isatty()) and "NO_COLOR" not in os.environ


def hier_files(paths: list[str]) -> list[Path]:
    """The `.hier` files named by FILE|DIR arguments, or a one-line error."""
    try:
        files = collect_hier_files(paths)
    except MissingPath as error:
        raise CommandError(str(error)) from None
    if not files:
        raise CommandError(f"no .hier files in {', '.join(paths)}")
    return files
