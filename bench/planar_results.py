"""docs/results.md, planar-arm part: grid137 error against n for three explorers and 3 seeds.

    python bench/planar_results.py --out docs/results [--budget 600] [--seeds 3] [--every 50]

Each (explorer, seed) run is one run file under ``<out>/runs``; the learner state is kept
every ``--every`` points and evaluated on grid137 afterwards (evaluation never feeds the
learner). Runs go through a process pool of 2 workers (one torch thread each).
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

EXPLORERS = ("fill-distance", "random-box", "random-xc")


def one_run(explorer: str, seed: int, budget: int, every: int, out: Path) -> dict:
    import torch

    torch.set_num_threads(1)
    from aiml.analysis.evaluate import load_targets, reach, summarise
    from aiml.running.assemble import resolve
    from aiml.running.session import create, explore, reopen

    path = out / "runs" / f"planar-{explorer}-s{seed}.h5"
    start = time.time()
    if not path.exists():
        resolved = resolve(
            {
                "plant": {"name": "planar-arm"},
                "explorer": {"name": explorer},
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
            _, targets = load_targets("grid137", session.plugins.plant, 2)
            result = reach(
                session.plugins.plant, session.plugins.inverse, session.plugins.forward, targets, session.learner.bound
            )
            curve.append({"n": n, **summarise(result)})
        finally:
            session.close()
    return {"explorer": explorer, "seed": seed, "seconds": seconds, "curve": curve}


def plot(results: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5), dpi=120)
    for explorer in EXPLORERS:
        runs = [r for r in results if r["explorer"] == explorer]
        n = np.array([p["n"] for p in runs[0]["curve"]])
        err = np.array([[p["mean_error"] * 1000 for p in r["curve"]] for r in runs])
        mean, std = err.mean(0), err.std(0)
        ax.plot(n, mean, label=f"{explorer} ({len(runs)} seeds)")
        ax.fill_between(n, np.maximum(mean - std, 1e-2), mean + std, alpha=0.2)
    ax.set_yscale("log")
    ax.set_xlabel("data points n")
    ax.set_ylabel("grid137 mean reaching error (mm)")
    ax.set_title("planar-arm: reaching error vs. points (mean ± std over seeds)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", type=Path, default=Path("docs/results"))
    parser.add_argument("--budget", type=int, default=600)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--every", type=int, default=50)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    (args.out / "runs").mkdir(parents=True, exist_ok=True)
    jobs = [(e, s) for s in range(args.seeds) for e in EXPLORERS]
    with ProcessPoolExecutor(args.workers) as pool:
        futures = [pool.submit(one_run, e, s, args.budget, args.every, args.out) for e, s in jobs]
        results = [f.result() for f in futures]
    (args.out / "planar_arm.json").write_text(json.dumps(results, indent=1))
    plot(results, args.out / "planar_arm_error.png")
    for explorer in EXPLORERS:
        runs = [r for r in results if r["explorer"] == explorer]
        for i, point in enumerate(runs[0]["curve"]):
            errs = [r["curve"][i]["mean_error"] * 1000 for r in runs]
            ests = [r["curve"][i]["mean_estimate"] * 1000 for r in runs]
            holds = [r["curve"][i]["bound_holds_fraction"] * 100 for r in runs]
            print(
                f"{explorer:14s} n={point['n']:4d} error {np.mean(errs):8.2f} ± {np.std(errs):7.2f} mm  "
                f"estimate {np.mean(ests):8.2f} mm  bound holds {np.mean(holds):5.1f} %"
            )
        print(f"{explorer:14s} time per run {np.mean([r['seconds'] for r in runs]):.0f} s")


if __name__ == "__main__":
    main()
