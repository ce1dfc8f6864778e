"""``--executor local``: the runs on a pool of processes on this machine (``--workers N``).

Processes are ``spawn``ed (a fork of a process that has started torch's threads is not safe)
and set up by :func:`aiml.running.sweep.local_worker.initialize`. Progress comes back over a
``multiprocessing`` queue, the stop request goes out as a shared event. The pool processes are
reused from run to run; each run sets its own torch thread count when it opens.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import queue
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any

from aiml.running.sweep import local_worker
from aiml.running.sweep.task import RunOutcome, RunTask


class LocalExecutor:
    """A process pool of ``workers`` processes, each limited to ``threads`` native threads."""

    def __init__(self, workers: int, threads: int) -> None:
        self.workers, self.threads = workers, threads
        self.description = f"local: {workers} process{'es' if workers != 1 else ''} x {threads} thread(s)"
        self._context = multiprocessing.get_context("spawn")
        self._events: Any = self._context.Queue()
        self._stop: Any = self._context.Event()
        self._pids: set[int] = set()
        self._pool: ProcessPoolExecutor | None = None
        self._tasks: dict[Future[RunOutcome], RunTask] = {}

    def start(self, tasks: list[RunTask]) -> None:
        self._pool = ProcessPoolExecutor(
            max_workers=max(1, min(self.workers, len(tasks))),
            mp_context=self._context,
            initializer=local_worker.initialize,
            initargs=(self._events, self._stop, os.getpid(), self.threads),
        )
        with local_worker.children_ignore_sigint():  # the pool spawns its processes as tasks are submitted
            for task in tasks:
                self._tasks[self._pool.submit(local_worker.run, task)] = task

    def _drain(self) -> list[dict[str, Any]]:
        events: list[dict[str, Any]] = []
        while True:
            try:
                item = self._events.get_nowait()
            except (queue.Empty, OSError, ValueError):
                return events
            if "pid" in item:
                self._pids.add(int(item["pid"]))
            else:
                events.append(item)

    def poll(self, timeout: float) -> tuple[list[dict[str, Any]], list[RunOutcome]]:
        """Progress events and the outcomes of runs that ended, waiting at most ``timeout`` seconds."""
        done, _ = wait(list(self._tasks), timeout=timeout, return_when=FIRST_COMPLETED)
        outcomes = []
        for future in done:
            task = self._tasks.pop(future)
            try:
                outcomes.append(future.result())
            except Exception as exc:  # the process died under it (a crash, the OOM killer)
                error = f"its pool process died ({type(exc).__name__}: {exc}); rerun the sweep to resume it"
                outcomes.append(RunOutcome(task.name, "failed", 0, task.budget, error=error, exit_code=1))
        return self._drain(), outcomes

    def request_stop(self) -> None:
        """Runs finish their current point, save and end; runs not started yet do not start."""
        self._stop.set()

    def abort(self) -> None:
        """Kill the pool processes this executor started (each run loses at most its point in flight)."""
        self._drain()
        for child in multiprocessing.active_children():
            if child.pid in self._pids:
                child.kill()
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
        with contextlib.suppress(Exception):
            self._events.close()
