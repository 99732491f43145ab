"""Worker pools that stop with their parent: a killed command leaves no process running.

A ``ProcessPoolExecutor`` left by an exception waits for the tasks its workers are running
(a whole episode each), and one whose parent gets SIGTERM leaves them running on their
own, orphaned, taking the cores a rerun needs. Both helpers here end them at once.
"""

from __future__ import annotations

import signal
from collections.abc import Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from contextlib import contextmanager
from typing import Any

CRASH_CAUSE = "MuJoCo's offscreen renderer now and then segfaults a worker"


class WorkerCrashError(RuntimeError):
    """A worker process died mid-task (a crash in native code, not a Python error)."""


@contextmanager
def terminate_on_sigterm() -> Iterator[None]:
    """Turn SIGTERM into KeyboardInterrupt so worker processes are shut down, not orphaned."""

    def handler(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def stop_pool(pool: ProcessPoolExecutor, running: set[Future] | None = None) -> None:
    """Cancel what is queued and end the workers now, mid-task if need be."""
    processes = list((getattr(pool, "_processes", None) or {}).values())
    for future in running or ():
        future.cancel()
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        process.terminate()
        process.join(timeout=5)
