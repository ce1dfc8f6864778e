"""Which commands reach the targets a run's X~_c misses? (issue 8: why coverage stops short of X)

At checkpoint N of a run, takes the targets of the evaluation ``TARGETS@N`` whose error estimate is at
least ``c`` (outside ``X~_c``) and, for each, searches a command that reaches it **on the run's plant**
(Powell's method inside the limits, from the evaluation's own command (``pi(x*)``, refined as the run's
controller does, docs/learned-settings.md section 8) and from the data command whose outcome lies nearest;
a command that does not settle counts 1 plant unit worse). Reported per target: the run's error there,
the nearest data outcome, how close the search came, the command, which inputs sit at a limit (``0`` /
``1`` per input, ``.`` otherwise), the forward model's error scale ``s(u*)`` there and the distance of
``u*`` from the nearest data command in kernel length-scales (``HasKernelCoordinates``; per output).
A target reached only by commands many length-scales from the data, on a face of ``U``, is one that
steps inside a trust region in ``U`` reach only through a chain of successes.

Nothing is written to the run (a counterfactual). Costs up to ``2 x maxfev`` plant experiments per target
(sim-arm: about half a minute per target at ``--maxfev 150`` on one core).

Usage: ``python bench/missing_targets.py RUN.h5 --at N [--targets grid137] [--maxfev 150] [--json OUT]``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np


def faces(u: np.ndarray, low: np.ndarray, high: np.ndarray, tolerance: float = 0.02) -> str:
    """``0`` / ``1`` for each input within ``tolerance`` of its width from its low / high limit, else ``.``."""
    width = high - low
    marks = np.where(u <= low + tolerance * width, "0", np.where(u >= high - tolerance * width, "1", "."))
    return "".join(marks.tolist())


def search_command(plant: Any, target: np.ndarray, starts: list[np.ndarray], limits: Any, maxfev: int) -> Any:
    """The best of Powell searches from ``starts`` for a command whose outcome is ``target`` (``scipy`` result)."""
    from scipy.optimize import minimize

    low, high = limits.low_array, limits.high_array

    def miss(u: np.ndarray) -> float:
        outcome = plant.apply(np.clip(u, low, high))
        return float(np.linalg.norm(np.asarray(outcome.x) - target)) + (0.0 if outcome.settled else 1.0)

    best = None
    for start in starts:
        inner = np.clip(start, low + 1e-6 * (high - low), high - 1e-6 * (high - low))
        result = minimize(
            miss,
            inner,
            method="Powell",
            bounds=list(zip(low, high, strict=True)),
            options={"maxfev": maxfev, "xtol": 1e-3, "ftol": 1e-5},
        )
        if best is None or result.fun < best.fun:
            best = result
    return best


def missing_targets(path: Path, at: int, targets: str, maxfev: int) -> dict[str, Any]:
    import torch

    from aiml.method.estimate import as_tensor
    from aiml.protocols import HasKernelCoordinates
    from aiml.running.session import reopen
    from aiml.store.runfile import RunFile

    with RunFile.open(path) as run:
        name = f"{targets}@{at}"
        if name not in run.evaluations():
            raise SystemExit(f"{path} has no evaluation {name}; it has {sorted(run.evaluations())}")
        record = run.read_evaluation(name)
    session = reopen(path, writable=False, at=at)
    try:
        ctx = session.learner.exploration_context([], {})
        plant, forward = session.plugins.plant, session.plugins.forward
        data_x, data_u = np.asarray(ctx.data_x), np.asarray(ctx.data_u)
        limits = ctx.limits
        outside = np.flatnonzero(np.asarray(record["estimate"]) >= ctx.c)
        rows = []
        for i in outside:
            target = np.asarray(record["targets"][i], dtype=np.float64)
            evaluated = np.asarray(record["u"][i], dtype=np.float64)  # the command whose miss is the run's error
            nearest = int(np.argmin(np.linalg.norm(data_x - target, axis=1)))
            best = search_command(plant, target, [evaluated, data_u[nearest]], limits, maxfev)
            u = np.clip(best.x, limits.low_array, limits.high_array)
            with torch.no_grad():
                _, scale = forward.predict_with_error_scale(as_tensor(u[None], ctx.device))
            row = {
                "target": [round(float(v), 4) for v in target],
                "error_mm": round(1e3 * float(record["error"][i]), 1),
                "nearest_data_mm": round(1e3 * float(np.linalg.norm(data_x[nearest] - target)), 1),
                "reached_mm": round(1e3 * float(best.fun), 1),
                "command": [round(float(v), 4) for v in u],
                "faces": faces(u, limits.low_array, limits.high_array),
                "error_scale": round(float(scale.max()), 3),
            }
            if isinstance(forward, HasKernelCoordinates):
                z_data = np.asarray(forward.kernel_coordinates(data_u))
                z_u = np.asarray(forward.kernel_coordinates(u[None]))
                row["length_scales_from_data"] = [
                    round(float(np.sqrt(((zd - zu) ** 2).sum(axis=1)).min()), 2)
                    for zd, zu in zip(z_data, z_u, strict=True)
                ]
            rows.append(row)
        return {"run": path.name, "at": at, "targets": targets, "outside": len(outside), "rows": rows}
    finally:
        session.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--at", type=int, required=True, help="checkpoint with an evaluation (rows)")
    parser.add_argument("--targets", default="grid137", help="the evaluation's target set")
    parser.add_argument("--maxfev", type=int, default=150, help="plant experiments per search start (count)")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    result = missing_targets(args.run, args.at, args.targets, args.maxfev)
    print(f"{result['run']} at {result['at']}: {result['outside']} {args.targets} targets outside X~_c")
    for row in result["rows"]:
        print("  " + json.dumps(row))
    if args.json:
        args.json.write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
