"""What the report draws, computed from one learner state: maps over the bounding box (thesis 6.1-6.11).

A :class:`StateMaps` holds, on a regular ``k x k`` grid over the bounding box, the learned
inverse ``pi(x)``, the error estimate ``eps_beta(x)`` (5.71), its residual and bound parts, the
estimated reachable set ``X_c`` (5.80) and, where the plant knows it, the true set ``X`` and the
distance to it; plus the data collected so far. Only 2-D outcomes can be mapped.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from aiml.errors import UsageError
from aiml.method.estimate import error_estimate
from aiml.protocols import KnowsTrueReachableSet


@dataclass
class StateMaps:
    """Grid maps of one learner state; ``(k, k)`` arrays are indexed ``[i_x, i_y]``."""

    n: int
    axes: tuple[np.ndarray, np.ndarray]  # grid coordinates (k,), (k,)
    u: np.ndarray  # (k, k, m) pi(x)
    eps: np.ndarray  # (k, k) eps_beta(x)
    residual: np.ndarray  # (k, k)
    bound: np.ndarray  # (k, k)
    c: float
    data_x: np.ndarray  # (n_data, d)
    targets: np.ndarray  # (n_targets, d) exploration targets so far
    true_set: np.ndarray | None  # (k, k) bool, or None if the plant does not know X
    true_distance: np.ndarray | None  # (k, k) distance to X, or None

    @property
    def xc(self) -> np.ndarray:
        return self.eps < self.c

    def xc_at(self, c: float) -> np.ndarray:
        return self.eps < c

    @property
    def extent(self) -> tuple[float, float, float, float]:
        return (float(self.axes[0][0]), float(self.axes[0][-1]), float(self.axes[1][0]), float(self.axes[1][-1]))

    def cell_area(self) -> float:
        return float((self.axes[0][1] - self.axes[0][0]) * (self.axes[1][1] - self.axes[1][0]))


def state_maps(session: Any, k: int = 120) -> StateMaps:
    """Evaluate the maps for the learner state of an open session (see :func:`aiml.running.session.reopen`)."""
    problem = session.plugins.problem
    if problem.d != 2:
        raise UsageError(f"aiml report draws maps over a 2-D outcome; this plant's outcome has d = {problem.d}")
    box = problem.bounding_box
    grid = box.grid(k)
    learner = session.learner
    est = error_estimate(
        grid,
        learner.controller(),
        session.plugins.forward,
        learner.bound,
        session.resolved.config.run.device,
    )
    plant = session.plugins.plant
    true_set = true_distance = None
    if isinstance(plant, KnowsTrueReachableSet):
        try:
            true_set = np.asarray(plant.true_reachable(grid), dtype=bool).reshape(k, k)
            true_distance = np.asarray(plant.distance_to_reachable(grid), dtype=float).reshape(k, k)
        except UsageError:  # e.g. sim-arm with non-default parameters: no shipped set
            true_set = true_distance = None
    axes = (np.linspace(box.low[0], box.high[0], k), np.linspace(box.low[1], box.high[1], k))
    data_x = np.asarray(learner.data_x, dtype=float).reshape(-1, problem.d)
    targets = np.asarray(learner.targets, dtype=float).reshape(-1, problem.d)
    return StateMaps(
        n=learner.n_rows,
        axes=axes,
        u=est.u.reshape(k, k, problem.m),
        eps=est.eps.reshape(k, k),
        residual=est.residual.reshape(k, k),
        bound=est.bound.reshape(k, k),
        c=float(learner.method.c),
        data_x=data_x,
        targets=targets,
        true_set=true_set,
        true_distance=true_distance,
    )


def maps_at(path: Path, n: int | None, k: int = 120) -> StateMaps:
    """Open ``path`` read-only at the checkpoint after ``n`` rows (latest if ``None``) and compute its maps."""
    from aiml.running.session import reopen

    session = reopen(path, writable=False, at=n)
    try:
        return state_maps(session, k)
    finally:
        session.close()
