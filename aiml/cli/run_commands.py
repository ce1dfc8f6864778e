"""``aiml explore`` and ``aiml resume``: run the loop with a progress bar, Ctrl-C and SIGTERM handling."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from aiml.cli.app import app, plant_overrides, raw_config, stderr_console
from aiml.cli.signals import quiet_swallowed_terminations
from aiml.errors import AimlError, Terminated


def _evaluator(session: Any) -> Any:
    """The ``--eval-every`` callback of a session's config, or ``None``; bad targets fail here, before any point."""
    run = session.resolved.config.run
    if not run.eval_every:
        return None
    from aiml.running.curve import EvaluateEvery

    return EvaluateEvery(session, run.eval_targets, run.eval_every)


def _loop_with_progress(session: Any, quiet: bool, evaluator: Any = None) -> Any:
    import contextlib
    import signal

    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from aiml.analysis.evaluate import split_text
    from aiml.running.callbacks import RichProgress
    from aiml.running.loop import StopFlag
    from aiml.running.session import explore
    from aiml.types import error_scale

    stop = StopFlag()
    console = stderr_console()

    def on_sigint(signum: int, frame: Any) -> None:
        if stop.requested:
            raise KeyboardInterrupt
        stop.requested = True
        console.print("[yellow]Ctrl-C: finishing the current point and saving (press again to abort)[/]")

    def on_sigterm(signum: int, frame: Any) -> None:
        # a handler that was there first (a robot driver venting the arm) runs first
        if callable(previous_term) and previous_term not in (signal.default_int_handler,):
            with contextlib.suppress(SystemExit, KeyboardInterrupt):
                previous_term(signum, frame)
        stop.requested = stop.terminated = True  # holds if the exception below lands where Python ignores it
        raise Terminated

    previous = signal.signal(signal.SIGINT, on_sigint)
    previous_term = signal.signal(signal.SIGTERM, on_sigterm)
    try:
        with (
            quiet_swallowed_terminations(),
            Progress(
                TextColumn("[bold]{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                TimeElapsedColumn(),
                TextColumn("{task.fields[status]}"),
                console=console,
                disable=quiet,
                transient=False,
            ) as progress,
        ):
            run = session.resolved.config.run
            units = session.plugins.problem.x_units
            callbacks: list[Any] = [RichProgress(progress, run.budget, session.learner.n_rows, units)]
            if evaluator is not None:
                scale, unit = error_scale(units)

                def show(summary: dict[str, Any]) -> None:
                    progress.console.print(
                        f"n={summary['n_points']}: {summary['targets']} mean error "
                        f"{summary['mean_error'] * scale:.2f} {unit} ({split_text(summary, scale, unit)}; median "
                        f"estimate {summary['median_estimate'] * scale:.2f} {unit}), bound holds at "
                        f"{100 * summary['bound_holds_fraction']:.1f} %",
                        highlight=False,
                    )

                evaluator.on_result = show
                callbacks.append(evaluator)
            result = explore(session, callbacks, stop)
        if stop.terminated:  # the handler's exception was swallowed; the loop stopped at the flag instead
            raise Terminated
    finally:
        signal.signal(signal.SIGINT, previous)
        signal.signal(signal.SIGTERM, previous_term)
    for warning in result.warnings:
        console.print(f"[yellow]warning: {warning}[/]")
    return result


@app.command()
def explore(
    plant: Annotated[str | None, typer.Option(help="plant plugin (plant.name), e.g. planar-arm, sim-arm")] = None,
    forward: Annotated[str | None, typer.Option(help="forward-model plugin (forward.name)")] = None,
    inverse: Annotated[str | None, typer.Option(help="inverse-model plugin (inverse.name)")] = None,
    explorer: Annotated[str | None, typer.Option(help="explorer plugin (explorer.name)")] = None,
    budget: Annotated[int | None, typer.Option(help="number of data points to collect (run.budget)")] = None,
    seed: Annotated[int | None, typer.Option(help="random seed (run.seed)")] = None,
    device: Annotated[str | None, typer.Option(help="torch device: cpu, cuda, cuda:N (run.device)")] = None,
    config: Annotated[Path | None, typer.Option("--config", "-c", help="TOML config file")] = None,
    set_: Annotated[list[str] | None, typer.Option("--set", help="override a field: section.key=value")] = None,
    out: Annotated[Path | None, typer.Option(help="run file (run.out); default runs/<plant>-<time>.h5")] = None,
    eval_every: Annotated[
        int | None, typer.Option(help="evaluate on the plant every K points, held out from the data (run.eval_every)")
    ] = None,
    targets: Annotated[
        str | None, typer.Option(help="targets of --eval-every: grid137 or a (K, d) file (run.eval_targets)")
    ] = None,
    batch: Annotated[
        int | None,
        typer.Option(help="experiments per learner iteration, measured together (run.batch; 1 = the thesis)"),
    ] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="no progress bar")] = False,
) -> None:
    """Learn an inverse model of a plant by active exploration (thesis 5.5)."""
    from aiml.running.assemble import resolve
    from aiml.running.session import create, default_run_path
    from aiml.store.runfile import RunFile

    raw = raw_config(
        config,
        set_,
        {
            "plant.name": plant,
            "forward.name": forward,
            "inverse.name": inverse,
            "explorer.name": explorer,
            "run.budget": budget,
            "run.seed": seed,
            "run.device": device,
            "run.out": str(out) if out else None,
            "run.eval_every": eval_every,
            "run.eval_targets": targets,
            "run.batch": batch,
        },
    )
    resolved = resolve(raw)
    cfg = resolved.config
    path = Path(cfg.run.out) if cfg.run.out else default_run_path(cfg.plugin_name("plant"))
    RunFile.check_creatable(path)
    for warning in resolved.warnings:
        stderr_console().print(f"[yellow]warning:[/] {warning}", highlight=False, soft_wrap=True)
    session = create(resolved, path)
    try:
        evaluator = _evaluator(session)
    except AimlError:
        session.close()
        path.unlink(missing_ok=True)
        raise
    try:
        result = _loop_with_progress(session, quiet, evaluator)
    except BaseException:
        empty = session.store.n_rows == 0
        session.close()
        if empty:  # nothing was committed: leave no file behind (nothing to resume)
            path.unlink(missing_ok=True)
        raise
    session.close()
    state = "stopped early (resume with `aiml resume`)" if result.stopped_early else "finished"
    stderr_console().print(f"{state}: {result.n_rows} points")
    print(path)


@app.command()
def resume(
    run_file: Annotated[Path, typer.Argument(help="run file to continue")],
    budget: Annotated[int | None, typer.Option(help="new total number of points (default: the run's)")] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="no progress bar")] = False,
    set_: Annotated[
        list[str] | None,
        typer.Option("--set", help="change a connection option of the plant: plant.KEY=VALUE (e.g. plant.port)"),
    ] = None,
) -> None:
    """Continue a run from its last checkpoint (replaying rows committed after it)."""
    from aiml.running.session import reopen

    session = reopen(run_file, writable=True, budget=budget, plant_overrides=plant_overrides(set_))
    try:
        result = _loop_with_progress(session, quiet, _evaluator(session))
    finally:
        session.close()
    stderr_console().print(f"{'stopped early' if result.stopped_early else 'finished'}: {result.n_rows} points")
    print(run_file)
