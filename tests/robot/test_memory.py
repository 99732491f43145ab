"""After loading, large blocks are reused from the heap, not returned and faulted in again."""

from __future__ import annotations

import resource

import numpy as np
import pytest

from automa_robot import memory

BLOCK = 3 << 20  # a batch of 64 128-px images
ROUNDS = 40


@pytest.mark.skipif(memory._glibc() is None, reason="the allocator rule is glibc's")
def test_blocks_freed_after_loading_are_reused() -> None:
    with memory.returning_freed_memory():
        np.ones(BLOCK, dtype=np.uint8)
    np.ones(BLOCK, dtype=np.uint8)  # the heap grows to hold one block
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(ROUNDS):
        np.ones(BLOCK, dtype=np.uint8)
    faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before
    # Trimmed at every free, each block would fault in all its pages again.
    assert faults < ROUNDS * (BLOCK // resource.getpagesize()) // 10, faults
