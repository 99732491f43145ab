"""Run the compiler's tests on one torch thread.

The machine's cores are shared: with several processes busy, a second intra-op
thread makes small models many times slower, not faster.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest
import torch


@pytest.fixture(autouse=True)
def one_torch_thread() -> Iterator[None]:
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)
