"""The thesis's alternative reachable set (5.8) against the default method on a plant (docs/gp-classifier.md).

    nice -n 10 .venv/bin/python bench/gp_classifier_compare.py [--out /tmp/gpc] [--budget 300] [--seeds 0 1]
        [--plant planar-arm] [--set plant.workers=1 ...]

Two variants, each seed a run of ``--budget`` points with grid137 evaluated every 100:

- ``default``: the default method (explorer ``expansion``, training over ``X~_c``, 5.81);
- ``gp-classifier``: ``--explorer gp-classifier --set method.training_set=explorer`` (5.106-5.108).

Per n (every 100) it prints, mean +- std over the seeds: the coverage of the true reachable set ``X``
by the estimated set (``X~_c`` for ``default``, ``X_g`` for ``gp-classifier``; its ``X~_c`` too, as
``gp-classifier (X~_c)``), the false-reachable share (share of the estimated set outside ``X``),
the estimated set's size relative to ``X``, all on the exploration grid, and the grid137 mean
reaching error (mm). Runs are resumed where a file exists; one run at a time.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

VARIANTS = {
    "default": [],
    "gp-classifier": ["--explorer", "gp-classifier", "--set", "method.training_set=explorer"],
}


def run(path: Path, plant: str, seed: int, budget: int, options: list[str]) -> None:
    """Explore (or resume) one run file through the CLI, as a user would."""
    from aiml.store.runfile import RunFile

    aiml = [sys.executable, "-m", "aiml.cli.main"]
    if path.exists():
        with RunFile.open(path) as store:
            if store.n_rows >= budget:
                return
        cmd = [*aiml, "resume", str(path), "--budget", str(budget), "--quiet"]
    else:
        cmd = [*aiml, "explore", "--plant", plant, "--budget", str(budget), "--seed", str(seed)]
        cmd += ["--eval-every", "100", "--targets", "grid137", "--set", "run.torch_threads=1"]
        cmd += ["--out", str(path), "--quiet", *options]
    print("$", " ".join(cmd[2:]).replace("aiml.cli.main", "aiml"), flush=True)
    subprocess.run(cmd, check=True)


def set_scores(estimated: np.ndarray, true: np.ndarray) -> dict[str, float]:
    """Coverage of ``true`` by ``estimated``, the share of ``estimated`` outside ``true``, and the size ratio."""
    return {
        "coverage": float(estimated[true].mean()),
        "false_share": float((~true[estimated]).mean()) if estimated.any() else 0.0,
        "size_ratio": float(estimated.sum() / true.sum()),
    }


def measure(path: Path, n: int) -> dict[str, dict[str, float]]:
    """The scores of ``X~_c`` (and ``X_g`` where the explorer has one) at the checkpoint after ``n`` rows."""
    from aiml.protocols import EstimatesReachableSet
    from aiml.running.session import reopen

    session = reopen(path, writable=False, at=n)
    try:
        learner = session.learner
        grid = learner.explore_grid
        true = np.asarray(session.plugins.plant.true_reachable(grid), dtype=bool)
        error = 1000 * float(session.store.evaluation_summary(f"grid137@{n}")["mean_error"])
        sets = {"xc": learner.estimate_reachable(grid)}
        explorer = session.plugins.explorer
        if isinstance(explorer, EstimatesReachableSet):
            sets["xg"] = np.asarray(explorer.reachable_set(learner.exploration_context(), grid), dtype=bool)
        return {name: {**set_scores(mask, true), "error_mm": error} for name, mask in sets.items()}
    finally:
        session.close()


def table(records: dict[str, dict[int, list[dict[str, float]]]]) -> str:
    def cell(values: list[float], fmt: str) -> str:
        return f"{np.mean(values):{fmt}} +- {np.std(values):{fmt}}"

    lines = [
        "| variant (estimated set) | n | coverage of true X | false-reachable share | size / true X "
        "| grid137 mean error (mm) |",
        "|---|---|---|---|---|---|",
    ]
    for name, by_n in records.items():
        for n, rows in sorted(by_n.items()):
            scores = [cell([r[k] for r in rows], ".3f") for k in ("coverage", "false_share", "size_ratio")]
            lines.append(f"| {name} | {n} | {' | '.join(scores)} | {cell([r['error_mm'] for r in rows], '.2f')} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("/tmp/gpc"))
    parser.add_argument("--budget", type=int, default=300)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--plant", default="planar-arm")
    parser.add_argument("--set", dest="assignments", action="append", default=[], help="more --set for explore")
    args = parser.parse_args()
    extra = [word for assignment in args.assignments for word in ("--set", assignment)]
    args.out.mkdir(parents=True, exist_ok=True)
    records: dict[str, dict[int, list[dict[str, float]]]] = {
        "default (X~_c)": {},
        "gp-classifier (X_g)": {},
        "gp-classifier (X~_c)": {},
    }
    for seed in args.seeds:
        for variant, options in VARIANTS.items():
            path = args.out / f"{args.plant}-{variant}-s{seed}.h5"
            run(path, args.plant, seed, args.budget, [*options, *extra])
            for n in range(100, args.budget + 1, 100):
                scores = measure(path, n)
                if variant == "default":
                    records["default (X~_c)"].setdefault(n, []).append(scores["xc"])
                else:
                    records["gp-classifier (X_g)"].setdefault(n, []).append(scores["xg"])
                    records["gp-classifier (X~_c)"].setdefault(n, []).append(scores["xc"])
    text = table(records)
    print(f"{args.plant}, seeds {args.seeds}, exploration grid of the runs\n\n{text}")
    (args.out / "compare.md").write_text(text + "\n")
    (args.out / "compare.json").write_text(json.dumps(records, indent=1))


if __name__ == "__main__":
    main()
