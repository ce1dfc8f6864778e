"""What a run's rows were: unsettled rows per kind of step, rows in a region, rows at full reach (issue 8).

Per run file: the rows, how many did not settle (and so stayed out of the data) among the bootstrap
(phase 1), the (5.83) target steps (phase 2) and the command steps (phase 3); with ``--region
X1MAX,YMAX`` the settled rows with ``x_1 < X1MAX`` and ``y < YMAX`` (on sim-arm ``0.3,0.1``: the hand
behind and below the shoulder, the part of the workspace the failing runs never learn); with
``--reach R`` the share of settled outcomes farther than ``R`` from the origin (sim-arm: 0.67 m, the
elbow at its extension limit). Read-only; ``--at N`` counts the first N rows only.

Usage: ``python bench/row_kinds.py RUN.h5 [RUN.h5 ...] [--region 0.3,0.1] [--reach 0.67] [--at 300] [--json OUT]``
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from aiml.store.runfile import RunFile

KINDS = {1: "bootstrap", 2: "target", 3: "command"}


def row_kinds(path: Path, region: tuple[float, float] | None, reach: float | None, at: int | None) -> dict[str, Any]:
    """The counts of the module docstring for one run file."""
    with RunFile.open(path) as run:
        rows = run.samples()
    n = len(rows["u"]) if at is None else min(at, len(rows["u"]))
    phase, settled, x = rows["phase"][:n], rows["settled"][:n].astype(bool), rows["x"][:n]
    out: dict[str, Any] = {"run": str(path), "rows": int(n), "unsettled": int((~settled).sum())}
    for code, kind in KINDS.items():
        out[f"{kind}_steps"] = int((phase == code).sum())
        out[f"{kind}_unsettled"] = int(((phase == code) & ~settled).sum())
    if region is not None:
        inside = (x[:, 0] < region[0]) & (x[:, 1] < region[1]) & settled
        out["rows_in_region"] = int(inside.sum())
    if reach is not None:
        far = np.linalg.norm(x[settled], axis=1) > reach
        out["share_beyond_reach"] = float(far.mean()) if far.size else float("nan")
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--region", help="X1MAX,YMAX: count settled rows with x_1 < X1MAX and y < YMAX")
    parser.add_argument("--reach", type=float, help="share of settled outcomes farther than this from the origin")
    parser.add_argument("--at", type=int, help="count the first AT rows only")
    parser.add_argument("--json", type=Path, help="write the counts here")
    args = parser.parse_args()
    region = tuple(float(v) for v in args.region.split(",")) if args.region else None
    if region is not None and len(region) != 2:
        parser.error("--region takes two numbers, X1MAX,YMAX")
    table = [row_kinds(p, region, args.reach, args.at) for p in args.runs]  # type: ignore[arg-type]
    for entry in table:
        parts = [f"{Path(entry['run']).name}: {entry['rows']} rows, {entry['unsettled']} unsettled"]
        parts.append(", ".join(f"{entry[k + '_unsettled']}/{entry[k + '_steps']} {k}" for k in KINDS.values()))
        if "rows_in_region" in entry:
            parts.append(f"{entry['rows_in_region']} in the region")
        if "share_beyond_reach" in entry:
            parts.append(f"{100 * entry['share_beyond_reach']:.0f} % beyond reach")
        print("; ".join(parts))
    if args.json:
        args.json.write_text(json.dumps(table, indent=1) + "\n")


if __name__ == "__main__":
    main()
