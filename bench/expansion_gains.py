"""Do the expansion steps make the gain they were chosen for? (issue 8: the trust region in U)

For each run file, per window of rows: the number of expansion (command) steps, the share whose outcome
settled at least ``--novel`` from every earlier data outcome, and the medians of the gain each step made
(its outcome's distance from the earlier data outcomes; 0 if it did not settle) and of the gain it was
chosen for (the distance of its predicted outcome, stored as the row's target, from the same outcomes).
The explorer ranks candidates by the predicted gain, so a made gain far below it says the winner won by
the forward model's extrapolation error (docs/results.md, 2026-12-21, late). Read-only.

Usage: ``python bench/expansion_gains.py RUN.h5 [RUN.h5 ...] [--windows 0,150,300,450,600,900,1200]
[--novel 0.02] [--json OUT]``.
"""

from __future__ import annotations

import argparse
import json
from itertools import pairwise
from pathlib import Path
from typing import Any

import numpy as np

EXPANSION_PHASE = 3  # /samples/phase of a command proposal (docs/file-format.md)


def window_gains(
    x: np.ndarray, target: np.ndarray, phase: np.ndarray, in_data: np.ndarray, lo: int, hi: int, novel: float
) -> dict[str, Any]:
    """The expansion steps among rows ``lo..hi-1``: count, novel share, median made and predicted gain (mm)."""
    rows = [i for i in np.flatnonzero(phase == EXPANSION_PHASE) if lo <= i < hi]
    made, predicted = [], []
    for i in rows:
        earlier = x[:i][in_data[:i]]
        if not len(earlier):
            continue
        made.append(float(np.min(np.linalg.norm(earlier - x[i], axis=1))) if in_data[i] else 0.0)
        predicted.append(float(np.min(np.linalg.norm(earlier - target[i], axis=1))))
    if not made:
        return {"rows": [lo, hi], "steps": 0}
    made_arr = np.asarray(made)
    return {
        "rows": [lo, hi],
        "steps": len(made),
        "novel": round(float(np.mean(made_arr >= novel)), 3),
        "made_gain_median_mm": round(1000 * float(np.median(made_arr)), 1),
        "predicted_gain_median_mm": round(1000 * float(np.median(predicted)), 1),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+")
    parser.add_argument("--windows", default="0,150,300,450,600,900,1200", help="row boundaries of the windows")
    parser.add_argument("--novel", type=float, default=0.02, help="distance (m) that makes an outcome novel")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()

    import h5py

    bounds = [int(v) for v in args.windows.split(",")]
    result = {}
    for path in args.runs:
        with h5py.File(path, "r") as run:
            samples = run["samples"]
            n = int(samples.attrs.get("committed", len(samples["x"])))
            x, target = samples["x"][:n], samples["target"][:n]
            phase, in_data = samples["phase"][:n], samples["in_data"][:n].astype(bool)
        windows = [window_gains(x, target, phase, in_data, lo, hi, args.novel) for lo, hi in pairwise(bounds) if lo < n]
        result[path.name] = windows
        print(path.name, json.dumps(windows))
    if args.json:
        args.json.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
