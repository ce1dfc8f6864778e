"""What the controller's refinement (``method.control_steps``, ``method.control_branches``) does to a run's results.

A run's data do not depend on how it controls afterwards (exploration applies ``pi``), so the
controllers can be compared on the same checkpoints: for each ``RUN.h5@N`` and each variant
``STEPS:BRANCHES`` the run is reopened at checkpoint ``N`` with those settings, evaluated on the
target set (``pi``'s commands refined, applied to the plant, not stored) and, where the plant knows
its true reachable set, ``X~_c``'s coverage of it on a 120 x 120 map (as ``aiml summarize
--coverage``). ``0:0`` is the thesis's ``pi`` alone.

Usage: ``python bench/control_refinement.py RUN.h5@600 ... --variants 0:0 3:0 3:4 --out results.json``.
Writes the JSON before printing a table.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np


def measure(path: Path, at: int, steps: int, branches: int, targets: str | None, grid: int) -> dict[str, Any]:
    """The evaluation summary and the coverage of ``path`` at checkpoint ``at`` with the given controller."""
    from aiml.analysis.evaluate import load_targets
    from aiml.analysis.report.maps import state_maps
    from aiml.running.curve import evaluate_session
    from aiml.running.session import reopen

    session = reopen(path, writable=False, at=at)
    try:
        learner = session.learner
        learner.method = learner.method.model_copy(update={"control_steps": steps, "control_branches": branches})
        spec = targets if targets is not None else session.resolved.config.run.eval_targets
        name, target_array = load_targets(spec, session.plugins.plant, session.plugins.problem.d)
        _, attrs = evaluate_session(session, name, target_array, during_run=False)
        summary = attrs["summary"]
        record: dict[str, Any] = {
            "run": str(path),
            "n": learner.n_rows,
            "steps": steps,
            "branches": branches,
            "targets": name,
            **{k: float(summary[k]) for k in ("mean_error", "median_error", "max_error", "bound_holds_fraction")},
        }
        maps = state_maps(session, grid) if grid > 0 else None
        if maps is not None and maps.true_set is not None and maps.true_set.any():
            inside = maps.eps < maps.c
            record["coverage"] = float(inside[maps.true_set].mean())
            record["outside_true_set_in_xc"] = float(inside[~maps.true_set].mean())
        return record
    finally:
        session.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", help="RUN.h5@N: a run file and one of its checkpoints")
    parser.add_argument("--variants", nargs="+", default=["0:0", "3:0", "3:4"], help="STEPS:BRANCHES")
    parser.add_argument("--targets", default=None, help="target set (default: the run's run.eval_targets)")
    parser.add_argument("--grid", type=int, default=120, help="coverage map points per axis (0: no coverage)")
    parser.add_argument("--out", type=Path, required=True, help="JSON file (appended to when it exists)")
    args = parser.parse_args()
    import torch

    torch.set_num_threads(1)
    records: list[dict[str, Any]] = json.loads(args.out.read_text()) if args.out.exists() else []
    for spec in args.runs:
        path, at = spec.rsplit("@", 1)
        for variant in args.variants:
            steps, branches = (int(v) for v in variant.split(":"))
            records.append(measure(Path(path), int(at), steps, branches, args.targets, args.grid))
            args.out.write_text(json.dumps(records, indent=1))
            r = records[-1]
            print(
                f"{Path(path).name}@{r['n']} {variant}: mean {1e3 * r['mean_error']:.2f} mm, median "
                f"{1e3 * r['median_error']:.2f}, max {1e3 * r['max_error']:.1f}, bound holds "
                f"{100 * r['bound_holds_fraction']:.1f} %, coverage {100 * r.get('coverage', np.nan):.1f} %",
                flush=True,
            )


if __name__ == "__main__":
    main()
