"""``aiml summarize RUN1.h5 RUN2.h5 ...``: mean +- std over runs (seeds) of the final error and the curve.

Each run contributes its evaluation on ``targets`` at its last point (made by ``aiml evaluate``,
``aiml report`` or ``--eval-every``) and its learning curve; the summary is over runs, as the
thesis reports its results (five seeds, e.g. 1.50 +- 0.42 mm).
"""

from __future__ import annotations

import glob
from pathlib import Path
from typing import Any

import numpy as np

from aiml.errors import UsageError
from aiml.running.curve import read_curve

FINAL_FIELDS = ("mean_error", "median_error", "max_error", "mean_estimate", "bound_holds_fraction")


def expand(patterns: list[str]) -> list[Path]:
    """Paths from arguments that may be globs (quoted ``'runs/*.h5'``); sorted, duplicates removed."""
    paths: list[Path] = []
    for pattern in patterns:
        matches = sorted(glob.glob(pattern)) if any(ch in pattern for ch in "*?[") else [pattern]
        if not matches:
            raise UsageError(f"no run file matches {pattern!r}")
        paths += [Path(m) for m in matches]
    unique = list(dict.fromkeys(paths))
    for path in unique:
        if not path.is_file():
            raise UsageError(f"run file {str(path)!r} does not exist")
    return unique


def coverage(path: Path, levels: list[float], grid: int = 120) -> dict[str, float]:
    """Share of the true reachable set (on a ``grid x grid`` map) inside X_c for each certainty ``c``."""
    from aiml.analysis.report.maps import maps_at

    maps = maps_at(path, None, grid)
    if maps.true_set is None or not maps.true_set.any():
        raise UsageError(f"{str(path)!r}: the plant does not know its true reachable set; drop --coverage")
    return {f"{c:g}": float(maps.xc_at(c)[maps.true_set].mean()) for c in levels}


def _stored_target_set(store: Any, path: Path) -> str:
    """The target set a run was evaluated on: its ``run.eval_targets``, else the only one it has."""
    sets = sorted({n.split("@")[0] for n in store.evaluations() if "@" in n})
    wanted = store.config["run"].get("eval_targets")
    if wanted is not None and Path(str(wanted)).stem in sets:
        return Path(str(wanted)).stem
    if len(sets) == 1:
        return str(sets[0])
    if not sets:
        raise UsageError(f"{str(path)!r} has no evaluation yet: run `aiml evaluate {path}` first")
    raise UsageError(f"{str(path)!r} was evaluated on several target sets ({', '.join(sets)}); pass --targets")


def run_record(path: Path, targets: str | None, levels: list[float] | None = None) -> dict[str, Any]:
    """The final evaluation and the learning curve of one run file (and X_c's coverage of X at ``levels``).

    ``targets=None``: the run's own target set (see :func:`_stored_target_set`).
    """
    from aiml.store.runfile import RunFile

    with RunFile.open(path) as store:
        if targets is None:
            targets = _stored_target_set(store, path)
        names = [n for n in store.evaluations() if n.startswith(f"{targets}@") and n.split("@")[1].isdigit()]
        if not names:
            raise UsageError(
                f"{str(path)!r} has no evaluation on {targets!r}: run `aiml evaluate {path} --targets {targets}` first"
            )
        last = max(names, key=lambda n: int(n.split("@")[1]))
        summary = store.evaluation_summary(last)
        curve = read_curve(store, targets)
        seed = store.config["run"]["seed"]
        plant = store.config["plant"]["name"]
        explorer = store.config["explorer"]["name"]
    final = {k: float(summary[k]) for k in FINAL_FIELDS}
    for c, value in (coverage(path, levels) if levels else {}).items():
        final[f"coverage_of_true_set_c={c}"] = value
    return {
        "path": str(path),
        "targets": targets,
        "seed": seed,
        "plant": plant,
        "explorer": explorer,
        "n_points": summary["n_points"],
        "units": summary["units"],
        "final": final,
        "curve": curve,
    }


def read_records(
    paths: list[Path], targets: str | None = None, levels: list[float] | None = None
) -> list[dict[str, Any]]:
    """:func:`run_record` of each path; a run still being written is read from a consistent copy."""
    from aiml.store.snapshot import consistent_copy

    records = []
    for path in paths:
        with consistent_copy(path) as (readable, _):
            record = run_record(readable, targets, levels)
        records.append({**record, "path": str(path)})
    return records


def summarize(paths: list[Path], targets: str | None = None, levels: list[float] | None = None) -> dict[str, Any]:
    """Mean and std over runs of each final statistic, and of the curve at the n all runs share."""
    return aggregate(read_records(paths, targets, levels), targets)


def aggregate(records: list[dict[str, Any]], targets: str | None = None) -> dict[str, Any]:
    """The summary of :func:`summarize` from records of :func:`run_record` (runs of one plant and target set)."""
    plants = {r["plant"] for r in records}
    if len(plants) > 1:
        raise UsageError(f"the runs are of different plants {sorted(plants)}: summarise runs of one plant")
    sets = {r["targets"] for r in records}
    if len(sets) > 1:
        raise UsageError(f"the runs were evaluated on different target sets {sorted(sets)}: pass --targets")
    targets = sets.pop() if sets else targets
    units = {r["units"] for r in records}
    if len(units) > 1:
        raise UsageError(f"the runs have different outcome units {sorted(units)}: summarise like with like")
    final = {}
    for key in records[0]["final"] if records else ():
        values = np.array([r["final"][key] for r in records])
        final[key] = {"mean": float(values.mean()), "std": float(values.std()), "values": values.tolist()}
    common = sorted(set.intersection(*(set(r["curve"]["n"].tolist()) for r in records))) if records else []
    curve: dict[str, Any] = {"n": common}
    for key in ("mean_error", "mean_estimate", "bound_holds_fraction"):
        table = np.array([[r["curve"][key][list(r["curve"]["n"]).index(n)] for n in common] for r in records])
        table = table.reshape(len(records), len(common))
        curve[key] = {"mean": table.mean(0).tolist(), "std": table.std(0).tolist()}
    return {
        "targets": targets,
        "units": units.pop() if units else "",
        "n_runs": len(records),
        "runs": [{k: v for k, v in r.items() if k != "curve"} for r in records],
        "final": final,
        "curve": curve,
    }


def plot(summary: dict[str, Any], path: Path) -> Path:
    """Mean +- std over runs of the mean reaching error and estimate against n."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from aiml.types import error_scale

    scale, unit = error_scale(summary["units"])
    curve = summary["curve"]
    n = np.asarray(curve["n"])
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for key, label, style in (("mean_error", "mean reaching error", "o-"), ("mean_estimate", "mean estimate", "s--")):
        mean = np.asarray(curve[key]["mean"]) * scale
        std = np.asarray(curve[key]["std"]) * scale
        ax.plot(n, mean, style, label=f"{label} (mean over {summary['n_runs']} runs)")
        ax.fill_between(n, np.maximum(mean - std, 1e-6), mean + std, alpha=0.2)
    ax.set_yscale("log")
    ax.set_xlabel("data points n")
    ax.set_ylabel(f"{summary['targets']} error ({unit}), +- 1 std over runs")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
