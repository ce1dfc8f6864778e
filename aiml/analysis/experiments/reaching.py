"""Reaching experiments with trajectories: out-of-center reaching (6.5) and the attractor property (6.6)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from aiml.analysis.experiments import ExperimentResult
from aiml.errors import UsageError
from aiml.method.estimate import error_estimate
from aiml.protocols import RecordsTrajectories
from aiml.types import Trajectory

#: Unit square corners and edge midpoints, counter-clockwise from the lower left (targets 1-8 of 6.17).
SQUARE = np.array([[-1, -1], [0, -1], [1, -1], [1, 0], [1, 1], [0, 1], [-1, 1], [-1, 0]], dtype=float)


def _open(path: Path, n: int | None) -> Any:
    from aiml.running.session import reopen

    session = reopen(path, writable=False, at=n)
    plant = session.plugins.plant
    if not isinstance(plant, RecordsTrajectories):
        session.close()
        raise UsageError(
            f"plant {session.resolved.config.plugin_name('plant')!r} records no trajectories "
            "(it has no trajectory(u, start) method): the reaching experiments need one"
        )
    if session.plugins.problem.d != 2:
        session.close()
        raise UsageError("the reaching experiments draw 2-D outcomes; this plant's outcome is not 2-D")
    return session


def _defaults(plant: Any, name: str) -> dict[str, Any]:
    """The plant's suggested options of experiment ``name`` (:class:`~aiml.protocols.HasExperimentDefaults`)."""
    from aiml.protocols import HasExperimentDefaults

    if not isinstance(plant, HasExperimentDefaults):
        return {}
    return dict(plant.experiment_defaults.get(name, {}))


def _pi(session: Any, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Commands ``pi(x)`` ``(K, m)`` and the estimates ``eps_beta(x)`` ``(K,)``."""
    est = error_estimate(
        np.atleast_2d(x),
        session.learner.controller(),
        session.plugins.forward,
        session.learner.bound,
        session.resolved.config.run.device,
    )
    return est.u, est.eps


def speed(trajectory: Trajectory) -> np.ndarray:
    """Speed ``||dx/dt||`` ``(T,)`` along a trajectory (plant units per second)."""
    if len(trajectory.t) < 2:
        return np.zeros(len(trajectory.t))
    speed: np.ndarray = np.linalg.norm(np.gradient(trajectory.x, trajectory.t, axis=0), axis=1)
    return speed


def farthest_points(points: np.ndarray, count: int, first: np.ndarray) -> np.ndarray:
    """``count`` rows of ``points`` spread by farthest-point sampling, starting nearest to ``first``."""
    chosen = [int(np.argmin(np.linalg.norm(points - first, axis=1)))]
    distance = np.linalg.norm(points - points[chosen[0]], axis=1)
    while len(chosen) < min(count, len(points)):
        chosen.append(int(np.argmax(distance)))
        distance = np.minimum(distance, np.linalg.norm(points - points[chosen[-1]], axis=1))
    return points[chosen]


def _store(path: Path, name: str, arrays: dict[str, np.ndarray], attrs: dict[str, Any]) -> None:
    from aiml.store.runfile import RunFile

    with RunFile.open(path, writable=True) as store:
        store.write_experiment(name, arrays, attrs)


# ---------------------------------------------------------------------- out-of-center reaching (6.5)
def out_of_center(
    path: Path,
    out: Path,
    at: Sequence[int] | None = None,
    centre: Sequence[float] | None = None,
    size: float | None = None,
    log: Callable[[str], None] = lambda m: None,
    **_: Any,
) -> ExperimentResult:
    """From the equilibrium of ``pi(centre)`` reach 8 targets on a square of side ``size`` (thesis: 20 cm)."""
    from aiml.analysis.experiments import figures
    from aiml.store.runfile import RunFile

    with RunFile.open(path) as store:
        checkpoints = store.checkpoints()
    stages = sorted(set(at)) if at else checkpoints[-1:]
    missing = [n for n in stages if n not in checkpoints]
    if missing:
        raise UsageError(f"--at {missing}: no kept checkpoint there; kept: {checkpoints}")
    arrays: dict[str, np.ndarray] = {}
    per_stage: list[dict[str, Any]] = []
    final: dict[str, Any] = {}
    for n in stages:
        log(f"out-of-center reaching with the inverse at n = {n}")
        session = _open(path, n)
        try:
            defaults = _defaults(session.plugins.plant, "out-of-center")
            data_x = np.asarray(session.learner.data_x)
            c = np.asarray(
                centre if centre is not None else defaults.get("centre", np.median(data_x, axis=0)), dtype=float
            )
            box = session.plugins.problem.bounding_box
            side = float(size if size is not None else defaults.get("size", 0.25 * float(np.min(box.width))))
            targets = c + SQUARE * side / 2
            u_start = _pi(session, c)[0]
            u_targets, estimate = _pi(session, targets)
            trajectories = [session.plugins.plant.trajectory(u, u_start[0]) for u in u_targets]
            reached = np.stack([t.outcome.x for t in trajectories])
            error = np.linalg.norm(reached - targets, axis=1)
            stage = f"n{n:06d}"
            arrays.update(
                {
                    f"{stage}/targets": targets,
                    f"{stage}/reached": reached,
                    f"{stage}/error": error,
                    f"{stage}/estimate": estimate,
                    f"{stage}/u": u_targets,
                    f"{stage}/u_start": u_start[0],
                }
            )
            for k, tr in enumerate(trajectories):
                arrays[f"{stage}/trajectory_{k + 1}/t"] = tr.t
                arrays[f"{stage}/trajectory_{k + 1}/x"] = tr.x
            per_stage.append(
                {
                    "n": n,
                    "error": error.tolist(),
                    "estimate": estimate.tolist(),
                    "bound_holds": (error <= estimate).tolist(),
                    "settled": [bool(t.outcome.settled) for t in trajectories],
                }
            )
            if n == stages[-1]:
                final = {
                    "session_units": session.plugins.problem.x_units,
                    "trajectories": trajectories,
                    "targets": targets,
                    "reached": reached,
                    "centre": c,
                    "data_x": data_x,
                    "error": error,
                    "estimate": estimate,
                    "start": trajectories[0].x[0],
                }
        finally:
            session.close()
    units = final["session_units"]
    holds = np.concatenate([np.asarray(s["bound_holds"]) for s in per_stage])
    summary = {
        "centre": final["centre"].tolist(),
        "size": side,
        "stages": per_stage,
        "units": units,
        "mean_error_final": float(np.mean(final["error"])),
        "mean_estimate_final": float(np.mean(final["estimate"])),
        "bound_holds_fraction": float(np.mean(holds)),
        "reaches": int(holds.size),
    }
    _store(path, "out-of-center", arrays, {"summary": summary})
    drawn = {
        "trajectories": figures.reaching_trajectories(final, units, out),
        "errors": figures.errors_by_stage(per_stage, units, out),
        "velocity": figures.velocity_profiles(final["trajectories"], units, out),
    }
    return ExperimentResult("out-of-center", summary, drawn)


# ---------------------------------------------------------------------- attractor property (6.6)
def attractor(
    path: Path, out: Path, at: Sequence[int] | None = None, log: Callable[[str], None] = lambda m: None, **_: Any
) -> ExperimentResult:
    """4 targets, each reached from 6 start equilibria: the end points must coincide (attractor property)."""
    from aiml.analysis.experiments import figures

    session = _open(path, at[-1] if at else None)
    try:
        plant = session.plugins.plant
        defaults = _defaults(plant, "attractor")
        data_x = np.asarray(session.learner.data_x)
        xc = session.learner.estimate_reachable(data_x)
        pool = data_x[xc] if xc.sum() >= 10 else data_x
        centre = np.median(pool, axis=0)
        targets = np.asarray(defaults.get("targets", farthest_points(pool, 4, centre)), dtype=float)
        starts = np.asarray(defaults.get("starts", farthest_points(pool, 7, centre)[1:]), dtype=float)
        u_targets, estimate = _pi(session, targets)
        u_starts = _pi(session, starts)[0]
        arrays: dict[str, np.ndarray] = {"targets": targets, "starts": starts}
        ends = np.zeros((len(targets), len(starts), 2))
        settle = np.zeros((len(targets), len(starts)))
        settled = np.zeros((len(targets), len(starts)), dtype=bool)
        trajectories: list[list[Trajectory]] = []
        for j, u in enumerate(u_targets):
            log(f"attractor target {j + 1} of {len(targets)} from {len(starts)} starts")
            row = [plant.trajectory(u, u_start) for u_start in u_starts]
            trajectories.append(row)
            for k, tr in enumerate(row):
                ends[j, k], settle[j, k], settled[j, k] = tr.outcome.x, tr.outcome.time_s, tr.outcome.settled
                arrays[f"target_{j + 1}/start_{k + 1}/t"] = tr.t
                arrays[f"target_{j + 1}/start_{k + 1}/x"] = tr.x
        units = session.plugins.problem.x_units
        n = session.learner.n_rows
    finally:
        session.close()
    spread = np.max(np.linalg.norm(ends - ends.mean(axis=1, keepdims=True), axis=-1), axis=1)
    error = np.linalg.norm(ends - targets[:, None, :], axis=-1)
    arrays.update({"ends": ends, "settle_time_s": settle, "settled": settled, "error": error})
    summary = {
        "n": n,
        "units": units,
        "targets": targets.tolist(),
        "starts": starts.tolist(),
        "end_spread": spread.tolist(),
        "max_end_spread": float(spread.max()),
        "settle_time_s": settle.tolist(),
        "mean_error": error.mean(axis=1).tolist(),
        "estimate": estimate.tolist(),
        "all_settled": bool(settled.all()),
    }
    _store(path, "attractor", arrays, {"summary": summary})
    drawn = {
        "paths": figures.attractor_paths(trajectories, targets, starts, units, out),
        "over_time": figures.attractor_over_time(trajectories, targets, units, out),
    }
    return ExperimentResult("attractor", summary, drawn)
