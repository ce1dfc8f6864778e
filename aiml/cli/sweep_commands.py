"""``aiml sweep SPEC``: expand a sweep spec to named runs and run them, locally or on Dask.

Ctrl-C asks every run to finish its current point and save (a second Ctrl-C kills the workers,
each run losing at most its point in flight); SIGTERM does the latter at once. Either way a rerun
of the same command continues where the sweep stopped. See ``docs/sweeps.md``.
"""

from __future__ import annotations

import signal
import time
from pathlib import Path
from typing import Annotated, Any

import typer

from aiml.cli.app import app, stderr_console
from aiml.cli.signals import quiet_swallowed_terminations
from aiml.errors import Terminated, UsageError


def _print_plan(sweep: Any) -> None:
    from rich.console import Console
    from rich.table import Table

    selected = "" if len(sweep.tasks) == len(sweep.planned) else f" (of {len(sweep.planned)})"
    table = Table(title=f"sweep {sweep.spec.name}: {len(sweep.tasks)} runs{selected} in {sweep.folder.root}")
    table.add_column("run")
    table.add_column("budget", justify="right")
    table.add_column("file")
    for task in sweep.tasks:
        table.add_row(task.name, str(task.budget), sweep.states[task.name])
    Console().print(table)


class _Signals:
    """Ctrl-C: the first asks the runs to stop after their point, the second aborts; SIGTERM aborts."""

    def __init__(self, console: Any) -> None:
        self.console = console
        self.executor: Any = None
        self.asked = False
        self.terminated = False

    def hold(self, executor: Any) -> None:
        self.executor = executor

    def on_sigint(self, signum: int, frame: Any) -> None:
        if self.executor is None or self.asked:
            raise KeyboardInterrupt
        self.asked = True
        self.console.print("[yellow]Ctrl-C: every run finishes its current point and saves (press again to abort)[/]")
        self.executor.request_stop()

    def on_sigterm(self, signum: int, frame: Any) -> None:
        self.terminated = True  # the sweep's poll loop checks it if the exception lands where Python ignores it
        raise Terminated


@app.command()
def sweep(
    spec: Annotated[Path, typer.Argument(help="sweep spec (TOML): a base config and the axes; docs/sweeps.md")],
    executor: Annotated[str, typer.Option(help="local (a process pool) or dask (dask.distributed)")] = "local",
    workers: Annotated[
        int | None,
        typer.Option(
            min=1, help="runs at once (local processes, or LocalCluster workers); default: cores / torch threads"
        ),
    ] = None,
    scheduler: Annotated[
        str | None,
        typer.Option(help="--executor dask: a running scheduler, e.g. tcp://host:8786 (default: a LocalCluster)"),
    ] = None,
    out: Annotated[Path | None, typer.Option(help="sweep folder (default: sweeps/<sweep name>)")] = None,
    budget: Annotated[
        int | None, typer.Option(min=1, help="every run's budget instead of the spec's (finished runs are extended)")
    ] = None,
    only: Annotated[
        list[str] | None,
        typer.Option(
            help="run only the runs with these axis values, AXIS=VALUE[,VALUE...] (repeatable; all must match), "
            "e.g. --only seed=4: to split a sweep over sessions or machines"
        ),
    ] = None,
    dry_run: Annotated[bool, typer.Option("--dry-run", help="list the runs and their state; run nothing")] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="no progress display")] = False,
) -> None:
    """Run every point of a sweep spec (one run file each); rerun it to skip finished runs and resume the others."""
    from aiml.running.sweep.runner import EXECUTORS, exit_code, prepare, run_prepared, summary_line

    if executor not in EXECUTORS:
        raise UsageError(f"--executor {executor!r}: choose one of {', '.join(EXECUTORS)}")
    if scheduler is not None and executor != "dask":
        raise UsageError("--scheduler is for --executor dask")
    if scheduler is not None and workers is not None:
        raise UsageError("--workers sizes the LocalCluster; with --scheduler the cluster's own workers run the runs")
    prepared = prepare(spec, out, budget, only)
    if dry_run:
        _print_plan(prepared)
        return
    console = stderr_console()
    signals = _Signals(console)
    previous_int = signal.signal(signal.SIGINT, signals.on_sigint)
    previous_term = signal.signal(signal.SIGTERM, signals.on_sigterm)
    started = time.perf_counter()
    try:
        with quiet_swallowed_terminations():
            outcomes = run_prepared(
                prepared,
                executor,
                workers,
                scheduler,
                console=console,
                quiet=quiet,
                on_executor=signals.hold,
                terminated=lambda: signals.terminated,
            )
    except Terminated:
        console.print("[red]terminated[/] (SIGTERM): the workers were stopped; rerun the same command to continue")
        raise typer.Exit(143) from None
    finally:
        signal.signal(signal.SIGINT, previous_int)
        signal.signal(signal.SIGTERM, previous_term)
    console.print(summary_line(prepared.spec.name, outcomes, time.perf_counter() - started), highlight=False)
    if any(o.state == "stopped" for o in outcomes):
        console.print("stopped early: rerun the same command to continue", highlight=False)
    print(prepared.folder.root)
    code = exit_code(outcomes)
    if code:
        raise typer.Exit(code)
