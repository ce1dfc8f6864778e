"""``aiml evaluate``, ``report``, ``summarize`` and ``experiment``: what a run learned, on the plant."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from aiml.cli.app import app, floats, plant_overrides, print_json, rounded, stderr_console
from aiml.errors import UsageError


# ---------------------------------------------------------------------- evaluate
@app.command()
def evaluate(
    run_file: Annotated[Path | None, typer.Argument(help="run file (default: the newest under runs/)")] = None,
    targets: Annotated[
        str | None,
        typer.Option(
            help="plant target set (e.g. grid137) or a (K, d) .npy/.csv; default: the run's run.eval_targets, "
            "else the plant's first target set"
        ),
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="print one JSON object on stdout")] = False,
    set_: Annotated[
        list[str] | None,
        typer.Option("--set", help="change a connection option of the plant: plant.KEY=VALUE (e.g. plant.port)"),
    ] = None,
    cocontraction: Annotated[
        float | None,
        typer.Option(
            help="co-contraction level p of an inverse with a task parameter (mlp-cocontraction, thesis 5.6): "
            "commands pi(x, p) + p; default its lowest level, 0; stored as <targets>-p<P>@<n>"
        ),
    ] = None,
    control_steps: Annotated[
        int | None,
        typer.Option(
            min=0,
            max=50,
            help="method.control_steps for this evaluation: Gauss-Newton steps refining pi(x) in the forward "
            "model (0 = pi alone, the thesis); default the run's",
        ),
    ] = None,
    control_branches: Annotated[
        int | None,
        typer.Option(
            min=0,
            max=64,
            help="method.control_branches for this evaluation: nearest data commands refined and competing "
            "with pi(x); default the run's",
        ),
    ] = None,
) -> None:
    """Reach targets with the learned inverse on the real plant; store and print the errors."""
    from aiml.analysis.evaluate import load_targets
    from aiml.running.curve import evaluate_and_store
    from aiml.running.session import latest_run, reopen

    path = run_file if run_file is not None else latest_run()
    session = reopen(path, writable=True, plant_overrides=plant_overrides(set_))
    try:
        if session.learner.n_rows == 0:
            raise UsageError(f"{str(path)!r} has no checkpoint yet: nothing learned to evaluate")
        overrides = {
            key: value
            for key, value in (("control_steps", control_steps), ("control_branches", control_branches))
            if value is not None
        }
        if overrides:  # the controller only: what the run learned is unchanged
            session.learner.method = session.learner.method.model_copy(update=overrides)
        spec = targets if targets is not None else session.resolved.config.run.eval_targets
        name, target_array = load_targets(spec, session.plugins.plant, session.plugins.problem.d)
        summary = evaluate_and_store(session, name, target_array, during_run=False, cocontraction=cocontraction)
    finally:
        session.close()
    if as_json:
        print_json(summary)
        return
    from aiml.types import error_scale

    scale, unit = error_scale(summary["units"])
    from rich.table import Table

    at_p = f", p = {rounded(summary['parameters'], 3)}" if "parameters" in summary else ""
    table = Table(title=f"{name}: {summary['n_targets']} targets, {summary['n_points']} points{at_p}")
    table.add_column("statistic")
    table.add_column(f"value ({unit})", justify="right")
    for key in ("mean_error", "std_error", "median_error", "max_error", "mean_estimate", "median_estimate"):
        table.add_row(key.replace("_", " "), f"{summary[key] * scale:.3f}")
    inside = summary["inside_xc_targets"]
    for count, side in ((inside, "inside"), (summary["n_targets"] - inside, "outside")):
        value = summary[f"{side}_xc_mean_error"]
        table.add_row(f"mean error, {count} targets {side} X~_c", "-" if value is None else f"{value * scale:.3f}")
    table.add_row("bound holds", f"{100 * summary['bound_holds_fraction']:.1f} %")
    table.add_row("settled", f"{100 * summary['settled_fraction']:.1f} %")
    table.add_row("controller", controller_text(summary))
    from rich.console import Console

    console = Console()
    console.print(f"run file: {path}", highlight=False, soft_wrap=True)
    console.print(table)
    held = 100 * summary["bound_holds_fraction"]
    wanted = 100 * summary.get("bound_coverage_target", 0.95)
    floor = [float(f) for f in summary.get("bound_floor", [])]
    floor_text = f", floor = {rounded(floor, 6)} {summary.get('units', '')}".rstrip() if any(floor) else ""
    console.print(
        f"the error estimate bounded the true error at {held:.1f} % of the {summary['n_targets']} "
        f"targets (held out from the data; beta = {rounded(summary.get('beta', []), 3)}{floor_text})",
        highlight=False,
        soft_wrap=True,
    )
    if held < wanted:
        stderr_console().print(
            f"[yellow]warning:[/] below the {wanted:.0f} % the bound was calibrated for (method.bound_coverage): "
            "the plant may not be as smooth as the kernel assumes (docs/choosing-settings.md)",
            soft_wrap=True,
        )


def controller_text(summary: dict[str, object]) -> str:
    """How the evaluation chose its commands (``method.control_steps``, ``method.control_branches``)."""
    steps, branches = summary.get("control_steps", 0), summary.get("control_branches", 0)
    if not steps and not branches:
        return "pi(x) (the thesis)"
    return f"refined ({steps} steps, {branches} branches)"


# ---------------------------------------------------------------------- report
@app.command()
def report(
    run_file: Annotated[Path | None, typer.Argument(help="run file (default: the newest under runs/)")] = None,
    out: Annotated[Path | None, typer.Option(help="output folder (default: <run file without .h5>-report)")] = None,
    targets: Annotated[
        str | None,
        typer.Option(
            help="plant target set (e.g. grid137) or a (K, d) .npy/.csv; default: the run's run.eval_targets, "
            "else the plant's first target set"
        ),
    ] = None,
    snapshots: Annotated[int, typer.Option(min=1, max=24, help="panels of the exploration figure (6.2)")] = 8,
    grid: Annotated[int, typer.Option(min=20, max=400, help="map resolution (points per axis)")] = 120,
    curve: Annotated[
        bool,
        typer.Option(
            help="without --eval-every data, evaluate the kept checkpoints on the plant for the learning curve"
        ),
    ] = True,
    as_json: Annotated[bool, typer.Option("--json", help="print the summary as one JSON object")] = False,
) -> None:
    """Figures of thesis chapter 6 for one run (PNG) and an index.html that shows them."""
    from aiml.analysis.report import build_report
    from aiml.running.session import latest_run

    path = run_file if run_file is not None else latest_run()
    if not path.is_file():
        raise UsageError(f"run file {str(path)!r} does not exist")
    folder = out if out is not None else path.with_name(path.stem + "-report")
    console = stderr_console()
    with console.status("report") as status:
        result = build_report(
            path,
            folder,
            targets=targets,
            snapshots=snapshots,
            grid=grid,
            curve_from_checkpoints=curve,
            log=lambda message: status.update(message),
        )
    for note in result.notes:
        console.print(f"[yellow]note: {note}[/]")
    if as_json:
        print_json(
            {**result.summary, "index": str(result.index), "figures": {k: str(v) for k, v in result.figures.items()}}
        )
        return
    console.print(f"{len(result.figures)} figures in {folder}")
    print(result.index)


# ---------------------------------------------------------------------- summarize
@app.command()
def summarize(
    run_files: Annotated[list[str], typer.Argument(help="run files or quoted globs ('runs/sim-arm-*.h5')")],
    targets: Annotated[
        str | None, typer.Option(help="target set whose evaluations to summarise (default: the runs' own)")
    ] = None,
    out: Annotated[Path | None, typer.Option(help="write the summary as JSON to this file")] = None,
    plot: Annotated[Path | None, typer.Option(help="draw the curve (mean +- std over runs) to this PNG")] = None,
    coverage: Annotated[
        str | None, typer.Option(help="also the share of the true reachable set inside X_c at these c, e.g. 0.02,0.003")
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="print the summary as one JSON object")] = False,
) -> None:
    """Mean +- std over runs (seeds) of the final reaching error and of the learning curve.

    Given one sweep folder (``aiml sweep``'s ``--out``), the same per value of each of its axes.
    """
    from aiml.analysis import summary as summary_module
    from aiml.analysis.sweep_summary import is_sweep_folder

    if len(run_files) == 1 and is_sweep_folder(Path(run_files[0])):
        _summarize_sweep(Path(run_files[0]), targets, out, plot, floats(coverage, "--coverage"), as_json)
        return
    data = summary_module.summarize(summary_module.expand(run_files), targets, floats(coverage, "--coverage"))
    if out is not None:
        out.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")
    if plot is not None and data["curve"]["n"]:
        summary_module.plot(data, plot)
    if as_json:
        print_json(data)
        return
    from rich.console import Console
    from rich.table import Table

    from aiml.types import error_scale

    scale, unit = error_scale(data["units"])
    table = Table(title=f"{data['targets']}: {data['n_runs']} runs")
    table.add_column("statistic")
    table.add_column("mean +- std over runs", justify="right")
    for key, stats in data["final"].items():
        if key.endswith("fraction") or key.startswith("coverage"):
            table.add_row(key.replace("_", " "), f"{100 * stats['mean']:.1f} +- {100 * stats['std']:.1f} %")
        else:
            table.add_row(
                f"{key.replace('_', ' ')} ({unit})", f"{stats['mean'] * scale:.3f} +- {stats['std'] * scale:.3f}"
            )
    console = Console()
    console.print(table)
    curve = data["curve"]
    if curve["n"]:
        rows = Table(title="learning curve (n common to all runs)")
        for name in ("n", f"mean error ({unit})", f"mean estimate ({unit})", "bound holds"):
            rows.add_column(name, justify="right")
        for i, n in enumerate(curve["n"]):
            rows.add_row(
                str(n),
                f"{curve['mean_error']['mean'][i] * scale:.3f} +- {curve['mean_error']['std'][i] * scale:.3f}",
                f"{curve['mean_estimate']['mean'][i] * scale:.3f}",
                f"{100 * curve['bound_holds_fraction']['mean'][i]:.1f} %",
            )
        console.print(rows)


def _summarize_sweep(
    folder: Path, targets: str | None, out: Path | None, plot: Path | None, levels: list[float] | None, as_json: bool
) -> None:
    """``aiml summarize SWEEPDIR``: one table per axis, a row per value, mean +- std at each evaluated n."""
    from aiml.analysis.sweep_summary import plot_sweep, shown_n, summarize_sweep

    data = summarize_sweep(folder, targets, levels)
    if out is not None:
        out.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")
    if plot is not None:
        plot_sweep(data, plot)
    for name, why in data["missing"].items():
        stderr_console().print(f"[yellow]note:[/] {name} not summarised: {why}", highlight=False, soft_wrap=True)
    if as_json:
        print_json(data)
        return
    from rich.console import Console
    from rich.table import Table

    from aiml.types import error_scale

    scale, unit = error_scale(data["units"])
    console = Console()
    console.print(
        f"sweep {data['sweep']}: {data['n_runs']} of {data['n_planned']} runs, {data['targets']} mean reaching "
        f"error ({unit}), mean +- std over the runs with each value",
        highlight=False,
    )
    for axis, rows in data["axes"].items():
        ns = sorted({n for row in rows if row["n_runs"] for n in row["curve"]["n"]})
        ns = shown_n(ns)
        field = data["fields"].get(axis, axis)
        table = Table(title=axis if field == axis else f"{axis} ({field})")
        table.add_column("value", no_wrap=True)
        table.add_column("runs", justify="right")
        for n in ns:
            table.add_column(f"n={n}", justify="right", no_wrap=True)
        table.add_column("bound holds", justify="right")
        for row in rows:
            cells = []
            for n in ns:
                curve = row.get("curve", {"n": []})
                if n in curve["n"]:
                    i = curve["n"].index(n)
                    mean, std = curve["mean_error"]["mean"][i], curve["mean_error"]["std"][i]
                    cells.append(f"{mean * scale:.1f} +- {std * scale:.1f}")
                else:
                    cells.append("-")
            holds = row.get("final", {}).get("bound_holds_fraction")
            table.add_row(row["label"], str(row["n_runs"]), *cells, f"{100 * holds['mean']:.1f} %" if holds else "-")
        console.print(table)


@app.command()
def experiment(
    name: Annotated[str, typer.Argument(help="out-of-center, attractor, reachable-forward, hybrid or cocontraction")],
    run_file: Annotated[Path | None, typer.Argument(help="run file (default: the newest under runs/)")] = None,
    out: Annotated[Path | None, typer.Option(help="figure folder (default: <run file without .h5>-<name>)")] = None,
    at: Annotated[
        str | None,
        typer.Option(help="learner state(s) to use: kept checkpoints n, comma-separated (default: the latest)"),
    ] = None,
    centre: Annotated[str | None, typer.Option(help="out-of-center: start position x,y (plant units)")] = None,
    size: Annotated[float | None, typer.Option(help="out-of-center: side of the target square (plant units)")] = None,
    points_per_dim: Annotated[
        int, typer.Option(min=2, max=200, help="reachable-forward: grid points per input (thesis: 25)")
    ] = 25,
    c: Annotated[
        float | None,
        typer.Option("--c", help="reachable-forward: error certainty c (plant units; default: the run's method.c)"),
    ] = None,
    kp: Annotated[float, typer.Option(help="hybrid: feedback gain K_p on l / l_opt (-; thesis 0.1)")] = 0.1,
    kd: Annotated[float, typer.Option(help="hybrid: feedback gain K_d on dl/dt (s/m; thesis 0.05)")] = 0.05,
    targets: Annotated[
        str | None,
        typer.Option(
            help="a set name or a (K, d) file: hybrid: reaching targets (default: the run's); "
            "cocontraction: postures (default: spread over the reached data)"
        ),
    ] = None,
    max_targets: Annotated[
        int | None,
        typer.Option(
            min=1, help="hybrid: reach at most this many targets; cocontraction: postures (default 4) (count)"
        ),
    ] = None,
    pulse_force: Annotated[
        float, typer.Option(min=0.0, help="hybrid: magnitude of the disturbance pulse at the hand (N)")
    ] = 10.0,
    pulse_duration: Annotated[float, typer.Option(min=0.0, help="hybrid: duration of the pulse (s)")] = 0.1,
    recovery_tol: Annotated[
        float, typer.Option(min=0.0, help="hybrid: recovery/arrival tolerance around the end point (plant units)")
    ] = 1e-3,
    levels: Annotated[
        str | None,
        typer.Option(help="cocontraction: the co-contraction levels p, comma-separated (default: 5 over [0, p_max])"),
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="print the summary as one JSON object")] = False,
) -> None:
    """The motor-control experiments of thesis chapter 6; results go into the run file, figures into --out."""
    from aiml.analysis.experiments import NAMES, run_experiment
    from aiml.running.session import latest_run

    if name not in NAMES:
        raise UsageError(f"unknown experiment {name!r}; choose one of: {', '.join(NAMES)}")
    path = run_file if run_file is not None else latest_run()
    folder = out if out is not None else path.with_name(f"{path.stem}-{name}")
    stages = [int(v) for v in floats(at, "--at") or []] if at else None
    console = stderr_console()
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    with Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.percentage:>5.1f} %"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=console,
        disable=as_json,
    ) as progress:
        task = progress.add_task(name, total=1.0)
        result = run_experiment(
            name,
            path,
            folder,
            at=stages,
            centre=floats(centre, "--centre"),
            size=size,
            points_per_dim=points_per_dim,
            c=c,
            kp=kp,
            kd=kd,
            targets=targets,
            max_targets=max_targets,
            pulse_force=pulse_force,
            pulse_duration=pulse_duration,
            recovery_tol=recovery_tol,
            levels=floats(levels, "--levels"),
            log=lambda message: progress.update(task, description=message),
            progress=lambda fraction: progress.update(task, completed=fraction),
        )
        progress.update(task, completed=1.0, description=name)
    if as_json:
        print_json({**result.summary, "figures": {k: str(v) for k, v in result.figures.items()}})
        return
    console.print_json(data=rounded(result.summary))
    console.print(f"{len(result.figures)} figures in {folder}")
    print(folder)
