"""Does a run's outcome depend on where each experiment started? (issue 8: the attractor assumption 3.10)

The method assumes that a held command leads to one configuration whatever the start state
(thesis 3.5, (3.10)). A plant that starts each experiment where the last ended (sim-arm's
``start = "previous"``) can break this where the arm has two stable equilibria for one command.
This script re-applies every command of a run's data on a fresh copy of the run's plant with
``start = "rest"`` (each from the same rest state) and reports how far the outcomes lie from
the stored ones.

Usage: ``python bench/start_dependence.py RUN.h5 [RUN.h5 ...] [--json OUT]``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def start_dependence(path: Path) -> dict[str, object]:
    from aiml.protocols import PluginContext
    from aiml.running import registry
    from aiml.running.assemble import resolve
    from aiml.store.runfile import RunFile

    with RunFile.open(path, writable=False) as run:
        config = run.config
        samples = run.samples()
    in_data = np.asarray(samples["in_data"], dtype=bool)
    commands, outcomes = samples["u"][in_data], samples["x"][in_data]
    resolved = resolve(config, apply_plant_defaults=False)  # as the run was made (fields added since: older_runs)
    plant_cls = registry.load("plant", resolved.config.plant["name"])
    plant_config = resolved.plugin_configs["plant"].model_copy(update={"start": "rest", "workers": 1})
    plant = plant_cls(plant_config, PluginContext(rng=np.random.default_rng(0)))
    try:
        fresh = plant.apply_batch(commands)
    finally:
        getattr(plant, "close", lambda: None)()
    settled = np.array([o.settled for o in fresh])
    moved = np.linalg.norm(np.stack([o.x for o in fresh]) - outcomes, axis=1)[settled]
    return {
        "run": str(path),
        "data_points": len(commands),
        "settled_from_rest": float(settled.mean()),
        "median_difference": float(np.median(moved)),
        "share_over_0.1mm": float(np.mean(moved > 1e-4)),
        "share_over_1mm": float(np.mean(moved > 1e-3)),
        "share_over_10mm": float(np.mean(moved > 1e-2)),
        "largest_difference": float(moved.max()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    results = [start_dependence(path) for path in args.runs]
    for r in results:
        print(json.dumps(r))
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
