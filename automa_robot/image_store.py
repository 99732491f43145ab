"""Where a dataset's images are held while it trains: in memory, or in files the OS pages in.

A 128-px frame is 49 KB, so 1,800 Sort demos hold some 20 GB of images: more than a
24 GB machine can keep in memory beside the model. On disk, each array is a temporary
file mapped into memory; the kernel keeps what fits in its page cache and reads the rest
back when a batch asks for it, so the process's own memory stays small. Reading a batch
from the mapping gives the same arrays, so a run trains to the same weights either way.

The files are unlinked as soon as they are mapped (the mapping keeps them alive), so a
killed run leaves nothing behind, and their space is reserved up front, so a full disk is
an error on loading and not a crash on the first write. They go in `tempfile`'s
directory ($TMPDIR, else /tmp); point TMPDIR at a disk where /tmp is a RAM disk.
"""

from __future__ import annotations

import math
import mmap
import os
import tempfile
from pathlib import Path

import numpy as np

IMAGE_STORES = ("auto", "memory", "disk")
# `auto` keeps the images in memory while they take at most this share of the memory
# available when loading starts: the model, the optimiser and batches need the rest.
MEMORY_SHARE = 0.5


class ImageStoreError(RuntimeError):
    """The images cannot be placed: one line naming the problem and a fix."""


def available_memory() -> int | None:
    """Bytes of memory the system can give without swapping (Linux's MemAvailable), or None."""
    try:
        with open("/proc/meminfo", encoding="ascii") as meminfo:
            for line in meminfo:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


class ImageStore:
    """Allocates the arrays a dataset's images are copied into."""

    def __init__(self, on_disk: bool, directory: str | Path | None = None) -> None:
        self.on_disk = on_disk
        self.directory = None if directory is None else str(directory)

    @classmethod
    def choose(cls, mode: str, image_bytes: int) -> ImageStore:
        """The store `mode` names; `auto` goes to disk when the images would crowd memory."""
        if mode not in IMAGE_STORES:
            raise ValueError(f"image store must be one of {', '.join(IMAGE_STORES)}, got {mode!r}")
        if mode == "auto":
            available = available_memory()
            on_disk = available is not None and image_bytes > MEMORY_SHARE * available
        else:
            on_disk = mode == "disk"
        return cls(on_disk)

    def empty(self, shape: tuple[int, ...], dtype: np.dtype | type) -> np.ndarray:
        """An uninitialised array of `shape`, held where this store holds images."""
        dtype = np.dtype(dtype)
        size = math.prod(shape) * dtype.itemsize
        if not self.on_disk or size == 0:
            return np.empty(shape, dtype)
        where = self.directory or tempfile.gettempdir()
        descriptor, name = tempfile.mkstemp(prefix="automa-images-", dir=where)
        try:
            os.unlink(name)
            os.posix_fallocate(descriptor, 0, size)
            mapping = mmap.mmap(descriptor, size)
        except OSError as error:
            raise ImageStoreError(
                f"cannot hold {size / 1e9:.1f} GB of images in {where} ({error.strerror}); "
                "free space there or set TMPDIR to a directory with room"
            ) from None
        finally:
            os.close(descriptor)
        return np.frombuffer(mapping, dtype=dtype).reshape(shape)

    def hold(self, array: np.ndarray) -> np.ndarray:
        """`array` itself in memory, or a copy of it on disk."""
        if not self.on_disk:
            return array
        out = self.empty(array.shape, array.dtype)
        out[...] = array
        return out


IN_MEMORY = ImageStore(on_disk=False)
