"""What would an expansion step find, if taken now? (issue 8: the parts of X a run never enters)

At checkpoint N of a run, builds the ``expansion`` explorer's candidate commands as the run's
explorer would (random steps from ``pi(x_i)``, or from the data commands ``u_i``), keeps those inside a
trust region ``s(u) <= limit`` whose predicted outcome lies in the bounding box and away from the
recent targets, takes the ``--top`` best by predicted gain (distance of ``phi(u)`` from the data), and
applies them **on the run's plant** (a counterfactual: nothing is written to the run). Reported per
candidate family: the share that truly landed at least ``max(d_T, c)`` from every data outcome
(novel), the median true gain (distance from the data; 0 if unsettled), the predicted gain, and with
``--region`` the share of novel outcomes inside that box of X (e.g. a part the run never entered).

Families: ``pi@LIMIT`` (the explorer's own candidates, trust region LIMIT) and ``data@LIMIT`` (steps
from the data commands, ``explorer.step_from = "inverse+data"``), and ``sparse1`` / ``sparse2`` (steps
along one or two inputs only, of log-uniform size up to each input's full width, from ``pi(x_i)``).

Usage: ``python bench/expansion_counterfactual.py RUN.h5 --at N [--at M ...] [--top 30]
[--families pi@0.5,pi@0.7,data@0.5,sparse1,sparse2] [--region 0,-0.75:0.24,0.05] [--json OUT]``.
Costs ``top`` plant experiments per family and checkpoint (sim-arm: about a minute for five families).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np


def sparse_steps(base: np.ndarray, low: np.ndarray, high: np.ndarray, inputs: int, k: int, rng: Any) -> np.ndarray:
    """``k`` steps from random rows of ``base`` along ``inputs`` random inputs, each of log-uniform size
    1-100 % of the input's width and a random sign, clipped to the limits."""
    start = base[rng.integers(0, len(base), k)].copy()
    size = np.exp(rng.uniform(np.log(0.01), 0.0, (k, 1)))
    direction = np.zeros_like(start)
    for _ in range(inputs):
        direction[np.arange(k), rng.integers(0, base.shape[1], k)] = rng.choice([-1.0, 1.0], k)
    clipped: np.ndarray = np.clip(start + size * direction * (high - low), low, high)
    return clipped


def counterfactual(
    path: Path, at: int, families: list[str], top: int, region: tuple[np.ndarray, np.ndarray] | None
) -> dict[str, Any]:
    import torch

    from aiml.method.estimate import as_tensor, min_distance
    from aiml.running.session import reopen

    session = reopen(path, writable=False, at=at)
    try:
        ctx = session.learner.exploration_context([], {})
        explorer, plant = session.plugins.explorer, session.plugins.plant
        if not hasattr(explorer, "_candidates"):
            raise SystemExit(f"{path}: the run's explorer is not 'expansion'")
        data_x, data_u = np.asarray(ctx.data_x), np.asarray(ctx.data_u)
        low, high = ctx.limits.low_array, ctx.limits.high_array
        box = ctx.bounding_box
        with torch.no_grad():
            from_inverse = ctx.inverse.predict(as_tensor(data_x, ctx.device)).cpu().numpy()
        rng = np.random.default_rng(at)
        threshold = max(ctx.target_separation, ctx.c)
        result: dict[str, Any] = {"run": path.name, "at": at, "threshold_m": threshold}
        for family in families:
            kind, _, limit_text = family.partition("@")
            limit = float(limit_text) if limit_text else explorer.config.uncertainty_limit
            k = explorer.config.candidates
            if kind in ("pi", "data"):
                candidates, _ = explorer._candidates(ctx, from_inverse if kind == "pi" else data_u)
            elif kind in ("sparse1", "sparse2"):
                candidates = sparse_steps(from_inverse, low, high, int(kind[-1]), k, rng)
            else:
                raise SystemExit(f"unknown family {family!r}")
            with torch.no_grad():
                phi_t, s = ctx.forward.predict_with_error_scale(as_tensor(candidates, ctx.device))
            phi, largest_s = phi_t.cpu().numpy(), s.max(dim=1).values.cpu().numpy()
            inside = np.all((phi >= box.low_array) & (phi <= box.high_array), axis=1)
            eligible = (largest_s <= limit) & inside & ctx.history_allows(phi)
            predicted = min_distance(phi, data_x)
            chosen = np.argsort(-np.where(eligible, predicted, -np.inf))[: min(top, int(eligible.sum()))]
            outcomes = plant.apply_batch(candidates[chosen]) if len(chosen) else []
            reached = np.array([o.x for o in outcomes]).reshape(-1, data_x.shape[1])
            settled = np.array([o.settled for o in outcomes], dtype=bool)
            gain = np.where(settled, min_distance(reached, data_x), 0.0) if len(chosen) else np.zeros(0)
            novel = gain >= threshold
            row = {
                "eligible": round(float(eligible.mean()), 3),
                "evaluated": len(chosen),
                "novel": round(float(novel.mean()), 3) if len(chosen) else None,
                "true_gain_median_m": round(float(np.median(gain)), 4) if len(chosen) else None,
                "predicted_gain_median_m": round(float(np.median(predicted[chosen])), 4) if len(chosen) else None,
                "unsettled": int((~settled).sum()),
            }
            if region is not None and len(chosen):
                in_region = np.all((reached >= region[0]) & (reached <= region[1]), axis=1)
                row["novel_in_region"] = round(float((novel & in_region).mean()), 3)
            result[family] = row
        return result
    finally:
        session.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--at", type=int, action="append", required=True, help="checkpoint(s), rows")
    parser.add_argument("--top", type=int, default=30, help="candidates applied per family (count)")
    parser.add_argument("--families", default="pi@0.5,pi@0.7,data@0.5,sparse1,sparse2")
    parser.add_argument("--region", default=None, help="box of X 'LOW:HIGH', comma-separated: 0,-0.75:0.24,0.05")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    region = None
    if args.region:
        low_text, _, high_text = args.region.partition(":")
        region = (np.array(low_text.split(","), dtype=float), np.array(high_text.split(","), dtype=float))
    results = [counterfactual(args.run, at, args.families.split(","), args.top, region) for at in args.at]
    for r in results:
        print(json.dumps(r))
    if args.json:
        args.json.write_text(json.dumps(results, indent=1) + "\n")


if __name__ == "__main__":
    main()
