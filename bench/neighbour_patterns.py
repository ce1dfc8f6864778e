"""How often do neighbouring data outcomes come from different command patterns? (issue 8, stuck seeds)

For each data outcome of a run at ``--at`` points (default 300), the nearest other data outcome; for
the pairs closer than 3 cm, the distance of their commands in the forward model's kernel coordinates
(length-scale units, after warping). Usage: ``python bench/neighbour_patterns.py RUN.h5 [RUN.h5 ...]``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

NEAR_M = 0.03


def neighbour_patterns(path: Path, at: int) -> dict[str, float]:
    from aiml.running.session import reopen

    session = reopen(path, writable=False, at=at)
    try:
        learner, forward = session.learner, session.plugins.forward
        x, u = np.asarray(learner.data_x), np.asarray(learner.data_u)
        z = forward.kernel_coordinates(u)[0]
        distance, index = cKDTree(x).query(x, k=2)
        near = distance[:, 1] < NEAR_M
        dz = np.linalg.norm(z - z[index[:, 1]], axis=1)[near]
        return {
            "near_pairs": int(near.sum()),
            "data_points": len(x),
            "median_command_distance_lengthscales": float(np.median(dz)),
            "share_beyond_one_lengthscale": float((dz > 1).mean()),
        }
    finally:
        session.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+")
    parser.add_argument("--at", type=int, default=300)
    args = parser.parse_args()
    for path in args.runs:
        row = neighbour_patterns(path, args.at)
        print(f"{path.name}: " + "  ".join(f"{k}={v:.3g}" for k, v in row.items()))


if __name__ == "__main__":
    main()
