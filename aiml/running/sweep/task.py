"""What a worker does for one run of a sweep: create it, resume it, or find it done; then evaluate it.

:func:`execute` is the same on every executor (a local pool process or a Dask worker): it
calls :mod:`aiml.running.session` as ``aiml explore`` and ``aiml resume`` do, so a sweep's run
file is an ordinary run file, crash-safe in the same way (a kill loses at most the point in
flight, and the rerun replays to bit-for-bit the uninterrupted run). Progress goes to a
:class:`ProgressSink` (a queue, or Dask's event log), the request to stop comes from a
:class:`StopSignal`; both are duck-typed so that the executors can pass their own.

A run file another process still writes (a worker of a killed sweep that has not exited yet,
or one of an external Dask cluster whose client went away) is waited for, not fought over.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

#: Seconds between looks at a run file that another process holds.
LOCK_POLL_S = 0.25
#: One run at a time per process: torch's thread count is per process (Dask workers started with
#: several threads would otherwise run several runs, with one thread count, in one process).
_ONE_RUN_PER_PROCESS = threading.Lock()
#: Fields of the config that may differ between the sweep's plan and a stored run.
MUTABLE_FIELDS = (("run", "budget"), ("run", "out"))


class ProgressSink(Protocol):
    def __call__(self, event: dict[str, Any]) -> None: ...


class StopSignal(Protocol):
    @property
    def requested(self) -> bool: ...


class NeverStop:
    """A :class:`StopSignal` that is never set."""

    requested = False


@dataclass(frozen=True)
class RunTask:
    """One run to bring to its budget: plain data, picklable, the same for every executor."""

    name: str
    path: str  # absolute: a remote worker must see the same path (a shared file system)
    config: dict[str, Any]  # the resolved config (aiml.running.assemble.Resolved.as_dict())
    budget: int
    evaluate: bool


@dataclass
class RunOutcome:
    """How a task ended. ``state``: finished, resumed, skipped, stopped or failed."""

    name: str
    state: str
    n_rows: int
    budget: int
    started_at: int = 0
    error: str | None = None
    exit_code: int = 0
    seconds: float = 0.0
    warnings: list[str] = field(default_factory=list)


def config_differences(stored: dict[str, Any], planned: dict[str, Any], limit: int = 3) -> list[str]:
    """``section.key: stored -> planned`` for fields that differ (budget and out may), at most ``limit``."""
    out: list[str] = []
    for section in sorted(set(stored) | set(planned)):
        a, b = stored.get(section, {}), planned.get(section, {})
        if not isinstance(a, dict) or not isinstance(b, dict):
            if a != b:
                out.append(f"{section}: {a!r} -> {b!r}")
            continue
        for key in sorted(set(a) | set(b)):
            if (section, key) not in MUTABLE_FIELDS and a.get(key) != b.get(key):
                out.append(f"{section}.{key}: {a.get(key)!r} -> {b.get(key)!r}")
    return out[:limit] + ([f"... {len(out) - limit} more"] if len(out) > limit else [])


def stored_as_resolved(stored: dict[str, Any]) -> dict[str, Any]:
    """A run file's config as resuming it would resolve it (fields added since filled in), to compare with a plan.

    A config that no longer resolves (a plugin gone, a field renamed) is compared as stored, so the
    difference is named instead of raising here.
    """
    from aiml.errors import AimlError
    from aiml.running.assemble import resolve

    try:
        return resolve(stored, apply_plant_defaults=False).as_dict()
    except AimlError:
        return stored


def mismatch_message(path: Path, differences: list[str]) -> str:
    return (
        f"{str(path)!r} was made with another config ({'; '.join(differences)}); "
        "give the sweep another --out, or remove that file to run it again"
    )


class _Progress:
    """Loop callback: one event per point."""

    def __init__(self, sink: ProgressSink, name: str, budget: int) -> None:
        self.sink, self.name, self.budget = sink, name, budget

    def on_point(self, report: Any) -> None:
        state = "replaying" if report.replayed else "running"
        self.sink({"run": self.name, "n": int(report.n_rows), "budget": self.budget, "state": state})


def _wait_for_lock(path: Path, sink: ProgressSink, name: str, budget: int, stop: StopSignal) -> bool:
    """Wait while another process writes ``path``; ``False`` if a stop was requested meanwhile."""
    from aiml.store.runfile import RunFile

    told = False
    while path.exists() and RunFile.is_being_written(path):
        if stop.requested:
            return False
        if not told:
            sink({"run": name, "n": 0, "budget": budget, "state": "waiting for its writer"})
            told = True
        time.sleep(LOCK_POLL_S)
    return True


def _final_evaluation(session: Any, sink: ProgressSink, name: str, budget: int) -> None:
    """Evaluate the run at its last point on ``run.eval_targets`` (the plant's first set by default), once."""
    from aiml.analysis.evaluate import load_targets
    from aiml.running.curve import evaluate_and_store

    n = session.learner.n_rows
    target_name, targets = load_targets(
        session.resolved.config.run.eval_targets, session.plugins.plant, session.plugins.problem.d
    )
    if f"{target_name}@{n}" in session.store.evaluations():
        return
    sink({"run": name, "n": n, "budget": budget, "state": "evaluating"})
    evaluate_and_store(session, target_name, targets, during_run=False)


def _evaluator(session: Any) -> Any:
    run = session.resolved.config.run
    if not run.eval_every:
        return None
    from aiml.running.curve import EvaluateEvery

    return EvaluateEvery(session, run.eval_targets, run.eval_every)


def _open(task: RunTask, path: Path) -> tuple[Any, int]:
    """A session for ``task`` (new or reopened) and the rows it held before."""
    from aiml.errors import UsageError
    from aiml.running.assemble import resolve
    from aiml.running.session import create, reopen
    from aiml.store.runfile import RunFile

    if not path.exists():
        config = {**task.config, "run": {**task.config["run"], "budget": task.budget}}
        return create(resolve(config), path), 0
    with RunFile.open(path) as run:
        stored, n_rows = run.config, run.n_rows
    differences = config_differences(stored_as_resolved(stored), task.config)
    if differences:
        raise UsageError(mismatch_message(path, differences))
    return reopen(path, writable=True, budget=max(task.budget, n_rows)), n_rows


def _is_done(session: Any, task: RunTask) -> bool:
    n = session.learner.n_rows
    return session.pending_rows is None and n >= task.budget and session.store.n_rows == n


def _run(task: RunTask, sink: ProgressSink, stop: StopSignal) -> RunOutcome:
    path = Path(task.path)
    if not path.parent.is_dir():
        from aiml.errors import UsageError

        raise UsageError(
            f"the sweep folder {str(path.parent)!r} does not exist on this worker: "
            "the workers must share the sweep's file system"
        )
    if not _wait_for_lock(path, sink, task.name, task.budget, stop) or stop.requested:
        return RunOutcome(task.name, "stopped", 0, task.budget)
    session, before = _open(task, path)
    try:
        warnings = list(session.resolved.warnings)
        done_before = _is_done(session, task)
        sink({"run": task.name, "n": before, "budget": task.budget, "state": "resuming" if before else "starting"})
        stopped = False
        if done_before:
            session.store.set_status("complete")  # e.g. killed after its last point, before it said so
        else:
            callbacks = [_Progress(sink, task.name, task.budget)]
            evaluator = _evaluator(session)
            if evaluator is not None:
                callbacks.append(evaluator)
            from aiml.running.session import explore

            result = explore(session, callbacks, stop)  # type: ignore[arg-type]  # duck-typed StopFlag
            warnings += result.warnings
            stopped = result.stopped_early
        if task.evaluate and not stopped:
            _final_evaluation(session, sink, task.name, task.budget)
        n_rows = session.learner.n_rows
    finally:
        session.close()
    state = "stopped" if stopped else "skipped" if done_before else "resumed" if before else "finished"
    return RunOutcome(task.name, state, n_rows, task.budget, started_at=before, warnings=warnings)


def execute(task: RunTask, sink: ProgressSink | None = None, stop: StopSignal | None = None) -> RunOutcome:
    """Bring ``task``'s run to its budget (and evaluate it); every failure becomes a ``failed`` outcome."""
    from aiml.errors import AimlError

    sink = sink or (lambda event: None)
    stop = stop or NeverStop()
    started = time.perf_counter()
    with _ONE_RUN_PER_PROCESS:
        try:
            outcome = _run(task, sink, stop)
        except AimlError as exc:
            outcome = RunOutcome(task.name, "failed", 0, task.budget, error=str(exc), exit_code=exc.exit_code)
        except Exception as exc:  # a bug or an environment failure: report it with the run, go on with the others
            outcome = RunOutcome(task.name, "failed", 0, task.budget, error=f"{type(exc).__name__}: {exc}", exit_code=1)
    outcome.seconds = time.perf_counter() - started
    if outcome.state in ("failed", "stopped") and not outcome.n_rows:  # ended before it opened its file
        outcome.n_rows = _rows_in(Path(task.path))
    return outcome


def _rows_in(path: Path) -> int:
    """Committed rows of a run file, 0 if there is none or it cannot be read."""
    from aiml.store.runfile import RunFile

    if not path.exists():
        return 0
    try:
        with RunFile.open(path) as run:
            return run.n_rows
    except Exception:
        return 0
