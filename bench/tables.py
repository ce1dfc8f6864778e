"""The thesis's tables 6.1, 6.2 and the 6.8 ablations from a tables sweep, with the thesis's numbers beside.

    python bench/tables.py sweeps/planar-tables [--at 600] [--out docs/results/planar-tables.json]
    python bench/tables.py sweeps/planar-tables docs/results/planar-tables.json --at 600 --out ...

Each source is a sweep folder or a JSON this script wrote before (its per-seed values at its ``at``):
a table built over several sessions or machines whose earlier run files are gone. Where two sources
have the same variant and seed, the later one on the command line wins.

Reads a sweep made from ``examples/planar-tables.toml`` or ``examples/sim-arm-tables.toml`` (an axis
``variant`` over the rows, one over ``seed``), and prints one markdown table: per variant the grid137
mean reaching error at ``--at`` points (default: the largest n every finished run of the sweep has
evaluated), mean +- std over the seeds that reached it, the share of targets the estimate bounds,
and the thesis's number (1200 points on its arm, 5 seeds). Then the orderings the thesis reports,
each marked as holding or not here. The JSON has every per-seed value.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from aiml.running.curve import read_curve
from aiml.running.sweep.plan import read_index
from aiml.store.runfile import RunFile

#: Thesis tables 6.1, 6.2 and section 6.8 (mean reaching error after 1200 points, mm, 5 seeds).
THESIS = {
    "proposed-trust-region": ("6.1", "1.50 ± 0.42"),
    "proposed-in-xc": ("6.1", "1.66 ± 0.47"),
    "random-box": ("6.1", "6.19 ± 2.63"),
    "random-box-no-integral": ("6.1", "10.72 ± 4.97"),
    "random-xc": ("6.1", "1.86 ± 0.54"),
    "random-xc-no-integral": ("6.1", "6.90 ± 4.87"),
    "oracle-fill-distance-true": ("6.2", "0.78 ± 0.07"),
    "oracle-fill-distance-true-no-integral": ("6.2", "1.70 ± 1.14"),
    "oracle-random-true": ("6.2", "1.28 ± 0.32"),
    "oracle-random-true-no-integral": ("6.2", "2.35 ± 0.96"),
    "no-bound-lr5e-4": ("6.8.1", "72 ± 60"),
    "no-bound-lr1e-3": ("6.8.1", "245 ± 145"),
    "c0.01": ("6.8.2", "no relevant difference to c = 0.02 after ~500 points"),
    "c0.05": ("6.8.2", "higher than c = 0.02"),
    "no-integral": ("6.8.2", "about 3x the proposed"),
}

#: Orderings the thesis reports: (better, worse) pairs of variants.
ORDERINGS = [
    ("proposed-trust-region", "random-box"),
    ("proposed-trust-region", "random-xc"),
    ("proposed-trust-region", "proposed-in-xc"),
    ("random-xc", "random-box"),
    ("random-box", "random-box-no-integral"),
    ("random-xc", "random-xc-no-integral"),
    ("oracle-fill-distance-true", "proposed-trust-region"),
    ("oracle-random-true", "proposed-trust-region"),
    ("oracle-fill-distance-true", "oracle-random-true"),
    ("oracle-fill-distance-true", "oracle-fill-distance-true-no-integral"),
    ("oracle-random-true", "oracle-random-true-no-integral"),
    ("proposed-trust-region", "no-bound-lr5e-4"),
    ("no-bound-lr5e-4", "no-bound-lr1e-3"),
    ("proposed-trust-region", "c0.05"),
    ("proposed-trust-region", "no-integral"),
]


def collect(sweep: Path) -> dict[str, dict[int, dict[int, tuple[float, float]]]]:
    """``variant -> seed -> n -> (mean error m, bound-holds fraction)`` of every run file present."""
    index = read_index(sweep)
    table: dict[str, dict[int, dict[int, tuple[float, float]]]] = {}
    for entry in index["runs"]:
        path = sweep / entry["file"]
        if not path.exists():
            continue
        with RunFile.open(path) as run:
            curve = read_curve(run, "grid137")
        values = {
            int(n): (float(e), float(b))
            for n, e, b in zip(curve["n"], curve["mean_error"], curve["bound_holds_fraction"], strict=True)
        }
        table.setdefault(entry["axes"]["variant"], {})[int(entry["axes"]["seed"])] = values
    return table


def collect_json(path: Path, at: int) -> dict[str, dict[int, dict[int, tuple[float, float]]]]:
    """The per-seed values of an earlier ``--out`` JSON, as :func:`collect` gives them (only at its ``at``)."""
    payload = json.loads(path.read_text())
    if int(payload["at"]) != at:
        raise SystemExit(f"{path}: its values are at n = {payload['at']}, not {at}; give --at {payload['at']}")
    return {
        row["variant"]: {int(seed): {at: (float(v[0]), float(v[1]))} for seed, v in row["per_seed"].items()}
        for row in payload["rows"]
    }


def collect_all(sources: list[Path], at: int | None) -> dict[str, dict[int, dict[int, tuple[float, float]]]]:
    """Every source merged, later ones winning per (variant, seed); a JSON source needs ``at``."""
    data: dict[str, dict[int, dict[int, tuple[float, float]]]] = {}
    for source in sources:
        if source.is_dir():
            part = collect(source)
        elif at is None:
            raise SystemExit(f"{source}: an earlier table's JSON needs --at (the n its values are at)")
        else:
            part = collect_json(source, at)
        for variant, seeds in part.items():
            data.setdefault(variant, {}).update(seeds)
    return data


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("sources", type=Path, nargs="+", help="sweep folders and/or earlier --out JSON files")
    parser.add_argument("--at", type=int, default=None, help="n to tabulate (default: the largest evaluated)")
    parser.add_argument("--out", type=Path, default=None, help="JSON with every per-seed value")
    args = parser.parse_args()
    data = collect_all(args.sources, args.at)
    if not data:
        raise SystemExit(f"no finished evaluations in {', '.join(map(str, args.sources))}")
    at = args.at or max(n for seeds in data.values() for curve in seeds.values() for n in curve)
    rows, means, lines = [], {}, []
    lines.append(
        f"| variant | thesis table | mean error at n = {at} (mm) | seeds | bound holds | thesis (1200 points, mm) |"
    )
    lines.append("|---|---|---|---|---|---|")
    for variant, (table_name, thesis) in THESIS.items():
        seeds = {s: c[at] for s, c in data.get(variant, {}).items() if at in c}
        if seeds:
            err = 1000 * np.array([v[0] for v in seeds.values()])
            held = 100 * np.array([v[1] for v in seeds.values()])
            means[variant] = float(err.mean())
            cell = f"{err.mean():.2f} ± {err.std():.2f}"
            bound = f"{held.min():.0f}-{held.max():.0f} %"
        else:
            cell, bound = "—", "—"
        lines.append(f"| {variant} | {table_name} | {cell} | {len(seeds)} | {bound} | {thesis} |")
        rows.append({"variant": variant, "table": table_name, "thesis": thesis, "per_seed": seeds})
    lines.append("\nOrderings of the thesis (mean over seeds):")
    orderings = []
    for better, worse in ORDERINGS:
        if better in means and worse in means:
            holds = means[better] < means[worse]
            orderings.append({"better": better, "worse": worse, "holds": holds})
            mark = "holds" if holds else "does NOT hold"
            lines.append(f"- {better} < {worse}: {means[better]:.2f} vs {means[worse]:.2f} mm, {mark}")
    if args.out:  # written before anything is printed: a closed pipe (``| head``) must not lose it
        args.out.parent.mkdir(parents=True, exist_ok=True)
        payload = {"sweep": ", ".join(map(str, args.sources)), "at": at, "rows": rows, "orderings": orderings}
        args.out.write_text(json.dumps(payload, indent=1, default=str) + "\n")
        lines.append(f"wrote {args.out}")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
