"""Running a sweep: plan it, skip what is done, run the rest on an executor, collect the outcomes.

This is what ``aiml sweep`` calls; it is also usable from Python::

    from aiml.running.sweep.runner import prepare, run_prepared
    sweep = prepare(Path("examples/planar-sweep.toml"), out=None)
    outcomes = run_prepared(sweep, executor="dask", workers=2)

Idempotence comes from the run files themselves: a run whose file holds its budget (with a
checkpoint there and, with ``[sweep] evaluate``, an evaluation) is skipped without starting a
worker; any other is created or resumed by :func:`aiml.running.sweep.task.execute`. A killed
sweep (``kill -9`` included) therefore loses at most the point each run had in flight.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from aiml.errors import Terminated, UsageError
from aiml.running.sweep.plan import SweepFolder, plan_tasks, rows_of, state_of, write_layout
from aiml.running.sweep.progress import SweepProgress
from aiml.running.sweep.spec import SweepSpec, load_spec, render_value
from aiml.running.sweep.task import RunOutcome, RunTask

EXECUTORS = ("local", "dask")
SWEEPS_DIR = Path("sweeps")
#: Seconds the client waits for news before it looks again.
POLL_S = 0.2


class Executor(Protocol):
    """What :mod:`~aiml.running.sweep.local` and :mod:`~aiml.running.sweep.dask_executor` provide."""

    description: str

    def start(self, tasks: list[RunTask]) -> None: ...
    def poll(self, timeout: float) -> tuple[list[dict[str, Any]], list[RunOutcome]]: ...
    def request_stop(self) -> None: ...
    def abort(self) -> None: ...
    def close(self) -> None: ...


@dataclass
class PreparedSweep:
    """A checked spec, its folder, its tasks and the state of each run's file before the sweep.

    ``tasks`` are the runs this sweep executes (all of the spec's, or those ``--only`` selects);
    ``planned`` is every run of the spec, which the folder's index always lists.
    """

    spec: SweepSpec
    folder: SweepFolder
    tasks: list[RunTask]
    states: dict[str, str]
    planned: list[RunTask]

    @property
    def todo(self) -> list[RunTask]:
        return [t for t in self.tasks if self.states[t.name] != "done"]


def cores() -> int:
    """CPU cores this process may use."""
    affinity = getattr(os, "sched_getaffinity", None)
    return len(affinity(0)) if affinity is not None else os.cpu_count() or 1


def default_workers(threads: int) -> int:
    """As many runs at once as the cores hold at ``threads`` torch threads each (at least one)."""
    return max(1, cores() // max(1, threads))


def parse_only(only: list[str] | None, spec: SweepSpec) -> dict[str, set[str]]:
    """``["seed=3,4", "variant=random-box"]`` -> ``{"seed": {"3", "4"}, "variant": {"random-box"}}``, checked."""
    axes = spec.axes
    selection: dict[str, set[str]] = {}
    for item in only or []:
        key, sep, values = item.partition("=")
        key = key.strip()
        if not sep or not key or not values.strip():
            raise UsageError(f"--only {item!r}: write AXIS=VALUE[,VALUE...], e.g. --only seed=4")
        if key not in axes:
            raise UsageError(f"--only {item!r}: the spec has no axis {key!r}; its axes: {', '.join(axes)}")
        wanted = {v.strip() for v in values.split(",") if v.strip()}
        known = [render_value(v) for v in axes[key]]
        unknown = sorted(wanted - set(known))
        if unknown:
            raise UsageError(f"--only {item!r}: {key} has no value {', '.join(unknown)}; it has {', '.join(known)}")
        selection.setdefault(key, set()).update(wanted)
    return selection


def prepare(
    spec_path: Path, out: Path | None, budget: int | None = None, only: list[str] | None = None
) -> PreparedSweep:
    """Read, expand and resolve the spec and look at existing run files; writes nothing.

    ``only`` (``AXIS=VALUE[,VALUE...]`` items, all of which must match) restricts the runs executed,
    e.g. to split a sweep over sessions or machines; the folder's index still lists every run.
    """
    spec = load_spec(spec_path)
    folder = SweepFolder(out if out is not None else SWEEPS_DIR / spec.name)
    if folder.root.exists() and not folder.root.is_dir():
        raise UsageError(f"sweep folder {str(folder.root)!r} is a file, not a folder")
    selection = parse_only(only, spec)
    axes_of = {p.name: p.axes for p in spec.expand()}
    planned = plan_tasks(spec, folder, budget)
    tasks = [
        t for t in planned if all(render_value(axes_of[t.name][key]) in values for key, values in selection.items())
    ]
    return PreparedSweep(spec, folder, tasks, {t.name: state_of(t) for t in tasks}, planned)


def make_executor(kind: str, workers: int, threads: int, scheduler: str | None) -> Executor:
    if kind == "local":
        if scheduler is not None:
            raise UsageError("--scheduler is for --executor dask")
        from aiml.running.sweep.local import LocalExecutor

        return LocalExecutor(workers, threads)
    if kind == "dask":
        try:
            import distributed  # noqa: F401
        except ImportError:
            raise UsageError("--executor dask needs dask.distributed: pip install 'dask[distributed]'") from None
        from aiml.running.sweep.dask_executor import DaskExecutor

        return DaskExecutor(scheduler, workers, threads)
    raise UsageError(f"--executor {kind!r}: choose one of {', '.join(EXECUTORS)}")


def run_prepared(
    sweep: PreparedSweep,
    executor: str = "local",
    workers: int | None = None,
    scheduler: str | None = None,
    console: Any = None,
    quiet: bool = True,
    on_executor: Callable[[Executor], None] | None = None,
    terminated: Callable[[], bool] | None = None,
) -> list[RunOutcome]:
    """Write the folder's spec copy and index, skip finished runs, run the others; one outcome per run.

    ``on_executor`` is called with the executor once it runs (the CLI keeps it to stop or abort it
    on Ctrl-C / SIGTERM). Anything raised while the runs execute (a second Ctrl-C) kills the
    executor's workers first (see :meth:`Executor.abort`) and is raised again. ``terminated`` is
    asked after every poll: true (a SIGTERM whose exception Python swallowed in a weakref callback)
    ends the sweep the same way, with :class:`aiml.errors.Terminated`.
    """
    if console is None:
        from rich.console import Console

        console = Console(stderr=True, quiet=quiet)
    write_layout(sweep.spec, sweep.folder, sweep.planned)
    skipped = {
        t.name: RunOutcome(t.name, "skipped", t.budget, t.budget, started_at=t.budget)
        for t in sweep.tasks
        if sweep.states[t.name] == "done"
    }
    todo = sweep.todo
    start = {t.name: t.budget if t.name in skipped else rows_of(t) for t in sweep.tasks}
    outcomes: dict[str, RunOutcome] = {}
    with SweepProgress(console, sweep.tasks, start, quiet) as display:
        for outcome in skipped.values():
            display.on_outcome(outcome)
        if todo:
            threads = sweep.spec.torch_threads
            count = min(workers or default_workers(threads), len(todo))
            runner = make_executor(executor, count, threads, scheduler)
            display.progress.console.print(
                f"{len(todo)} of {len(sweep.tasks)} runs to do on {runner.description}", highlight=False
            )
            try:
                if on_executor is not None:
                    on_executor(runner)
                runner.start(todo)
                while len(outcomes) < len(todo):
                    events, ended = runner.poll(POLL_S)
                    if terminated is not None and terminated():
                        raise Terminated
                    for event in events:
                        display.on_event(event)
                    for outcome in ended:
                        outcomes[outcome.name] = outcome
                        display.on_outcome(outcome)
            except BaseException:
                runner.abort()
                raise
            runner.close()
    return [outcomes.get(t.name) or skipped[t.name] for t in sweep.tasks]


def summary_line(name: str, outcomes: list[RunOutcome], seconds: float) -> str:
    counts: dict[str, int] = {}
    for outcome in outcomes:
        counts[outcome.state] = counts.get(outcome.state, 0) + 1
    parts = ", ".join(
        f"{counts[s]} {s}" for s in ("finished", "resumed", "skipped", "stopped", "failed") if s in counts
    )
    return f"sweep {name}: {len(outcomes)} runs ({parts}) in {seconds:.0f} s"


def exit_code(outcomes: list[RunOutcome]) -> int:
    """0 unless a run failed; then the largest exit code of the failures (2 bad input, 3 a plant fault)."""
    return max((o.exit_code or 1 for o in outcomes if o.state == "failed"), default=0)
