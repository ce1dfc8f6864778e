"""``--executor dask``: the runs as tasks of dask.distributed, on a ``LocalCluster`` or any scheduler.

Without ``--scheduler`` a ``LocalCluster`` of ``--workers`` processes, one thread each, is
started in this process and closed at the end; with ``--scheduler tcp://host:8786`` the tasks go
to that cluster's workers (started by ``dask worker``, or by dask-jobqueue on SLURM/PBS: see
``docs/sweeps.md``). Workers must see the sweep folder at the same absolute path.

Progress is sent with Dask's own event log (``Worker.log_event`` to a topic this client
subscribes to), so it also arrives from remote workers without a shared file to poll; the stop
request is a ``distributed.Event`` that each run looks at after every point. dask is imported
only when this executor is built, so ``aiml --help`` stays fast.
"""

from __future__ import annotations

import contextlib
import logging
import os
import queue
import signal
import uuid
from typing import Any

from aiml.errors import UsageError
from aiml.running.sweep.local_worker import children_ignore_sigint, thread_environment
from aiml.running.sweep.task import RunOutcome, RunTask, execute

#: Seconds to wait for a scheduler given by ``--scheduler``.
CONNECT_TIMEOUT_S = 15


class _DaskStop:
    """:class:`~aiml.running.sweep.task.StopSignal` backed by a named ``distributed.Event``."""

    def __init__(self, name: str) -> None:
        self.name = name
        self._event: Any = None

    @property
    def requested(self) -> bool:
        from distributed import Event

        if self._event is None:
            self._event = Event(self.name)
        return bool(self._event.is_set())


def run_on_worker(task: RunTask, topic: str, stop_name: str) -> RunOutcome:
    """The Dask task of one run: :func:`~aiml.running.sweep.task.execute` with events to ``topic``."""
    from distributed import get_worker

    worker = get_worker()

    def sink(event: dict[str, Any]) -> None:
        worker.log_event(topic, event)

    return execute(task, sink, _DaskStop(stop_name))


class DaskExecutor:
    """Runs tasks on a dask.distributed cluster: a ``LocalCluster`` (``scheduler=None``) or a running one."""

    def __init__(self, scheduler: str | None, workers: int, threads: int) -> None:
        import dask
        from distributed import Client, LocalCluster

        self._cluster: Any = None
        self._worker_pids: list[int] = []
        if scheduler is not None:
            try:
                self._client: Any = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
            except (OSError, TimeoutError) as exc:
                raise UsageError(f"--scheduler {scheduler!r}: no Dask scheduler answers there ({exc})") from None
            self.description = f"dask: scheduler {scheduler}"
        else:
            environment = {"MALLOC_TRIM_THRESHOLD_": "65536", **thread_environment(threads)}
            saved = {key: os.environ.get(key) for key in environment}
            try:  # the nanny sets these in this process before it spawns a worker; we put them back after
                with dask.config.set({"distributed.nanny.pre-spawn-environ": environment}), children_ignore_sigint():
                    self._cluster = LocalCluster(
                        n_workers=workers,
                        threads_per_worker=1,
                        processes=True,
                        dashboard_address=None,
                        silence_logs=logging.ERROR,
                    )
            finally:
                for key, value in saved.items():
                    if value is None:
                        os.environ.pop(key, None)
                    else:
                        os.environ[key] = value
            self._client = Client(self._cluster)
            self._worker_pids = list(self._client.run(os.getpid).values())
            self.description = (
                f"dask: LocalCluster of {workers} worker process(es) x 1 thread ({self._cluster.scheduler_address})"
            )
        self._log = logging.getLogger("distributed")
        self._log_level = self._log.level
        self._log.setLevel(logging.ERROR)  # its INFO/WARNING lines (a worker lost at kill time) would break the display
        token = uuid.uuid4().hex[:12]
        self._topic, self._stop_name = f"aiml-sweep-{token}", f"aiml-sweep-stop-{token}"
        self._queue: queue.Queue[tuple[str, Any]] = queue.Queue()
        self._client.subscribe_topic(self._topic, lambda event: self._queue.put(("event", event[1])))
        self._tasks: dict[str, RunTask] = {}

    def start(self, tasks: list[RunTask]) -> None:
        for i, task in enumerate(tasks):
            key = f"aiml-run-{self._topic}-{i}"
            self._tasks[key] = task
            future = self._client.submit(run_on_worker, task, self._topic, self._stop_name, key=key, pure=False)
            future.add_done_callback(lambda f: self._queue.put(("done", f)))

    def poll(self, timeout: float) -> tuple[list[dict[str, Any]], list[RunOutcome]]:
        """Progress events and the outcomes of runs that ended, waiting at most ``timeout`` seconds."""
        items = []
        try:
            items.append(self._queue.get(timeout=timeout))
            while True:
                items.append(self._queue.get_nowait())
        except queue.Empty:
            pass
        events, outcomes = [], []
        for kind, item in items:
            if kind == "event":
                events.append(item)
                continue
            task = self._tasks.pop(item.key)
            try:
                outcomes.append(item.result())
            except Exception as exc:  # KilledWorker (its worker died repeatedly), a lost scheduler, ...
                error = f"the Dask task failed ({type(exc).__name__}: {exc}); rerun the sweep to resume it"
                outcomes.append(RunOutcome(task.name, "failed", 0, task.budget, error=error, exit_code=1))
        return events, outcomes

    def request_stop(self) -> None:
        """Runs finish their current point, save and end; runs not started yet end at once."""
        from distributed import Event

        Event(self._stop_name, client=self._client).set()

    def abort(self) -> None:
        """Kill the workers of our LocalCluster; an external cluster's running tasks run on to their end."""
        for pid in self._worker_pids:
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGKILL)
        self._worker_pids = []
        self.close()

    def close(self) -> None:
        from distributed import Event

        with contextlib.suppress(Exception):
            Event(self._stop_name, client=self._client).clear()  # the scheduler keeps a set event forever
        with contextlib.suppress(Exception):
            self._client.unsubscribe_topic(self._topic)
        with contextlib.suppress(Exception):
            self._client.close()
        if self._cluster is not None:
            with contextlib.suppress(Exception):
                self._cluster.close()
            self._cluster = None
        self._log.setLevel(self._log_level)
