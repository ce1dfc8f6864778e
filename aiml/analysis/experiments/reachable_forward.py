"""``reachable-forward``: the forward-model reachable set ``X_c^U`` over a full grid of ``U`` (5.47, Prop. 5.32).

``X_c^U = {phi(u) : u in U~, sum_i beta_i^2 s_i(u)^2 < c^2}`` with ``U~`` the regular grid of ``P``
points per input (thesis: 25^6 = 244e6 commands, "a few hours"). Evaluating ``s`` costs
``O(n^2)`` per command, so the grid is not evaluated point by point. Instead blocks of grid
points are pruned with a bound that is exact, not heuristic:

    |s(u) - s(u')| <= ||k_u - k_u'||_H = sqrt(2 (1 - k(u, u')))

for the error scale (4.20) of a unit-amplitude kernel, because ``s(u) = ||(I - T) k_u||_H`` with
``T = S* (K + sigma^2 I)^-1 S`` self-adjoint with eigenvalues ``lambda / (lambda + sigma^2)`` in
``[0, 1)``, hence ``||I - T|| <= 1``. For a block whose points lie within normalised distance
``rho`` of its centre ``u_c``, ``s(u) >= s(u_c) - sqrt(2 (1 - exp(-rho^2 / 2)))`` on the whole block;
if even these lower bounds give ``sum_i beta_i^2 s_i^2 >= c^2``, no command of the block is
certain and the block is dropped. Blocks are halved along every input until they are single
grid points, which are evaluated exactly. The result is the same set a point-by-point sweep gives.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from aiml.analysis.experiments import ExperimentResult
from aiml.errors import UsageError
from aiml.method.estimate import as_tensor, beta_vector
from aiml.protocols import HasKernelCoordinates

#: Blocks (or points) evaluated per call of the forward model: bounds the memory to ~CHUNK x n floats.
CHUNK = 16384
#: At most this many certain commands are kept in the run file (all are counted and rasterised).
KEEP_POINTS = 200_000


def lipschitz_drop(rho: np.ndarray) -> np.ndarray:
    """Largest change of ``s`` within normalised distance ``rho``: ``sqrt(2 (1 - exp(-rho^2 / 2)))``."""
    drop: np.ndarray = np.sqrt(2.0 * -np.expm1(-0.5 * rho**2))
    return drop


class ForwardSweep:
    """Branch-and-bound over the grid of ``U``; call :meth:`run` for the certain commands and their outcomes."""

    def __init__(
        self,
        forward: Any,
        limits: Any,
        beta: np.ndarray,
        c: float,
        points_per_dim: int,
        device: str = "cpu",
        chunk: int = CHUNK,
        floor: np.ndarray | None = None,
    ) -> None:
        if not isinstance(forward, HasKernelCoordinates):
            raise UsageError(
                "reachable-forward needs a forward model with a unit-amplitude Gaussian kernel that "
                "exposes its kernel_coordinates (the built-in krr)"
            )
        self.forward: Any = forward  # krr-like: kernel coordinates and predict_with_error_scale
        self.low = np.asarray(limits.low_array, dtype=np.float64)
        self.step = np.asarray(limits.width, dtype=np.float64) / (points_per_dim - 1)
        self.points = points_per_dim
        self.m = len(self.low)
        self.d = int(np.asarray(forward.kernel_coordinates(self.low[None])).shape[0])
        self.beta = beta
        self.floor = np.zeros(self.d) if floor is None else np.asarray(floor, dtype=np.float64)
        self.c = c
        self.device = device
        self.chunk = chunk
        self.evaluations = 0

    def _centres(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        centres: np.ndarray = self.low + 0.5 * (lo + hi) * self.step
        return centres

    def _evaluate(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        with torch.no_grad():
            phi, s = self.forward.predict_with_error_scale(as_tensor(u, self.device))
        self.evaluations += len(u)
        return phi.cpu().numpy(), s.cpu().numpy()

    def run(
        self, progress: Callable[[float], None] = lambda fraction: None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """``(u, phi(u), ||beta s + floor||^2)`` of every certain grid command, and statistics."""
        total = float(self.points) ** self.m
        done = 0.0
        pending = [(np.zeros((1, self.m), dtype=np.int64), np.full((1, self.m), self.points - 1, dtype=np.int64))]
        kept_u, kept_x, kept_q = [], [], []
        pruned = 0.0
        peak_blocks = 1
        while pending:
            lo, hi = pending.pop()
            u = self._centres(lo, hi)
            phi, s = self._evaluate(u)
            leaf = np.all(lo == hi, axis=1)
            rho = self._kernel_radius(lo, hi, u)  # (B, d)
            lower = np.maximum(s - lipschitz_drop(rho), 0.0)
            certain_q = ((self.beta * s + self.floor) ** 2).sum(-1)
            hopeless = ((self.beta * lower + self.floor) ** 2).sum(-1) >= self.c**2
            volume = np.prod(hi - lo + 1, axis=1).astype(float)
            take = leaf & (certain_q < self.c**2)
            kept_u.append(u[take])
            kept_x.append(phi[take])
            kept_q.append(certain_q[take])
            finished = leaf | hopeless
            pruned += volume[hopeless & ~leaf].sum()
            done += volume[finished].sum()
            progress(done / total)
            split_lo, split_hi = lo[~finished], hi[~finished]
            if len(split_lo):
                children = self._split(split_lo, split_hi)
                for start in range(0, len(children[0]), self.chunk):
                    pending.append((children[0][start : start + self.chunk], children[1][start : start + self.chunk]))
                peak_blocks = max(peak_blocks, sum(len(p[0]) for p in pending))
        u_all = np.concatenate(kept_u) if kept_u else np.zeros((0, self.m))
        x_all = np.concatenate(kept_x) if kept_x else np.zeros((0, self.d))
        q_all = np.concatenate(kept_q) if kept_q else np.zeros(0)
        stats = {
            "grid_points": total,
            "certain_points": len(u_all),
            "evaluations": int(self.evaluations),
            "pruned_points": pruned,
            "evaluations_per_grid_point": self.evaluations / total,
            "peak_pending_blocks": int(peak_blocks),
        }
        return u_all, x_all, q_all, stats

    def _kernel_radius(self, lo: np.ndarray, hi: np.ndarray, centres: np.ndarray) -> np.ndarray:
        """``(B, d)``: the largest kernel distance from each block's centre to a point of the block.

        The kernel coordinates are monotone per input, so the block is a box there too and the
        farthest point is a corner: per input the larger of the distances to the two faces.
        """
        z_lo = self.forward.kernel_coordinates(self.low + lo * self.step)  # (d, B, m)
        z_hi = self.forward.kernel_coordinates(self.low + hi * self.step)
        z_c = self.forward.kernel_coordinates(centres)
        span = np.maximum(np.abs(z_hi - z_c), np.abs(z_c - z_lo))
        radius: np.ndarray = np.sqrt((span**2).sum(-1)).T
        return radius

    def _split(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Halve every block along each input whose range has more than one point (up to 2^m children)."""
        for dim in range(self.m):
            wide = lo[:, dim] < hi[:, dim]
            mid = (lo[wide, dim] + hi[wide, dim]) // 2
            left_hi = hi.copy()
            left_hi[wide, dim] = mid
            right_lo = lo[wide].copy()
            right_lo[:, dim] = mid + 1
            lo = np.concatenate([lo, right_lo])
            hi = np.concatenate([left_hi, hi[wide]])
        return lo, hi


def reachable_forward(
    path: Path,
    out: Path,
    at: list[int] | None = None,
    points_per_dim: int = 25,
    grid: int = 120,
    c: float | None = None,
    log: Callable[[str], None] = lambda m: None,
    progress: Callable[[float], None] = lambda f: None,
    **_: Any,
) -> ExperimentResult:
    """Sweep ``U`` on ``points_per_dim^m`` commands and compare ``X_c^U`` with ``X_c`` and ``X`` on an x grid."""
    import resource

    from aiml.analysis.experiments import figures
    from aiml.analysis.report.maps import state_maps
    from aiml.running.session import reopen
    from aiml.store.runfile import RunFile

    if points_per_dim < 2:
        raise UsageError("--points-per-dim must be at least 2")
    session = reopen(path, writable=False, at=at[-1] if at else None)
    try:
        learner, plugins = session.learner, session.plugins
        problem = plugins.problem
        beta = beta_vector(learner.beta, problem.d)
        certainty = float(c if c is not None else learner.method.c)
        if certainty <= 0:
            raise UsageError(f"--c must be positive, got {certainty}")
        sweep = ForwardSweep(
            plugins.forward,
            problem.limits,
            beta,
            certainty,
            points_per_dim,
            session.resolved.config.run.device,
            floor=learner.floor,
        )
        log(f"sweeping {points_per_dim}^{problem.m} = {float(points_per_dim) ** problem.m:.3g} commands")
        start = time.perf_counter()
        u, x, q, stats = sweep.run(progress)
        seconds = time.perf_counter() - start
        maps = state_maps(session, grid) if problem.d == 2 else None
        if maps is not None:
            maps.c = certainty
        n = learner.n_rows
    finally:
        session.close()
    stats.update(
        {
            "seconds": seconds,
            "n": n,
            "points_per_dim": points_per_dim,
            "m": problem.m,
            "peak_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2,
            "units": problem.x_units,
            "c": certainty,
        }
    )
    arrays: dict[str, np.ndarray] = {"u": u[:KEEP_POINTS], "x": x[:KEEP_POINTS], "certainty": q[:KEEP_POINTS]}
    drawn: dict[str, Path] = {}
    if maps is not None:
        xc_u = _rasterise(x, maps.axes)
        arrays["xcu_raster"] = xc_u
        both = (xc_u & maps.xc).sum()
        stats.update(
            {
                "xcu_cells": int(xc_u.sum()),
                "xc_cells": int(maps.xc.sum()),
                "xcu_cells_in_xc": float(both / max(xc_u.sum(), 1)),
                "xc_cells_in_xcu": float(both / max(maps.xc.sum(), 1)),
            }
        )
        if maps.true_distance is not None:
            stats["xcu_cells_farther_than_c_from_true_set"] = int((xc_u & (maps.true_distance > maps.c)).sum())
            if maps.true_set is not None and maps.true_set.any():
                stats["coverage_of_true_set_by_xcu"] = float(xc_u[maps.true_set].mean())
        drawn["map"] = figures.reachable_forward_map(x, maps.xc, maps.axes, maps.true_set, problem.x_units, maps.c, out)
    with RunFile.open(path, writable=True) as store:
        store.write_experiment("reachable-forward", arrays, {"summary": stats})
    return ExperimentResult("reachable-forward", stats, drawn)


def _rasterise(x: np.ndarray, axes: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """Occupancy ``(k, k)`` of the grid cells (centred on the grid points) that contain a point of ``x``."""
    k0, k1 = len(axes[0]), len(axes[1])
    mask = np.zeros((k0, k1), dtype=bool)
    if len(x) == 0:
        return mask
    i = np.rint((x[:, 0] - axes[0][0]) / (axes[0][1] - axes[0][0])).astype(int)
    j = np.rint((x[:, 1] - axes[1][0]) / (axes[1][1] - axes[1][0])).astype(int)
    inside = (i >= 0) & (i < k0) & (j >= 0) & (j < k1)
    mask[i[inside], j[inside]] = True
    return mask
