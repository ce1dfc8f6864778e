"""The calibrated bound of a run at each of its checkpoints (issue 8: stuck seeds against good ones).

Each checkpoint's ``extra`` stores the calibrated ``beta`` and jitter floor; this restores the learner
at every kept checkpoint, recomputes them from the data (they agree with the stored ones) and prints,
per checkpoint: ``beta`` and the floor per output, the 95 % quantile of the
leave-one-out ratios ``|r_i| / s_-i`` behind ``beta``, the integral-grid points in X_c after that
row, the grid137 mean error where the run evaluated at that n, and over the integral grid the two
parts of the estimate (residual and bound: how many grid points each keeps below c) and the median
distance of the inverse's commands to the nearest data command in the kernel's coordinates.

Usage: ``python bench/beta_trace.py RUN.h5 [RUN.h5 ...] [--json OUT]`` (a forward model with
``calibrated_bound`` and ``loo_residuals``, e.g. ``krr``; read-only).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def grid_parts(session) -> dict:
    """Over the integral grid: how much of ``eps = residual + bound`` is each part, and how far the
    inverse's commands lie from the data in the kernel's own coordinates (length-scale units)."""
    from aiml.capabilities import HasKernelCoordinates
    from aiml.method.estimate import error_estimate, min_distance, residual

    learner = session.learner
    forward, c = session.plugins.forward, float(session.resolved.config.method.c)
    est = error_estimate(learner.integral_grid, session.plugins.inverse, forward, learner.bound, learner.device)
    parts = {
        "grid_points": len(est.eps),
        "residual_below_c": int((est.residual < c).sum()),
        "bound_below_c": int((est.bound < c).sum()),
        "in_xc": int((est.eps < c).sum()),
        "median_bound_m": round(float(np.median(est.bound)), 5),
        "median_residual_m": round(float(np.median(est.residual)), 5),
    }
    if learner.data_x:  # the inverse on its own data's outcomes: does it reproduce them at all?
        at_data = residual(np.asarray(learner.data_x), session.plugins.inverse, forward, learner.device)
        parts["data_points"] = len(at_data)
        parts["data_residual_below_c"] = int((at_data < c).sum())
        parts["median_data_residual_m"] = round(float(np.median(at_data)), 5)
    if isinstance(forward, HasKernelCoordinates) and learner.data_u:
        z_grid = forward.kernel_coordinates(est.u)[0]
        z_data = forward.kernel_coordinates(np.asarray(learner.data_u))[0]
        parts["median_distance_to_data_lengthscales"] = round(float(np.median(min_distance(z_grid, z_data))), 3)
    return parts


def trace(path: Path, at: set[int] | None = None) -> list[dict]:
    from aiml.running.session import reopen
    from aiml.store.runfile import RunFile

    with RunFile.open(path) as run:
        checkpoints = run.checkpoints()
        metrics = run.metrics()
        evaluations = {k: run.evaluation_summary(k) for k in run.evaluations()}
    rows = []
    for n in checkpoints:
        if at is not None and n not in at:
            continue
        session = reopen(path, writable=False, at=n)
        try:
            forward, method = session.plugins.forward, session.resolved.config.method
            c = float(method.c)
            bound = forward.calibrated_bound(method.bound_coverage, method.bound_floor * c)
            resid, scale = forward.loo_residuals()
            ratio = np.abs(resid) / np.maximum(scale, 1e-300)
            at_n = np.flatnonzero(metrics["n"] == n)
            summary = evaluations.get(f"grid137@{n}")
            rows.append(
                {
                    "n": n,
                    "beta": None if bound is None else np.round(bound[0], 4).tolist(),
                    "floor_m": None if bound is None else np.round(bound[1], 6).tolist(),
                    "loo_ratio_q95": np.round(np.quantile(ratio, 0.95, axis=0), 3).tolist(),
                    "n_xc": int(metrics["n_xc"][at_n[-1]]) if at_n.size else None,
                    "grid137_mean_error_mm": None if summary is None else round(1000 * summary["mean_error"], 2),
                    **grid_parts(session),
                }
            )
        finally:
            session.close()
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+")
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--at", default=None, help="only these checkpoints, comma-separated (default: all)")
    args = parser.parse_args()
    at = {int(v) for v in args.at.split(",")} if args.at else None
    out = {}
    for path in args.runs:
        out[str(path)] = trace(path, at)
        print(path)
        for row in out[str(path)]:
            print("  " + "  ".join(f"{k}={v}" for k, v in row.items()), flush=True)
    if args.json is not None:
        args.json.write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
