"""Build sim-arm's true reachable set: dense sampling of equilibria over U + boundary refinement.

    python -m aiml_std.plants.sim_arm.reachable_set [--samples 9000] [--rounds 3] [--cell 0.004]

writes ``aiml_std/data/sim_arm_reachable.npz`` (a :class:`ReachableRaster`, a few kB) that the
plant loads for ``true_reachable``, ``distance_to_reachable`` and ``targets("grid137")``.

Sampling: a third of the commands uniform in ``[0, 1]^6``, a third on faces of the cube (each
input snapped to 0 or 1 with probability 0.35), because the extremes of the workspace come from
extreme commands, and a third weak, uniform in ``[0, WEAK_HIGH]^6``: Hatze's activation saturates
early (steady state 0.05 -> 0.91 between u = 0.05 and 0.3, docs/sim-arm.md), so commands uniform
in ``[0, 1]`` almost never have all muscles weak, and the hand positions only weak commands reach
(above and behind the shoulder, where the arm hangs nearly relaxed) were missing from the first
raster (2026-12-12): 1-3 % of the outcomes of 1200-point runs lay 1-2.8 cm outside it.
Refinement: commands whose outcomes landed in boundary cells of the current raster are
perturbed (normal, sigma 0.05, clipped) and applied again, ``--rounds`` times. Only settled
equilibria count. Every command starts from the rest state, so the file depends only on the
seed and the model parameters.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from aiml_std.plants.reachable_raster import ReachableRaster

#: The upper end of the weak commands' range: where Hatze's steady-state activation is already ~0.9.
WEAK_HIGH = 0.35


def sample_commands(rng: np.random.Generator, n: int, face_probability: float = 0.35) -> np.ndarray:
    """``n`` commands ``(n, 6)``: a third uniform, a third with inputs snapped to the cube's faces, a third weak."""
    u = rng.random((n, 6))
    third = n // 3
    faces = rng.random((n, 6)) < face_probability
    faces[:third] = False
    faces[2 * third :] = False
    u[faces] = rng.integers(0, 2, int(faces.sum())).astype(float)
    u[2 * third :] *= WEAK_HIGH
    return u


def _apply(plant: Any, commands: np.ndarray, progress: Any = None, task: Any = None) -> tuple[np.ndarray, np.ndarray]:
    xs, settled = [], []
    for start in range(0, len(commands), 256):
        outcomes = plant.apply_batch(commands[start : start + 256])
        xs.extend(np.asarray(o.x, dtype=float) for o in outcomes)
        settled.extend(bool(o.settled) for o in outcomes)
        if progress is not None:
            progress.advance(task, len(outcomes))
    return np.asarray(xs), np.asarray(settled)


def build(
    plant: Any, samples: int, rounds: int, cell: float, seed: int = 0, sigma: float = 0.05, progress: Any = None
) -> tuple[ReachableRaster, dict[str, Any]]:
    """The raster of the plant's equilibria, and statistics of how it was made."""
    rng = np.random.default_rng(seed)
    commands = sample_commands(rng, samples)
    task = progress.add_task("sampling", total=samples) if progress else None
    X, ok = _apply(plant, commands, progress, task)
    U, X_all, unsettled = commands[ok], X[ok], int((~ok).sum())
    raster = ReachableRaster.from_points(X_all, plant.bounding_box, cell)
    for r in range(rounds):
        idx, inside = raster._index(X_all)
        edge = np.zeros(len(X_all), bool)
        edge[inside] = raster.boundary_cells()[idx[inside, 0], idx[inside, 1]]
        parents = U[edge]
        if len(parents) == 0:
            break
        picks = parents[rng.integers(0, len(parents), samples // 2)]
        children = np.clip(picks + rng.normal(0, sigma, picks.shape), 0, 1)
        task = progress.add_task(f"refining {r + 1}/{rounds}", total=len(children)) if progress else None
        Xc, okc = _apply(plant, children, progress, task)
        U, X_all = np.concatenate([U, children[okc]]), np.concatenate([X_all, Xc[okc]])
        unsettled += int((~okc).sum())
        raster = ReachableRaster.from_points(X_all, plant.bounding_box, cell)
    stats = {
        "equilibria": len(X_all),
        "unsettled": unsettled,
        "cell_m": cell,
        "area_m2": raster.area(),
        "x_range": [float(X_all[:, 0].min()), float(X_all[:, 0].max())],
        "y_range": [float(X_all[:, 1].min()), float(X_all[:, 1].max())],
        "mean": X_all.mean(0).tolist(),
        "seed": seed,
        "rounds": rounds,
    }
    return raster, stats


def main() -> None:
    from rich.progress import Progress

    from aiml.protocols import PluginContext
    from aiml_std.plants.sim_arm.plant import DATA_FILE, SimArm

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--samples", type=int, default=9000)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--cell", type=float, default=0.004, help="raster cell size (m)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=None, help="default: the plugin's built-in data file")
    args = parser.parse_args()
    plant = SimArm(SimArm.Config(reachable_file=None), PluginContext(rng=np.random.default_rng(0)))
    start = time.time()
    try:
        with Progress() as progress:
            raster, stats = build(plant, args.samples, args.rounds, args.cell, args.seed, progress=progress)
    finally:
        plant.close()
    stats["seconds"] = time.time() - start
    out = args.out or DATA_FILE
    raster.save(out)
    out.with_suffix(".json").write_text(json.dumps(stats, indent=1))
    print(json.dumps(stats, indent=1))


if __name__ == "__main__":
    main()
