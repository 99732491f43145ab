"""Finding `.hier` files and writing files atomically."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterable
from pathlib import Path

HIER_SUFFIX = ".hier"


class MissingPath(Exception):
    """A path given on the command line does not exist."""


def collect_hier_files(paths: Iterable[str]) -> list[Path]:
    """Expand files and folders (recursively, skipping hidden ones) into `.hier` files."""
    found: list[Path] = []
    for raw in paths:
        path = Path(raw)
        if path.is_dir():
            for root, dirs, files in os.walk(path):
                dirs[:] = sorted(d for d in dirs if not d.startswith("."))
                found.extend(
                    Path(root) / name for name in sorted(files) if name.endswith(HIER_SUFFIX)
                )
        elif path.exists() or path.is_symlink():
            found.append(path)
        else:
            raise MissingPath(f"no such file or folder: `{raw}`")
    return found


def _current_umask() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return umask


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write `data` to `path` so that readers see the old file or the new one, never half."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    # mkstemp makes 0600 files; keep an existing file's mode, else honour the umask.
    mode = target.stat().st_mode & 0o777 if target.exists() else 0o666 & ~_current_umask()
    handle, temp_name = tempfile.mkstemp(
        prefix=f".{target.name}.", suffix=".tmp", dir=target.parent
    )
    try:
        with os.fdopen(handle, "wb") as stream:
            stream.write(data)
            stream.flush()
            os.fsync(stream.fileno())
        os.chmod(temp_name, mode)
        os.replace(temp_name, target)
    except BaseException:
        try:
            os.unlink(temp_name)
        except FileNotFoundError:
            pass
        raise


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write UTF-8 text atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))
