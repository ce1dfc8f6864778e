"""Where the data are, does X_c follow? (issue 8: the part of X where a run's X_c ends)

At checkpoint N of a run, on a regular grid of the bounding box: the share of a region's true
reachable cells that lie within ``--near`` of a data outcome, the share that ``X~_c`` (5.80) covers,
and, at the cells near data but outside ``X~_c``, the inverse's miss in the forward model
``||phi_hat(pi(x)) - x||`` (median). With ``--train ROUNDS`` the inverse is then trained further on
(5.81), ROUNDS learner iterations without new data (``method.epochs`` Adam steps each); with
``--fresh-width W`` a new ``mlp`` inverse of width W replaces the run's before that training. Nothing
is written to the run. With ``--consolidate ROUNDS`` (instead), each round applies the inverse at every
data outcome in the region (``pi(x_i)``, on the run's plant) and tells the learner each row (it trains
after each, as in a run): does data on the inverse's own commands convert into X~_c where data on other
commands did not? Needs a plant that knows its true reachable set.

Usage: ``python bench/region_coverage.py RUN.h5 --at N --region 0,-0.75:0.24,0.05 [--train 100]
[--fresh-width 256] [--consolidate 2] [--json OUT]``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np


def coverage(learner: Any, plant: Any, grid: np.ndarray, region: np.ndarray, near: float) -> dict[str, float]:
    """Shares (%) of the region's true cells near the data and in X~_c, of all true cells in X~_c, and the miss."""
    import torch

    from aiml.method.estimate import as_tensor, min_distance

    true = np.asarray(plant.true_reachable(grid), dtype=bool)
    cells = true & region
    in_xc = learner.estimate_reachable(grid)
    close = min_distance(grid, np.asarray(learner.data_x)) < near
    with torch.no_grad():
        reached = learner.plugins.forward.predict(learner.plugins.inverse.predict(as_tensor(grid, learner.device)))
    miss = np.linalg.norm(reached.cpu().numpy() - grid, axis=1)
    unused = cells & close & ~in_xc
    return {
        "region_near_data_pct": round(100 * float((cells & close).sum() / cells.sum()), 1),
        "region_in_xc_pct": round(100 * float((cells & in_xc).sum() / cells.sum()), 1),
        "all_in_xc_pct": round(100 * float((true & in_xc).sum() / true.sum()), 1),
        "miss_near_data_outside_xc_mm": round(1000 * float(np.median(miss[unused])), 1) if unused.any() else 0.0,
    }


def consolidate_round(
    learner: Any, plugins: Any, low: np.ndarray, high: np.ndarray, grid: np.ndarray, region: np.ndarray, near: float
) -> dict[str, Any]:
    """Apply ``pi`` at every data outcome inside ``[low, high]``, tell the learner each row; coverage after."""
    import torch

    from aiml.method.estimate import as_tensor

    data = np.asarray(learner.data_x)
    targets = data[np.all((data >= low) & (data <= high), axis=1)]
    with torch.no_grad():
        commands = plugins.inverse.predict(as_tensor(targets, learner.device)).cpu().numpy()
    for u, x, outcome in zip(commands, targets, plugins.plant.apply_batch(commands), strict=True):
        learner.tell(u, x, outcome)
    return {"rows": len(targets), **coverage(learner, plugins.plant, grid, region, near)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--at", type=int, required=True, help="checkpoint (rows)")
    parser.add_argument("--region", required=True, help="box of X 'LOW:HIGH', comma-separated: 0,-0.75:0.24,0.05")
    parser.add_argument("--near", type=float, default=0.02, help="distance from a data outcome (plant units)")
    parser.add_argument("--cells", type=int, default=140, help="grid cells along the box's longer side")
    parser.add_argument("--train", type=int, default=0, help="learner iterations of training without new data")
    parser.add_argument("--fresh-width", type=int, default=0, help="replace the inverse by a new mlp of this width")
    parser.add_argument("--consolidate", type=int, default=0, help="rounds of pi(x_i) at the region's data outcomes")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()

    from aiml.protocols import PluginContext
    from aiml.running.session import reopen

    session = reopen(args.run, writable=False, at=args.at)
    try:
        learner, plugins = session.learner, session.plugins
        box = plugins.problem.bounding_box
        low, high = box.low_array, box.high_array
        step = float(np.max(high - low)) / args.cells
        axes = [np.arange(lo + step / 2, hi, step) for lo, hi in zip(low, high, strict=True)]
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, len(low))
        low_text, _, high_text = args.region.partition(":")
        region_low, region_high = np.array(low_text.split(","), float), np.array(high_text.split(","), float)
        region = np.all((grid >= region_low) & (grid <= region_high), axis=1)
        result: dict[str, Any] = {
            "run": args.run.name,
            "at": args.at,
            "before": coverage(learner, plugins.plant, grid, region, args.near),
        }
        if args.fresh_width:
            inverse = plugins.inverse
            config = inverse.config.model_copy(update={"width": args.fresh_width})
            plugins.inverse = type(inverse)(
                config, PluginContext(rng=np.random.default_rng(0), problem=plugins.problem)
            )
            result["fresh_width"] = args.fresh_width
        for _ in range(args.train):
            learner._learn()
        result["consolidate"] = [
            consolidate_round(learner, plugins, region_low, region_high, grid, region, args.near)
            for _ in range(args.consolidate)
        ]
        if args.train or args.fresh_width:
            result["after"] = coverage(learner, plugins.plant, grid, region, args.near)
            result["train_steps"] = args.train * learner.method.epochs
    finally:
        session.close()
    print(json.dumps(result))
    if args.json:
        args.json.write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
