"""Reaching evaluation: target sets, the true reaching error, and whether the bound held.

For targets ``x_k`` the learned inverse gives ``u_k = pi(x_k)``; the plant reaches
``phi_hat(u_k)``; the reaching error is ``||phi_hat(u_k) - x_k||`` and the estimate is
``eps_beta(x_k)`` (5.71), which should bound it (Thm 5.19; thesis: 96.5 % of reaches).
Evaluation outcomes are never added to the learner's data.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np

from aiml.errors import UsageError
from aiml.method.estimate import error_estimate
from aiml.protocols import HasTargets

#: Largest target set one evaluation takes (each target is one experiment on the plant).
MAX_TARGETS = 100_000


def load_targets(spec: str | None, plant: Any, d: int) -> tuple[str, np.ndarray]:
    """Targets ``(K, d)`` from a plant's named set (``grid137``) or a ``.npy``/``.csv``/``.txt`` file.

    ``spec=None`` means the plant's first named set (:class:`HasTargets`); a plant without named
    sets needs a file.
    """
    names = tuple(plant.target_names) if isinstance(plant, HasTargets) else ()
    if spec is None:
        if not names:
            raise UsageError("--targets: this plant names no target sets; give a (K, d) .npy or .csv file")
        spec = names[0]
    if spec in names:
        return spec, np.asarray(plant.targets(spec), dtype=np.float64)
    path = Path(spec)
    if not path.is_file():
        allowed = ", ".join(names) or "(the plant names none)"
        raise UsageError(f"--targets {spec!r} is neither a target set of this plant ({allowed}) nor a file")
    try:
        with warnings.catch_warnings():  # an empty file: numpy warns, then we say it plainly
            warnings.simplefilter("ignore")
            if path.suffix == ".npy":
                data = np.load(path, allow_pickle=False)
            else:
                data = np.loadtxt(path, delimiter="," if path.suffix == ".csv" else None, ndmin=2)
    except (ValueError, OSError, EOFError) as exc:
        raise UsageError(f"--targets {spec!r}: cannot read numbers from the file: {exc}") from exc
    data = np.asarray(data)
    if data.size == 0:
        raise UsageError(f"--targets {spec!r}: the file holds no targets (give one target per row)")
    if data.dtype.kind not in "iuf":  # bool, complex, strings, objects are not positions
        raise UsageError(f"--targets {spec!r}: expected real numbers, got an array of dtype {data.dtype}")
    data = data.astype(np.float64)
    if data.ndim != 2 or data.shape[1] != d or data.shape[0] == 0:
        raise UsageError(
            f"--targets {spec!r}: expected an array of shape (K, {d}) (one target per row), got {data.shape}"
        )
    if len(data) > MAX_TARGETS:
        raise UsageError(
            f"--targets {spec!r}: {len(data)} targets, more than the {MAX_TARGETS} one evaluation takes; split the file"
        )
    if not np.all(np.isfinite(data)):
        raise UsageError(f"--targets {spec!r}: contains NaN or infinite values")
    return path.stem, data


def reach(
    plant: Any,
    inverse: Any,
    forward: Any,
    targets: np.ndarray,
    beta: np.ndarray,
    device: str = "cpu",
    parameters: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """Apply ``pi(targets)`` to the plant; per-target arrays of the evaluation.

    ``parameters``: task parameters ``p`` ``(k,)`` of an inverse with task parameters (thesis 5.6):
    the commands are ``pi(x_k, p)``, and the result holds ``parameters`` ``(K, k)``.
    """
    rows = targets
    if parameters is not None:
        p = np.tile(np.asarray(parameters, dtype=np.float64).reshape(1, -1), (len(targets), 1))
        rows = np.concatenate([targets, p], axis=1)
    est = error_estimate(rows, inverse, forward, beta, device)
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
        **({} if parameters is None else {"parameters": rows[:, targets.shape[1] :]}),
    }


def task_parameters(inverse: Any, value: float | None) -> np.ndarray | None:
    """The ``p`` ``(k,)`` an evaluation uses: ``value`` in every parameter dimension (default: the box's low corner).

    ``None`` for a plain inverse; a ``value`` given to one, or outside the parameter box, is a :class:`UsageError`.
    """
    from aiml.protocols import HasTaskParameters

    if not isinstance(inverse, HasTaskParameters):
        if value is not None:
            raise UsageError(
                f"--cocontraction: the run's inverse model ({type(inverse).__name__}) has no task parameter; "
                "use an inverse with one (e.g. mlp-cocontraction)"
            )
        return None
    box = inverse.parameter_box
    if value is None:
        return box.low_array.copy()
    p = np.full(box.dim, float(value))
    if not bool(box.contains(p)[0]):
        raise UsageError(f"--cocontraction {value}: outside the inverse's parameter range [{box.low}, {box.high}]")
    return p


def summarise(result: dict[str, np.ndarray], certainty: float | None = None) -> dict[str, Any]:
    """The statistics ``aiml evaluate --json`` prints (plant units).

    With the method's ``certainty`` c the targets are also split at the estimate: inside X~_c
    (estimate < c, where (5.80) promises the error) and outside it, with each side's count and mean
    error. The grid's mean error is mostly the few targets outside X~_c once X~_c covers most of X
    (docs/results.md, 2026-12-21): the split says which side a mean comes from. The mean estimate
    is kept (thesis figure 6.16 plots it), the median beside it, because one target far outside
    X~_c can carry an estimate of metres.
    """
    error, estimate = result["error"], result["estimate"]
    extra: dict[str, Any] = {}
    if "parameters" in result:
        extra["parameters"] = [float(v) for v in result["parameters"][0]]
    if certainty is not None:
        inside = estimate < certainty
        extra |= {
            "certainty": float(certainty),
            "inside_xc_targets": int(inside.sum()),
            "inside_xc_mean_error": float(np.mean(error[inside])) if inside.any() else None,
            "outside_xc_mean_error": float(np.mean(error[~inside])) if (~inside).any() else None,
        }
    return {
        **extra,
        "n_targets": len(error),
        "mean_error": float(np.mean(error)),
        "std_error": float(np.std(error)),
        "median_error": float(np.median(error)),
        "max_error": float(np.max(error)),
        "mean_estimate": float(np.mean(estimate)),
        "median_estimate": float(np.median(estimate)),
        "std_estimate": float(np.std(estimate)),
        "bound_holds_fraction": float(np.mean(result["bound_holds"])),
        "settled_fraction": float(np.mean(result["settled"])),
    }


def split_text(summary: dict[str, Any], scale: float, unit: str) -> str:
    """``"127 inside X~_c at 1.88 mm, 10 outside at 31.77 mm"``: the split of :func:`summarise` ("" without one)."""
    if "inside_xc_targets" not in summary:
        return ""
    inside = summary["inside_xc_targets"]
    parts = []
    for label, count, key in (
        ("inside X~_c", inside, "inside_xc_mean_error"),
        ("outside", summary["n_targets"] - inside, "outside_xc_mean_error"),
    ):
        if count:
            parts.append(f"{count} {label} at {summary[key] * scale:.2f} {unit}")
        else:
            parts.append(f"none {label}")
    return ", ".join(parts)
