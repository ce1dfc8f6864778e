"""Which exploration steps still add new configurations? (issue 8: the runs that stay small)

For each run file: per window of rows, the share of (5.83) target steps and of expansion (command)
steps whose outcome settled at least ``max(d_T, c)`` from every earlier data outcome (the success
measure of the ``expansion`` explorer), and with ``--reach R`` the share of settled outcomes farther
than ``R`` from the origin (on sim-arm, R = 0.67 m: the hand within 2.5 cm of full reach, the elbow
at its 5 degree limit). ``proven_gain_median``: the median over a window's (5.83) steps of the gain in
fill distance the step's own bound promised, (5.53) ``dist(x*, earlier outcomes) - eps(x*)`` (the
stored estimate of the target), in metres: near 0 the explorer has no target it can surely reach
away from the data (it stalls). ``--plot OUT.png --at N`` draws each run's data outcomes and X_c at N points.

Usage: ``python bench/step_success.py RUN.h5 [RUN.h5 ...] [--reach 0.67] [--json OUT] [--plot OUT --at 300]``
(read-only).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

WINDOWS = ((22, 60), (60, 100), (100, 150), (150, 200), (200, 300), (300, 400), (400, 600), (600, 1200))


def distance_to_earlier(points: np.ndarray, x: np.ndarray, settled: np.ndarray) -> np.ndarray:
    """Distance of row ``i`` of ``points`` from the settled outcomes of rows ``< i`` (NaN where there are
    none or the point is not finite)."""
    out = np.full(len(points), np.nan)
    for i in range(1, len(points)):
        earlier = x[:i][settled[:i]]
        if len(earlier) and np.all(np.isfinite(points[i])):
            out[i] = float(np.min(np.linalg.norm(earlier - points[i], axis=1)))
    return out


def novelty(x: np.ndarray, settled: np.ndarray) -> np.ndarray:
    """Distance of each settled outcome from every earlier settled one (0 for unsettled rows and row 0)."""
    return np.where(settled, np.nan_to_num(distance_to_earlier(x, x, settled), nan=0.0), 0.0)


def proven_gain(targets: np.ndarray, x: np.ndarray, settled: np.ndarray, estimate: np.ndarray) -> np.ndarray:
    """(5.53) at each row's target: its distance from the earlier settled outcomes minus its stored estimate
    (NaN beyond the metrics rows: a run being written may have fewer)."""
    n = min(len(x), len(estimate))
    out = np.full(len(x), np.nan)
    out[:n] = distance_to_earlier(targets[:n], x[:n], settled[:n]) - estimate[:n]
    return out


def step_success(path: Path, reach: float | None) -> dict:
    from aiml.store.runfile import RunFile
    from aiml.store.schema import Phase

    with RunFile.open(path) as run:
        rows, method, metrics = run.samples(), run.config["method"], run.metrics()
    threshold = max(float(method.get("target_separation", 0.02)), float(method.get("c", 0.02)))
    x, settled, phase = rows["x"], rows["settled"].astype(bool), rows["phase"]
    ok = novelty(x, settled) >= threshold
    proven = proven_gain(rows["target"], x, settled, metrics["target_estimate"][: len(x)])
    windows = []
    for lo, hi in WINDOWS:
        if lo >= len(x):
            break
        part = slice(lo, hi)
        target, command = phase[part] == Phase.EXPLORE, phase[part] == Phase.COMMAND
        row = {
            "rows": [lo, min(hi, len(x))],
            "target_steps": int(target.sum()),
            "target_success": round(float(ok[part][target].mean()), 3) if target.any() else None,
            "proven_gain_median": round(float(np.nanmedian(proven[part][target])), 4) if target.any() else None,
            "expansion_steps": int(command.sum()),
            "expansion_success": round(float(ok[part][command].mean()), 3) if command.any() else None,
        }
        if reach is not None:
            kept = settled[part]
            row["beyond_reach"] = round(float((np.linalg.norm(x[part][kept], axis=1) > reach).mean()), 3)
        windows.append(row)
    first = slice(1, 22)  # the bootstrap
    result: dict = {"windows": windows}
    if reach is not None:
        result["bootstrap_beyond_reach"] = round(
            float((np.linalg.norm(x[first][settled[first]], axis=1) > reach).mean()), 3
        )
    return result


def plot(paths: list[Path], at: int, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from aiml.method.estimate import error_estimate
    from aiml.running.session import reopen
    from aiml.store.runfile import RunFile
    from aiml.store.schema import Phase

    fig, axes = plt.subplots(1, len(paths), figsize=(4.6 * len(paths), 4.6), squeeze=False)
    for ax, path in zip(axes[0], paths, strict=True):
        session = reopen(path, writable=False, at=at)
        try:
            learner = session.learner
            est = error_estimate(
                learner.integral_grid, session.plugins.inverse, session.plugins.forward, learner.bound, learner.device
            )
            c, grid = float(learner.method.c), learner.integral_grid
            box = session.plugins.problem.bounding_box
        finally:
            session.close()
        with RunFile.open(path) as run:
            rows = run.samples()
        x, settled, phase = rows["x"][:at], rows["settled"][:at].astype(bool), rows["phase"][:at]
        ax.scatter(*grid[est.eps < c].T, s=34, c="#b8e6b8", marker="s", label="X_c")
        ax.scatter(*x[settled].T, s=6, c=np.flatnonzero(settled), cmap="viridis", label="outcomes (colour: row)")
        command = settled & (phase == Phase.COMMAND)
        ax.scatter(*x[command].T, s=22, facecolors="none", edgecolors="red", lw=0.7, label="expansion steps")
        ax.set_title(f"{path.stem}, n = {at}: X_c {int((est.eps < c).sum())} grid points", fontsize=9)
        ax.set_xlim(box.low_array[0], box.high_array[0])
        ax.set_ylim(box.low_array[1], box.high_array[1])
        ax.set_aspect("equal")
        ax.set_xlabel("hand x (m)")
    axes[0][0].set_ylabel("hand y (m)")
    axes[0][0].legend(fontsize=7, loc="upper left")
    fig.savefig(out, dpi=90, bbox_inches="tight")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+")
    parser.add_argument("--reach", type=float, default=None, help="also the share of outcomes beyond this radius")
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--plot", type=Path, default=None)
    parser.add_argument("--at", type=int, default=300, help="rows for --plot")
    args = parser.parse_args()
    out = {}
    for path in args.runs:
        out[path.name] = step_success(path, args.reach)
        print(path.name, json.dumps(out[path.name]))
    if args.json is not None:
        args.json.write_text(json.dumps(out, indent=1))
    if args.plot is not None:
        plot(args.runs, args.at, args.plot)


if __name__ == "__main__":
    main()
