"""Which kernel length-scale (and beta) makes exploration on sim-arm thesis-like? (docs/sim-arm.md)

    python bench/sim_arm_lengthscale.py --out docs/results/sim_arm_lengthscale.json [--budget 300]

For each (l, beta, d_X): one run with the sim-arm defaults otherwise, evaluated every 100 points on
grid137 (mean reaching error, bound validity), plus the coverage of the true reachable set by
X_c (fraction of the 30x30 integral-grid points inside the true set that are in X_c) and the
spread of the commands the inverse used (5-95 % range per muscle, in length-scales).
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

#: (l, beta, d_X) of docs/sim-arm.md: the thesis's, a wider trust region, shorter and longer length-scales.
SETTINGS = "0.2:2,0.2:2:0.2,0.25:2,0.15:2,0.35:2,0.35:4,0.5:2,0.5:1"


def parse_settings(text: str) -> list[tuple[float, float, float]]:
    """``"l:beta[:d_X],..."`` -> ``[(l, beta, d_X), ...]`` (d_X default 0.1 m, the thesis's)."""
    out = []
    for item in text.split(","):
        parts = [float(v) for v in item.split(":")]
        out.append((parts[0], parts[1], parts[2] if len(parts) > 2 else 0.1))
    return out


def one(l_scale: float, beta: float, trust: float, budget: int, every: int, out: Path, seed: int) -> dict:
    import torch

    torch.set_num_threads(1)
    from aiml.analysis.evaluate import load_targets, reach, summarise
    from aiml.running.assemble import resolve
    from aiml.running.session import create, explore, reopen

    suffix = "" if trust == 0.1 else f"-dx{trust}"
    path = out / f"sim-arm-l{l_scale}-b{beta}{suffix}-s{seed}.h5"
    start = time.time()
    if not path.exists():
        resolved = resolve(
            {
                "plant": {"name": "sim-arm", "workers": 1},
                "forward": {"length_scale": l_scale},
                "method": {"beta": beta, "trust_radius": trust},
                "run": {"budget": budget, "seed": seed, "snapshot_every": every, "torch_threads": 1},
            }
        )
        session = create(resolved, path)
        try:
            explore(session)
        finally:
            session.close()
    seconds = time.time() - start
    curve = []
    for n in range(every, budget + 1, every):
        session = reopen(path, writable=False, at=n)
        try:
            plant, learner = session.plugins.plant, session.learner
            _, targets = load_targets("grid137", plant, 2)
            result = reach(plant, session.plugins.inverse, session.plugins.forward, targets, learner.bound)
            grid = learner.integral_grid
            truth = plant.true_reachable(grid)
            xc = learner.estimate_reachable(grid)
            u = np.asarray(learner.data_u)
            spread = (np.percentile(u, 95, axis=0) - np.percentile(u, 5, axis=0)) / l_scale
            curve.append(
                {
                    "n": n,
                    **summarise(result),
                    "coverage": float(np.mean(xc[truth])),
                    "xc_outside_true": int(np.sum(xc & ~truth)),
                    "u_p95": np.percentile(u, 95, axis=0).tolist(),
                    "spread_in_lengthscales": spread.tolist(),
                }
            )
        finally:
            session.close()
    return {
        "length_scale": l_scale,
        "beta": beta,
        "trust_radius": trust,
        "seed": seed,
        "seconds": seconds,
        "curve": curve,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", type=Path, default=Path("docs/results/sim_arm_lengthscale.json"))
    parser.add_argument("--budget", type=int, default=300)
    parser.add_argument("--every", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--settings",
        type=parse_settings,
        default=parse_settings(SETTINGS),
        help="l:beta[:d_X],... (default: the four of docs/sim-arm.md)",
    )
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    runs = args.out.parent / "runs"
    runs.mkdir(parents=True, exist_ok=True)
    with ProcessPoolExecutor(args.workers) as pool:
        futures = [
            pool.submit(one, l_scale, beta, trust, args.budget, args.every, runs, args.seed)
            for l_scale, beta, trust in args.settings
        ]
        results = [f.result() for f in futures]
    args.out.write_text(json.dumps(results, indent=1))
    for r in results:
        for p in r["curve"]:
            print(
                f"l={r['length_scale']:<5} beta={r['beta']:<4} d_X={r['trust_radius']:<4} "
                f"n={p['n']:4d} error {p['mean_error'] * 1000:7.2f} mm "
                f"(median {p['median_error'] * 1000:6.2f}) estimate {p['mean_estimate'] * 1000:7.2f} mm "
                f"bound {100 * p['bound_holds_fraction']:5.1f} % coverage {100 * p['coverage']:5.1f} % "
                f"spread/l {np.round(p['spread_in_lengthscales'], 1)}"
            )
        print(f"  {r['seconds']:.0f} s")


if __name__ == "__main__":
    main()
