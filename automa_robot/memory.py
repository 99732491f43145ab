"""Loading a dataset without the C allocator keeping what it frees.

A dataset loads demo by demo: each demo's images are read into a temporary array, copied
into the demo's own and later into the training set. glibc's malloc raises its mmap
threshold to the size of the first such block it frees, so every later block of that size
comes from its heap, and a heap whose freed blocks lie between live ones is not given
back to the system: loading 600 Sort demos (6.6 GB of images) peaked at 14 GB. While
`returning_freed_memory` is active, blocks of 1 MiB and more are mapped on their own and
returned when freed; on leaving, the threshold is set to glibc's own upper bound for it
(what it grows to by itself) and the heap is trimmed. Setting the threshold by hand also
stops glibc from raising its trim threshold with it, which stays at 128 KiB: every large
block freed at the top of the heap would then go back to the system and fault in again on
the next allocation (a batch of 64 images took ten times as long to gather,
`bench/bench_loading.py`), so on leaving the trim threshold is set to twice the mmap
threshold, as glibc's own adjustment keeps it. Elsewhere than glibc it does nothing.
`automa_robot.policy_data` reads demos and builds samples under it (as a decorator), so every
caller of those gets it; the two do not nest.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
from collections.abc import Iterator
from contextlib import contextmanager

M_TRIM_THRESHOLD = -1  # mallopt's parameter numbers, from glibc's malloc.h
M_MMAP_THRESHOLD = -3
WHILE_LOADING = 1 << 20
AFTERWARDS = 32 << 20  # DEFAULT_MMAP_THRESHOLD_MAX on 64-bit glibc


@functools.cache  # find_library runs ldconfig in a subprocess
def _glibc() -> ctypes.CDLL | None:
    name = ctypes.util.find_library("c")
    if name is None:
        return None
    try:
        libc = ctypes.CDLL(name)
    except OSError:
        return None
    # Both are glibc's; other C libraries (macOS, musl) lack one or both.
    return libc if hasattr(libc, "mallopt") and hasattr(libc, "malloc_trim") else None


@contextmanager
def returning_freed_memory() -> Iterator[None]:
    """While active, large freed blocks go back to the system (see the module docstring)."""
    libc = _glibc()
    if libc is None or not libc.mallopt(M_MMAP_THRESHOLD, WHILE_LOADING):
        yield
        return
    try:
        yield
    finally:
        libc.mallopt(M_MMAP_THRESHOLD, AFTERWARDS)
        libc.mallopt(M_TRIM_THRESHOLD, 2 * AFTERWARDS)
        libc.malloc_trim(0)
