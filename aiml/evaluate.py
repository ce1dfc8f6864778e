"""Reaching evaluation: target sets, the true reaching error, and whether the bound held.

For targets ``x_k`` the learned inverse gives ``u_k = pi(x_k)``; the plant reaches
``phi_hat(u_k)``; the reaching error is ``||phi_hat(u_k) - x_k||`` and the estimate is
``eps_beta(x_k)`` (5.71), which should bound it (Thm 5.19; thesis: 96.5 % of reaches).
Evaluation outcomes are never added to the learner's data.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from aiml.errors import UsageError
from aiml.estimate import error_estimate
from aiml.protocols import HasTargets


def load_targets(spec: str, plant: Any, d: int) -> tuple[str, np.ndarray]:
    """Targets ``(K, d)`` from a plant's named set (``grid137``) or a ``.npy``/``.csv``/``.txt`` file."""
    names = tuple(getattr(plant, "target_names", ())) if isinstance(plant, HasTargets) else ()
    if spec in names:
        return spec, np.asarray(plant.targets(spec), dtype=np.float64)
    path = Path(spec)
    if not path.is_file():
        allowed = ", ".join(names) or "(the plant names none)"
        raise UsageError(f"--targets {spec!r} is neither a target set of this plant ({allowed}) nor a file")
    try:
        if path.suffix == ".npy":
            data = np.load(path)
        else:
            data = np.loadtxt(path, delimiter="," if path.suffix == ".csv" else None, ndmin=2)
    except (ValueError, OSError) as exc:
        raise UsageError(f"--targets {spec!r}: cannot read numbers from the file: {exc}") from exc
    data = np.asarray(data, dtype=np.float64)
    if data.ndim != 2 or data.shape[1] != d or data.shape[0] == 0:
        raise UsageError(
            f"--targets {spec!r}: expected an array of shape (K, {d}) (one target per row), got {data.shape}"
        )
    if not np.all(np.isfinite(data)):
        raise UsageError(f"--targets {spec!r}: contains NaN or infinite values")
    return path.stem, data


def reach(
    plant: Any, inverse: Any, forward: Any, targets: np.ndarray, beta: np.ndarray, device: str = "cpu"
) -> dict[str, np.ndarray]:
    """Apply ``pi(targets)`` to the plant; per-target arrays of the evaluation."""
    est = error_estimate(targets, inverse, forward, beta, device)
    outcomes = plant.apply_batch(est.u)
    reached = np.stack([np.asarray(o.x, dtype=np.float64) for o in outcomes])
    error = np.linalg.norm(reached - targets, axis=1)
    return {
        "targets": targets,
        "u": est.u,
        "reached": reached,
        "error": error,
        "estimate": est.eps,
        "bound_holds": error <= est.eps,
        "settled": np.array([bool(o.settled) for o in outcomes]),
    }


def summarise(result: dict[str, np.ndarray]) -> dict[str, Any]:
    """The statistics ``aiml evaluate --json`` prints (plant units)."""
    error, estimate = result["error"], result["estimate"]
    return {
        "n_targets": len(error),
        "mean_error": float(np.mean(error)),
        "std_error": float(np.std(error)),
        "median_error": float(np.median(error)),
        "max_error": float(np.max(error)),
        "mean_estimate": float(np.mean(estimate)),
        "std_estimate": float(np.std(estimate)),
        "bound_holds_fraction": float(np.mean(result["bound_holds"])),
        "settled_fraction": float(np.mean(result["settled"])),
    }
