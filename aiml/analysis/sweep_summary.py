"""``aiml summarize SWEEPDIR``: mean +- std over runs for every value of every axis of a sweep.

A sweep folder's ``index.json`` (:mod:`aiml.running.sweep.plan`) names each run's file and axis
values. For each axis and each of its values, the runs with that value (whatever the other axes
are) are summarised as :func:`aiml.analysis.summary.aggregate` summarises seeds: the final
evaluation and the learning curve at every n those runs were all evaluated at. Runs without a
file or an evaluation yet are listed as missing, not summarised.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from aiml.analysis.summary import aggregate, read_records
from aiml.errors import UsageError


def is_sweep_folder(path: Path) -> bool:
    return path.is_dir() and (path / "index.json").is_file()


def label(value: Any) -> str:
    """An axis value as the table and the JSON keys show it (``true``, ``0.01``, ``expansion``)."""
    return value if isinstance(value, str) else json.dumps(value, sort_keys=True)


def _readable(root: Path, runs: list[dict[str, Any]], targets: str | None, levels: list[float] | None) -> Any:
    """The records of runs that have a file and an evaluation, and the names of the others with why."""
    records, missing = {}, {}
    for run in runs:
        path = root / run["file"]
        if not path.is_file():
            missing[run["name"]] = "no run file yet"
            continue
        try:
            (record,) = read_records([path], targets, levels)
        except UsageError as exc:
            missing[run["name"]] = str(exc)
            continue
        records[run["name"]] = record
    return records, missing


def summarize_sweep(root: Path, targets: str | None = None, levels: list[float] | None = None) -> dict[str, Any]:
    """Per axis, per value: the :func:`~aiml.analysis.summary.aggregate` summary of the runs with that value."""
    from aiml.running.sweep.plan import read_index

    index = read_index(root)
    runs = index["runs"]
    records, missing = _readable(root, runs, targets, levels)
    if not records:
        raise UsageError(f"sweep {str(root)!r}: no run is finished and evaluated yet ({len(runs)} planned)")
    overall = aggregate(list(records.values()), targets)
    axes: dict[str, list[dict[str, Any]]] = {}
    for axis, values in index["axes"].items():
        rows = []
        for value in values:
            names = [r["name"] for r in runs if r["axes"].get(axis) == value and r["name"] in records]
            if not names:
                rows.append({"value": value, "label": label(value), "n_runs": 0, "runs": []})
                continue
            summary = aggregate([records[n] for n in names], overall["targets"])
            rows.append(
                {
                    "value": value,
                    "label": label(value),
                    "n_runs": len(names),
                    "runs": names,
                    "final": summary["final"],
                    "curve": summary["curve"],
                }
            )
        axes[axis] = rows
    return {
        "sweep": index["name"],
        "folder": str(root),
        "targets": overall["targets"],
        "units": overall["units"],
        "n_runs": len(records),
        "n_planned": len(runs),
        "missing": missing,
        "axes": axes,
        "fields": index.get("fields", {}),
        "runs": [
            {"name": name, "axes": next(r["axes"] for r in runs if r["name"] == name), **_final(records[name])}
            for name in records
        ],
    }


def _final(record: dict[str, Any]) -> dict[str, Any]:
    return {"path": record["path"], "n_points": record["n_points"], "final": record["final"]}


def shown_n(ns: list[int], most: int = 8) -> list[int]:
    """At most ``most`` of the evaluated n for a table (evenly spread, the last one always)."""
    if len(ns) <= most:
        return list(ns)
    picks = np.unique(np.linspace(0, len(ns) - 1, most).round().astype(int))
    return [ns[i] for i in picks]


def plot_sweep(summary: dict[str, Any], path: Path) -> Path:
    """One panel per axis: the mean reaching error against n for each value, +- 1 std over its runs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from aiml.types import error_scale

    scale, unit = error_scale(summary["units"])
    axes = summary["axes"]
    fig, panels = plt.subplots(1, len(axes), figsize=(5.2 * len(axes), 4.0), squeeze=False)
    for panel, (axis, rows) in zip(panels[0], axes.items(), strict=True):
        for row in rows:
            if not row["n_runs"] or not row["curve"]["n"]:
                continue
            n = np.asarray(row["curve"]["n"])
            mean = np.asarray(row["curve"]["mean_error"]["mean"]) * scale
            std = np.asarray(row["curve"]["mean_error"]["std"]) * scale
            panel.plot(n, mean, "o-", label=f"{row['label']} ({row['n_runs']} runs)")
            panel.fill_between(n, np.maximum(mean - std, 1e-6), mean + std, alpha=0.2)
        panel.set_yscale("log")
        panel.set_title(axis)
        panel.set_xlabel("data points n")
        panel.set_ylabel(f"{summary['targets']} mean error ({unit})")
        panel.grid(True, which="both", alpha=0.3)
        panel.legend(fontsize=8)
    fig.suptitle(f"sweep {summary['sweep']}: mean +- std over runs per axis value", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
