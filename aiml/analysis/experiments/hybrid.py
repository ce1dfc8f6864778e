"""``aiml experiment hybrid``: hybrid control, the learned inverse plus lambda feedback (thesis 3.6, 5.7, 6.11).

``Lambda: U -> l`` (5.102-5.104) is fitted to the equilibrium internal lengths the run file holds per
row (sim-arm: ``/samples/extras/l_ce``, reported while exploring with constant commands), and the
plant holds ``u = pi(x) + K_p L^-1 (l - Lambda(pi(x))) - K_d dl/dt`` (6.5) with the feedback closed
inside its own dynamics (:class:`aiml.protocols.SimulatesFeedback`). Three measurements, each with and
without the feedback:

- **grid** (6.41 against 6.13): reaching error on a target set (the plant's first, e.g. ``grid137``),
  every reach from the plant's ``u0`` equilibrium;
- **disturbance**: during a hold at ``pi(centre)`` an external force pulse in 4 directions; the peak
  deviation ``max ||x(t) - x(0)||``, its integral over time, and the recovery time (:func:`recovery_time`);
- **out-of-center** (6.42): the trajectories from ``pi(centre)`` to the 8 targets of 6.5, with the time
  until each stays within the tolerance of its end point.

Results go to ``experiments/hybrid`` of the run file, figures to ``--out`` (:mod:`.hybrid_figures`).
See ``docs/hybrid-control.md``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from aiml.analysis.experiments import ExperimentResult
from aiml.errors import UsageError
from aiml.protocols import SimulatesFeedback
from aiml.types import Trajectory

#: The thesis's gains (6.11): K_p = 0.1 I (-), K_d = 0.05 I (s per length unit).
KP, KD = 0.1, 0.05
#: When the disturbance pulse starts, after the hold begins (s).
PULSE_START = 0.1
#: Unit directions of the disturbance pulses: +x, +y, -x, -y.
DIRECTIONS = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])


def recovery_time(t: np.ndarray, x: np.ndarray, final: np.ndarray, after: float, tol: float) -> float:
    """``min {tau >= 0 : ||x(s) - final|| <= tol for all samples s >= after + tau}``, in s.

    The time from ``after`` (the end of a pulse, or the command switch) until the motion ``x`` ``(T, d)``
    sampled at ``t`` ``(T,)`` stays within ``tol`` of its equilibrium ``final``; measured to the first
    sample after the last one outside (so at most one sampling interval late); ``nan`` if the last
    sample is still outside.
    """
    outside = np.nonzero((t >= after) & (np.linalg.norm(x - final, axis=1) > tol))[0]
    if outside.size == 0:
        return 0.0
    if outside[-1] == len(t) - 1:
        return math.nan
    return float(t[outside[-1] + 1] - after)


def deviation(trajectory: Trajectory, after: float) -> tuple[float, float]:
    """Peak ``max ||x(t) - x(0)||`` (plant units) and its integral over ``t >= after`` (units x s)."""
    dist = np.linalg.norm(trajectory.x - trajectory.x[0], axis=1)
    keep = trajectory.t >= after
    return float(dist.max()), float(np.trapezoid(dist[keep], trajectory.t[keep]))


def _subset(targets: np.ndarray, count: int | None) -> np.ndarray:
    """At most ``count`` of the targets, evenly spread over the set's order."""
    if count is None or count >= len(targets):
        return targets
    chosen: np.ndarray = targets[np.unique(np.linspace(0, len(targets) - 1, max(count, 1)).round().astype(int))]
    return chosen


def _stats(values: np.ndarray) -> dict[str, float]:
    v = np.asarray(values, dtype=float)
    return {"mean": float(np.nanmean(v)), "std": float(np.nanstd(v)), "max": float(np.nanmax(v))}


def _lambda(session: Any, plant: SimulatesFeedback) -> tuple[Any, dict[str, Any], dict[str, np.ndarray]]:
    """``Lambda`` fitted on the run's rows up to the session's checkpoint; a held-out check (80/20)."""
    from aiml.method.lambda_model import fit_lambda, held_out_residuals, usable_rows

    n = session.learner.n_rows
    samples, extras = session.store.samples(), session.store.extras()
    name = plant.lengths_extra
    if name not in extras:
        raise UsageError(
            f"the run file holds no per-row {name!r} (the plant's equilibrium internal lengths): "
            "it was made before they were stored (schema version 3); explore a new run"
        )
    u, lengths = samples["u"][:n], extras[name][:n].reshape(n, -1)
    rows = usable_rows(u, lengths, samples["settled"][:n] & samples["in_data"][:n])
    limits, units = session.plugins.problem.limits, session.plugins.problem.x_units
    residuals = held_out_residuals(u[rows], lengths[rows], limits)
    model = fit_lambda(u[rows], lengths[rows], limits)
    error = np.linalg.norm(residuals, axis=1)
    info = {
        "rows": int(rows.sum()),
        "held_out_rows": len(residuals),
        "held_out_error": {**_stats(error), "median": float(np.median(error))},
        "lengths_extra": name,
        "fitted_on_units": units,
    }
    return model, info, {"lambda/held_out_residuals": residuals}


def _grid(
    plant: Any,
    pi: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
    lam: Any,
    targets: np.ndarray,
    kp: float,
    kd: float,
) -> dict[str, np.ndarray]:
    """(a) every target reached from ``u0`` with and without feedback."""
    u, estimate = pi(targets)
    lam_t = lam.predict(u)
    start = np.asarray(plant.u0, dtype=float)
    reached, settled, lengths = {}, {}, None
    for mode in ("open", "hybrid"):
        runs = [
            plant.hold_with_feedback(uk, lk if mode == "hybrid" else None, kp, kd, start=start)
            for uk, lk in zip(u, lam_t, strict=True)
        ]
        reached[mode] = np.stack([r.outcome.x for r in runs])
        settled[mode] = np.array([r.outcome.settled for r in runs])
        if mode == "open":
            lengths = np.stack([np.asarray(r.outcome.extras[plant.lengths_extra], float) for r in runs])
    return {
        "targets": targets,
        "u": u,
        "estimate": estimate,
        "lambda": lam_t,
        "lengths_open": lengths,
        **{f"reached_{m}": reached[m] for m in reached},
        **{f"error_{m}": np.linalg.norm(reached[m] - targets, axis=1) for m in reached},
        **{f"settled_{m}": settled[m] for m in settled},
    }


def hybrid(
    path: Path,
    out: Path,
    at: Sequence[int] | None = None,
    kp: float = KP,
    kd: float = KD,
    targets: str | None = None,
    max_targets: int | None = None,
    pulse_force: float = 10.0,
    pulse_duration: float = 0.1,
    recovery_tol: float = 1e-3,
    centre: Sequence[float] | None = None,
    size: float | None = None,
    log: Callable[[str], None] = lambda m: None,
    progress: Callable[[float], None] = lambda f: None,
    **_: Any,
) -> ExperimentResult:
    """Hybrid control with and without feedback: grid reaching, disturbance rejection, out-of-center paths."""
    from aiml.analysis.evaluate import load_targets
    from aiml.analysis.experiments import hybrid_figures
    from aiml.analysis.experiments.reaching import SQUARE, _defaults, _pi, _store
    from aiml.running.session import reopen

    if pulse_force < 0 or pulse_duration < 0 or recovery_tol <= 0:
        raise UsageError("--pulse-force and --pulse-duration must be >= 0 and --recovery-tol > 0")
    session = reopen(path, writable=False, at=at[-1] if at else None)
    try:
        plant = session.plugins.plant
        if not isinstance(plant, SimulatesFeedback):
            raise UsageError(
                f"plant {session.resolved.config.plugin_name('plant')!r} cannot hold a command with feedback "
                "(it has no hold_with_feedback method): the hybrid experiment needs one"
            )
        if session.plugins.problem.d != 2:
            raise UsageError("the hybrid experiment draws 2-D outcomes; this plant's outcome is not 2-D")
        units = session.plugins.problem.x_units
        n = session.learner.n_rows
        log(f"fitting Lambda on the run's equilibria (n = {n})")
        lam, lam_info, arrays = _lambda(session, plant)
        progress(0.1)

        def pi(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            result: tuple[np.ndarray, np.ndarray] = _pi(session, x)
            return result

        spec = targets if targets is not None else session.resolved.config.run.eval_targets
        target_name, grid_targets = load_targets(spec, plant, 2)
        grid_targets = _subset(grid_targets, max_targets)
        log(f"(a) {len(grid_targets)} {target_name} targets with and without feedback")
        grid = _grid(plant, pi, lam, grid_targets, kp, kd)
        arrays.update({f"grid/{k}": v for k, v in grid.items()})
        progress(0.6)

        defaults = _defaults(plant, "out-of-center")
        data_x = np.asarray(session.learner.data_x)
        c = np.asarray(centre if centre is not None else defaults.get("centre", np.median(data_x, axis=0)), float)
        box = session.plugins.problem.bounding_box
        side = float(size if size is not None else defaults.get("size", 0.25 * float(np.min(box.width))))
        u_centre = pi(c)[0][0]
        lam_centre = lam.predict(u_centre[None])[0]

        log("(b) force pulses during a hold, with and without feedback")
        forces = DIRECTIONS * pulse_force
        pulses: dict[str, list[Trajectory]] = {"open": [], "hybrid": []}
        for mode in pulses:
            target = lam_centre if mode == "hybrid" else None
            for force in forces:
                pulses[mode].append(
                    plant.hold_with_feedback(u_centre, target, kp, kd, None, force, PULSE_START, pulse_duration)
                )
        progress(0.75)
        pulse_end = PULSE_START + pulse_duration
        disturbance: dict[str, Any] = {}
        for mode, runs in pulses.items():
            peaks, areas = zip(*(deviation(r, PULSE_START) for r in runs), strict=True)
            recovery = [recovery_time(r.t, r.x, r.outcome.x, pulse_end, recovery_tol) for r in runs]
            back = [float(np.linalg.norm(r.outcome.x - r.x[0])) for r in runs]
            disturbance[mode] = {
                "peak_deviation": list(peaks),
                "integrated_deviation": list(areas),
                "recovery_time_s": recovery,
                "return_error": back,
                "settled": [bool(r.outcome.settled) for r in runs],
            }
            for k, r in enumerate(runs):
                arrays[f"disturbance/{mode}_{k + 1}/t"] = r.t
                arrays[f"disturbance/{mode}_{k + 1}/x"] = r.x
                arrays[f"disturbance/{mode}_{k + 1}/u"] = np.asarray(r.outcome.extras["trajectory_u"])
        arrays["disturbance/force"] = forces

        log("(c) out-of-center reaching with and without feedback")
        square = c + SQUARE * side / 2
        u_square = pi(square)[0]
        lam_square = lam.predict(u_square)
        paths: dict[str, list[Trajectory]] = {"open": [], "hybrid": []}
        for mode in paths:
            for uk, lk in zip(u_square, lam_square, strict=True):
                paths[mode].append(plant.hold_with_feedback(uk, lk if mode == "hybrid" else None, kp, kd, u_centre))
        reaching: dict[str, Any] = {}
        for mode, runs in paths.items():
            reached = np.stack([r.outcome.x for r in runs])
            reaching[mode] = {
                "error": np.linalg.norm(reached - square, axis=1).tolist(),
                "arrival_time_s": [recovery_time(r.t, r.x, r.outcome.x, 0.0, recovery_tol) for r in runs],
                "peak_speed": [float(np.max(_speed(r))) for r in runs],
                "settled": [bool(r.outcome.settled) for r in runs],
            }
            arrays[f"out_of_center/reached_{mode}"] = reached
            for k, r in enumerate(runs):
                arrays[f"out_of_center/{mode}_{k + 1}/t"] = r.t
                arrays[f"out_of_center/{mode}_{k + 1}/x"] = r.x
        arrays["out_of_center/targets"] = square
        progress(0.95)
    finally:
        session.close()

    summary = {
        "n": n,
        "units": units,
        "kp": kp,
        "kd": kd,
        "lambda": lam_info,
        "grid": {
            "targets": target_name,
            "count": len(grid_targets),
            "error_open": _stats(grid["error_open"]),
            "error_hybrid": _stats(grid["error_hybrid"]),
            "end_shift": _stats(np.linalg.norm(grid["reached_hybrid"] - grid["reached_open"], axis=1)),
            "lambda_error_at_targets": _stats(np.linalg.norm(grid["lambda"] - grid["lengths_open"], axis=1)),
            "all_settled": bool(grid["settled_open"].all() and grid["settled_hybrid"].all()),
        },
        "disturbance": {
            "centre": c.tolist(),
            "force": pulse_force,
            "pulse_start_s": PULSE_START,
            "pulse_duration_s": pulse_duration,
            "recovery_tol": recovery_tol,
            **disturbance,
        },
        "out_of_center": {"centre": c.tolist(), "size": side, **reaching},
    }
    _store(path, "hybrid", arrays, {"summary": summary})
    drawn = {
        "grid": hybrid_figures.grid(grid, units, out),
        "disturbance": hybrid_figures.disturbance(pulses, forces, PULSE_START, pulse_duration, units, out),
        "trajectories": hybrid_figures.trajectories(paths, square, c, units, out),
        "velocity": hybrid_figures.velocity(paths, units, out),
    }
    return ExperimentResult("hybrid", summary, drawn)


def _speed(trajectory: Trajectory) -> np.ndarray:
    from aiml.analysis.experiments.reaching import speed

    return speed(trajectory)
