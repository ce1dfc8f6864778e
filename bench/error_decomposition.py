"""Where does a run's reaching error come from? (issue 8: <= 3 mm at 1200 points)

At an evaluation ``TARGETS@N`` stored in a run file (``aiml evaluate``), the grid's targets inside and
outside ``X~_c`` (estimate < c) are split into three distances:

- the plant's error ``||f(u) - x||`` (what ``aiml evaluate`` reports), with ``u = pi(x)`` the stored command;
- the inverse's miss in the forward model, ``||phi_hat(u) - x||`` (the first term of (5.81));
- the forward model's error at the command, ``||f(u) - phi_hat(u)||``.

With ``--optimise STEPS`` it also minimises (5.81)'s integrand per target, starting from ``pi(x)``
(Adam on ``u``, clamped to the limits; with and without the bound term): the miss that the
objective itself would leave, against the one the network leaves. With ``--distances K`` it lists
the targets outside ``X~_c`` with their error and their distance to ``X~_c`` on the ``K x K`` map of
``aiml report`` (a target missed by about its distance was extrapolated to sensibly; one missed by far
more was not). Nothing is written to the run.

Usage: ``python bench/error_decomposition.py RUN.h5 --at N [--targets grid137] [--optimise 1500]
[--distances 120] [--json OUT]``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np


def summary(values: np.ndarray) -> dict[str, float]:
    """Mean and median in millimetres (the values are in metres)."""
    if not len(values):
        return {"mean_mm": float("nan"), "median_mm": float("nan")}
    return {"mean_mm": round(1000 * float(values.mean()), 3), "median_mm": round(1000 * float(np.median(values)), 3)}


def per_target_optimum(session: Any, targets: np.ndarray, steps: int, use_bound: bool) -> dict[str, Any]:
    """Minimise ``||phi(u) - x||^2 (+ ||beta s(u) + f||^2) + eta ||u||^2`` per target from ``u = pi(x)``."""
    import torch

    from aiml.method.estimate import as_tensor
    from aiml.method.objective import InverseObjective

    learner, plugins = session.learner, session.plugins
    x = as_tensor(targets, learner.device)
    low = torch.as_tensor(plugins.problem.limits.low_array, device=x.device)
    high = torch.as_tensor(plugins.problem.limits.high_array, device=x.device)
    with torch.no_grad():
        start = plugins.inverse.predict(x)
    objective = InverseObjective(
        plugins.forward, learner.bound, learner.method.eta, learner.d, use_bound, learner.device
    )
    u = start.clone().requires_grad_(True)
    optimiser = torch.optim.Adam([u], lr=1e-3)
    for _ in range(steps):
        optimiser.zero_grad()
        objective(u.clamp(low, high), x).backward()
        optimiser.step()
    with torch.no_grad():
        command = u.clamp(low, high)
        miss = torch.linalg.norm(plugins.forward.predict(command) - x, dim=1).cpu().numpy()
        moved = torch.linalg.norm(command - start, dim=1).cpu().numpy()
    return {"model_miss": summary(miss), "command_moved_median": round(float(np.median(moved)), 5)}


def distances_to_xc(
    run: Path, at: int, k: int, targets: np.ndarray, error: np.ndarray, outside: np.ndarray
) -> list[dict[str, Any]]:
    """Each target outside X~_c: its error and its distance to the nearest X~_c cell of the ``k x k`` map (mm)."""
    from aiml.analysis.report.maps import maps_at

    maps = maps_at(run, at, k)
    grid_x, grid_y = np.meshgrid(*maps.axes, indexing="ij")
    cells = np.stack([grid_x[maps.xc], grid_y[maps.xc]], axis=1)
    rows = []
    for target, err in zip(targets[outside], error[outside], strict=True):
        distance = float(np.min(np.linalg.norm(cells - target, axis=1))) if len(cells) else None
        rows.append(
            {
                "target": [round(float(v), 4) for v in target],
                "error_mm": round(1000 * float(err), 2),
                "distance_to_xc_mm": None if distance is None else round(1000 * distance, 2),
            }
        )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--at", type=int, required=True, help="the evaluation's number of points")
    parser.add_argument("--targets", default="grid137", help="the evaluation's target set")
    parser.add_argument("--optimise", type=int, default=0, help="Adam steps of the per-target optimum (0 = skip)")
    parser.add_argument(
        "--distances", type=int, default=0, help="map size K for the outside targets' distances (0 = skip)"
    )
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()

    import h5py
    import torch

    from aiml.method.estimate import as_tensor
    from aiml.running.session import reopen

    with h5py.File(args.run, "r") as stored:
        name, evaluations = f"{args.targets}@{args.at}", sorted(stored.get("evaluations", {}))
        if name not in evaluations:
            raise SystemExit(f"{args.run}: no evaluation {name}; it has {', '.join(evaluations) or 'none'}")
        group = stored[f"evaluations/{name}"]
        targets, commands = group["targets"][:], group["u"][:]
        reached, estimate = group["reached"][:], group["estimate"][:]
    session = reopen(args.run, writable=False, at=args.at)
    try:
        with torch.no_grad():
            predicted = session.plugins.forward.predict(as_tensor(commands, session.learner.device)).cpu().numpy()
        inside = estimate < session.learner.method.c
        plant_error = np.linalg.norm(reached - targets, axis=1)
        result: dict[str, Any] = {"run": args.run.name, "at": args.at, "targets": args.targets}
        for name, mask in (("inside_xc", inside), ("outside_xc", ~inside)):
            result[name] = {
                "count": int(mask.sum()),
                "plant_error": summary(plant_error[mask]),
                "model_miss": summary(np.linalg.norm(predicted - targets, axis=1)[mask]),
                "model_error": summary(np.linalg.norm(reached - predicted, axis=1)[mask]),
                "estimate": summary(estimate[mask]),
            }
        if args.distances:
            result["outside_xc_targets"] = distances_to_xc(
                args.run, args.at, args.distances, targets, plant_error, ~inside
            )
        if args.optimise and inside.any():
            result["per_target_optimum_inside_xc"] = {
                "steps": args.optimise,
                "with_bound": per_target_optimum(session, targets[inside], args.optimise, True),
                "without_bound": per_target_optimum(session, targets[inside], args.optimise, False),
            }
    finally:
        session.close()
    print(json.dumps(result))
    if args.json:
        args.json.write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
