"""``aiml experiment cocontraction``: does the co-contraction parameter change the stiffness? (thesis 5.6.1)

For a few postures ``x_j`` and ground levels ``p_i`` the learned parameter-dependent inverse gives
``u_ij = pi~(x_j, p_i) = pi(x_j, p_i) + p_i`` (5.98); each command is held on the plant (reached
posture, reaching error ``||x_reached - x_j||``) and the plant measures the joint stiffness ``K`` at
its equilibrium (:class:`aiml.protocols.MeasuresStiffness`; sim-arm: from a small torque
perturbation). Stiffness is summarised by ``trace K`` (N m/rad, the sum of the joints' own
stiffnesses) and the smallest eigenvalue. The claim under test: at a constant posture the stiffness
rises with ``p``, while the reaching error stays what the inverse achieves.

Needs an inverse with task parameters (:class:`aiml.protocols.HasTaskParameters`, e.g.
``mlp-cocontraction``) and a plant that measures stiffness.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from aiml.analysis.experiments import ExperimentResult
from aiml.capabilities import control_inverse
from aiml.errors import PlantError, UsageError
from aiml.method.estimate import error_estimate
from aiml.protocols import HasTaskParameters, MeasuresStiffness

#: Postures (count) and p levels the experiment uses unless told otherwise.
DEFAULT_POSTURES = 4
DEFAULT_LEVELS = 5


def _postures(session: Any, targets: str | None, count: int) -> np.ndarray:
    """``count`` postures spread by farthest-point sampling, nearest the data's median first: by default over
    the inner half of the reached data (the half nearest their median: surely reachable, and away from the
    edge of the reachable set, which co-contraction narrows), or over a target set (``--targets``)."""
    from aiml.analysis.evaluate import load_targets
    from aiml.analysis.experiments.reaching import farthest_points

    data = np.asarray(session.learner.data_x)
    distance = np.linalg.norm(data - np.median(data, axis=0), axis=1)
    points = data[distance <= np.median(distance)]
    if targets is not None:
        _, points = load_targets(targets, session.plugins.plant, session.plugins.problem.d)
    chosen: np.ndarray = farthest_points(points, count, np.median(data, axis=0))
    return chosen


def cocontraction(
    path: Path,
    out: Path,
    at: Sequence[int] | None = None,
    targets: str | None = None,
    max_targets: int | None = None,
    levels: Sequence[float] | None = None,
    log: Callable[[str], None] = lambda m: None,
    **_: Any,
) -> ExperimentResult:
    """Stiffness and reaching error over ``levels`` of ``p`` at a few postures (``experiments/cocontraction``)."""
    from aiml.analysis.experiments import figures_cocontraction
    from aiml.analysis.experiments.reaching import _store
    from aiml.running.session import reopen

    session = reopen(path, writable=False, at=at[-1] if at else None)
    try:
        plugins = session.plugins
        inverse, plant = control_inverse(plugins.inverse), plugins.plant
        if not isinstance(inverse, HasTaskParameters):
            raise UsageError(
                f"experiment cocontraction needs an inverse with a task parameter (e.g. mlp-cocontraction); "
                f"this run's is {session.resolved.config.plugin_name('inverse')!r}"
            )
        if not isinstance(plant, MeasuresStiffness):
            raise UsageError(
                f"experiment cocontraction needs a plant that measures stiffness (stiffness(u)); "
                f"{session.resolved.config.plugin_name('plant')!r} does not"
            )
        box = inverse.parameter_box
        if box.dim != 1:
            raise UsageError(f"experiment cocontraction sweeps one parameter; this inverse has {box.dim}")
        p = np.asarray(levels if levels else np.linspace(box.low[0], box.high[0], DEFAULT_LEVELS), dtype=np.float64)
        if not np.all(box.contains(p[:, None])):
            raise UsageError(f"--levels: p must lie in [{box.low[0]}, {box.high[0]}], got {p.tolist()}")
        postures = _postures(session, targets, max_targets or DEFAULT_POSTURES)
        J, L, d, m = len(postures), len(p), plugins.problem.d, plugins.problem.m
        rows = np.concatenate([np.repeat(postures, L, axis=0), np.tile(p, J)[:, None]], axis=1)  # (x_j, p_i)
        log(f"cocontraction: {J} postures x {L} levels of p")
        est = error_estimate(rows, inverse, plugins.forward, session.learner.bound, session.resolved.config.run.device)
        outcomes = plugins.plant.apply_batch(est.u)
        reached = np.stack([np.asarray(o.x, dtype=np.float64) for o in outcomes])
        settled = np.array([bool(o.settled) for o in outcomes])
        stiffness = np.full((J * L, 2, 2), np.nan)
        for r, u in enumerate(est.u):
            log(f"cocontraction: stiffness {r + 1} of {J * L}")
            try:
                K = np.asarray(plant.stiffness(u), dtype=np.float64)
                stiffness = stiffness if K.shape == stiffness.shape[1:] else np.full((J * L, *K.shape), np.nan)
                stiffness[r] = K
            except PlantError:
                pass  # unsettled: no equilibrium to measure; NaN
        error = np.linalg.norm(reached - rows[:, :d], axis=1)
        units = plugins.problem.x_units
        n_rows = session.learner.n_rows
    finally:
        session.close()
    trace = np.trace(stiffness, axis1=1, axis2=2).reshape(J, L)
    sym = 0.5 * (stiffness + np.swapaxes(stiffness, 1, 2))
    finite = np.all(np.isfinite(sym), axis=(1, 2))
    min_eig = np.full(J * L, np.nan)
    min_eig[finite] = np.linalg.eigvalsh(sym[finite])[:, 0]
    arrays = {
        "postures": postures,
        "levels": p,
        "u": est.u.reshape(J, L, m),
        "reached": reached.reshape(J, L, d),
        "error": error.reshape(J, L),
        "estimate": est.eps.reshape(J, L),
        "settled": settled.reshape(J, L),
        "stiffness": stiffness.reshape(J, L, *stiffness.shape[1:]),
        "stiffness_trace": trace,
        "stiffness_min_eig": min_eig.reshape(J, L),
    }
    slopes = [
        float(np.polyfit(p[np.isfinite(t)], t[np.isfinite(t)], 1)[0]) if np.isfinite(t).sum() >= 2 else float("nan")
        for t in trace
    ]
    rising = [bool(np.all(np.diff(t) > 0)) for t in trace]
    summary = {
        "n_points": n_rows,
        "units": units,
        "levels": p.tolist(),
        "postures": postures.tolist(),
        "stiffness_trace": [[float(v) for v in t] for t in trace],
        "trace_slope_per_p": slopes,
        "trace_rises_with_p": rising,
        "fraction_rising": float(np.mean(rising)),
        "mean_error_per_level": [float(v) for v in np.nanmean(error.reshape(J, L), axis=0)],
        "mean_u_per_level": [float(v) for v in est.u.reshape(J, L, m).mean(axis=(0, 2))],
        # per posture and level: the reaching error, its estimate, and the smallest stimulation (the ground
        # level only changes the command, and so the stiffness, once p exceeds it)
        "error_per_posture": [[float(v) for v in row] for row in error.reshape(J, L)],
        "estimate_per_posture": [[float(v) for v in row] for row in est.eps.reshape(J, L)],
        "min_u_per_posture": [[float(v) for v in row] for row in est.u.reshape(J, L, m).min(axis=2)],
        "settled_fraction": float(np.mean(settled)),
    }
    _store(path, "cocontraction", arrays, {"summary": summary})
    figure = figures_cocontraction.stiffness_vs_p(arrays, units, out / "cocontraction.png")
    return ExperimentResult("cocontraction", summary, {"stiffness-vs-p": figure})
