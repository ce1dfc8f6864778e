"""The process side of the local executor: set up a pool process, then run tasks in it.

:func:`initialize` runs first in every pool process (``spawn``ed, so before numpy is imported):
it limits the BLAS/OpenMP threads to the sweep's ``torch_threads`` as Dask's nanny does for its
workers (so both executors compute with the same thread counts and give the same numbers),
leaves Ctrl-C to the parent (which asks the runs to stop after their current point), and
watches the parent: when it dies (``kill -9`` of the sweep) the process exits at once, like a
killed run, instead of writing on and holding its run file's lock.

This module imports nothing heavy at import time.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
import time
from collections.abc import Iterator
from typing import Any

#: Environment variables that size the native thread pools of numpy/scipy (OpenBLAS, MKL, OpenMP).
THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
#: Seconds between looks at whether the parent is still there.
PARENT_POLL_S = 0.2

_events: Any = None
_stop: Any = None


def thread_environment(threads: int) -> dict[str, str]:
    return {name: str(threads) for name in THREAD_VARIABLES}


@contextlib.contextmanager
def children_ignore_sigint() -> Iterator[None]:
    """Processes started inside this block begin with SIGINT ignored (kept across exec, and Python then
    installs no KeyboardInterrupt handler). A Ctrl-C in a terminal goes to the whole process group; it
    must reach only the sweep's own process, which asks the runs to stop after their current point."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _watch_parent(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(PARENT_POLL_S)
    os._exit(1)  # the sweep is gone: stop as a killed run would (the file stays consistent)


def initialize(events: Any, stop: Any, parent: int, threads: int) -> None:
    """Pool initializer: thread limits, SIGINT ignored, parent watch; announces the pid on ``events``."""
    global _events, _stop
    os.environ.update(thread_environment(threads))
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True, name="aiml-parent-watch").start()
    _events, _stop = events, stop
    events.put({"pid": os.getpid()})


class _EventStop:
    """:class:`~aiml.running.sweep.task.StopSignal` backed by the pool's shared ``multiprocessing.Event``."""

    def __init__(self, event: Any) -> None:
        self.event = event

    @property
    def requested(self) -> bool:
        return bool(self.event.is_set())


def run(task: Any) -> Any:
    """Execute one :class:`~aiml.running.sweep.task.RunTask` in this pool process."""
    from aiml.running.sweep.task import execute

    return execute(task, _events.put, _EventStop(_stop))
