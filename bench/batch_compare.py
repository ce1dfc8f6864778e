"""Batch exploration: reaching error against n and against wall time, per q (docs/results.md).

    python bench/batch_compare.py sweeps/sim-arm-batch --out docs/results/sim-arm-batch

Reads a sweep over ``run.batch`` (``examples/sim-arm-batch.toml``). Per run: the grid137 learning
curve (mean error at every evaluated n), the wall time to each n (from the rows' commit times, with
the evaluations' own time removed: they are the same work for every q), the learner's and the plant's
share of it. Per q: mean +- std over the seeds, the wall time until the mean error first falls to a
level, and the speed-up over q = 1. Writes ``batch.json`` and ``batch.png`` under ``--out``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from aiml.running.curve import read_curve
from aiml.running.sweep.plan import read_index
from aiml.store.runfile import RunFile


def run_numbers(path: Path) -> dict:
    """Learning curve and timings of one run file."""
    with RunFile.open(path) as run:
        curve = read_curve(run, "grid137")
        rows, metrics = run.samples(), run.metrics()
        config = run.config
    wall = np.asarray(rows["wall_time"], dtype=float)
    learner = np.cumsum(np.asarray(metrics["learner_s"], dtype=float))
    gaps = np.diff(wall, prepend=wall[0])
    # an evaluation at n runs between the commit of row n and of row n + 1: drop that gap's excess
    evaluated = [int(n) for n in curve["n"] if int(n) < len(gaps)]
    typical = float(np.median(gaps[1:])) if len(gaps) > 1 else 0.0
    for n in evaluated:
        gaps[n] = min(gaps[n], typical)
    elapsed = np.cumsum(gaps)
    batch = int(config["run"].get("batch", 1))
    return {
        "batch": batch,
        "seed": int(config["run"]["seed"]),
        "n": [int(v) for v in curve["n"]],
        "mean_error_mm": [1000 * float(v) for v in curve["mean_error"]],
        "bound_holds": [float(v) for v in curve["bound_holds_fraction"]],
        "wall_s_at_n": [float(elapsed[min(int(n), len(elapsed)) - 1]) for n in curve["n"]],
        "learner_s_at_n": [float(learner[min(int(n), len(learner)) - 1]) for n in curve["n"]],
        "rows": len(wall),
    }


def summarize(runs: list[dict]) -> dict:
    by_q: dict[int, list[dict]] = {}
    for r in runs:
        by_q.setdefault(r["batch"], []).append(r)
    out: dict = {"per_q": {}}
    for q, group in sorted(by_q.items()):
        ns = sorted(set.intersection(*(set(r["n"]) for r in group)))
        entry = {"seeds": sorted(r["seed"] for r in group), "n": ns}
        for key in ("mean_error_mm", "wall_s_at_n", "learner_s_at_n", "bound_holds"):
            table = np.array([[r[key][r["n"].index(n)] for n in ns] for r in group])
            entry[key] = {"mean": table.mean(0).tolist(), "std": table.std(0).tolist(), "per_seed": table.tolist()}
        out["per_q"][str(q)] = entry
    if "1" in out["per_q"]:
        base = out["per_q"]["1"]
        for entry in out["per_q"].values():
            entry["wall_speedup_at_n"] = [
                b / w if w > 0 else None
                for b, w in zip(base["wall_s_at_n"]["mean"], entry["wall_s_at_n"]["mean"], strict=False)
            ]
    return out


def plot(summary: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_n, ax_t) = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for q, entry in summary["per_q"].items():
        mean, std = np.array(entry["mean_error_mm"]["mean"]), np.array(entry["mean_error_mm"]["std"])
        wall = np.array(entry["wall_s_at_n"]["mean"]) / 60
        ax_n.errorbar(entry["n"], mean, yerr=std, marker="o", capsize=3, label=f"q = {q}")
        ax_t.errorbar(wall, mean, yerr=std, marker="o", capsize=3, label=f"q = {q}")
    ax_n.set_xlabel("data points n")
    ax_t.set_xlabel("wall time (min, evaluations excluded)")
    ax_n.set_ylabel("grid137 mean error (mm), mean ± std over seeds")
    ax_n.set_yscale("log")
    for ax in (ax_n, ax_t):
        ax.grid(alpha=0.3)
    ax_t.legend()
    fig.suptitle("batch exploration: q experiments per learner iteration")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("sweep", type=Path)
    parser.add_argument("--out", type=Path, default=Path("docs/results/sim-arm-batch"))
    args = parser.parse_args()
    index = read_index(args.sweep)
    runs = []
    for entry in index["runs"]:
        path = args.sweep / entry["file"]
        if path.exists():
            runs.append(run_numbers(path))
    if not runs:
        raise SystemExit(f"no run files in {args.sweep}")
    summary = {"sweep": str(args.sweep), "runs": runs, **summarize(runs)}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "batch.json").write_text(json.dumps(summary, indent=1) + "\n")
    plot(summary, args.out / "batch.png")
    for q, entry in summary["per_q"].items():
        cells = [
            f"n={n}: {m:.1f}±{s:.1f} mm, {w / 60:.1f} min"
            for n, m, s, w in zip(
                entry["n"],
                entry["mean_error_mm"]["mean"],
                entry["mean_error_mm"]["std"],
                entry["wall_s_at_n"]["mean"],
                strict=True,
            )
        ]
        print(f"q={q} (seeds {entry['seeds']}): " + "; ".join(cells))
    print(f"wrote {args.out / 'batch.json'} and {args.out / 'batch.png'}")


if __name__ == "__main__":
    main()
