"""The calibrated bound of a run at each of its checkpoints (issue 8: stuck seeds against good ones).

Each checkpoint's ``extra`` stores the calibrated ``beta`` and jitter floor; this restores the learner
at every kept checkpoint, recomputes them from the data (they agree with the stored ones) and prints,
per checkpoint: ``beta`` and the floor per output, the 95 % quantile of the
leave-one-out ratios ``|r_i| / s_-i`` behind ``beta``, the integral-grid points in X_c after that
row, and the grid137 mean error where the run evaluated at that n.

Usage: ``python bench/beta_trace.py RUN.h5 [RUN.h5 ...] [--json OUT]`` (a forward model with
``calibrated_bound`` and ``loo_residuals``, e.g. ``krr``; read-only).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def trace(path: Path) -> list[dict]:
    from aiml.running.session import reopen
    from aiml.store.runfile import RunFile

    with RunFile.open(path) as run:
        checkpoints = run.checkpoints()
        metrics = run.metrics()
        evaluations = {k: run.evaluation_summary(k) for k in run.evaluations()}
    rows = []
    for n in checkpoints:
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
                }
            )
        finally:
            session.close()
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    out = {}
    for path in args.runs:
        out[str(path)] = trace(path)
        print(path)
        for row in out[str(path)]:
            print("  " + "  ".join(f"{k}={v}" for k, v in row.items()), flush=True)
    if args.json is not None:
        args.json.write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
