"""Probing a plant and choosing the method's settings for it (``aiml plants probe``).

Two measurements help pick ``beta`` and the kernel length-scale ``l`` for a new plant
(``docs/choosing-settings.md``):

- The **RKHS norm of the kernel interpolant** of ``n`` samples, ``sqrt(x^T G^-1 K G^-1 x)``
  (4.16), per output and length-scale. For a plant inside the RKHS it grows with ``n``
  towards the true ``||phi_hat_i||_H`` from below; where it has levelled off,
  ``beta`` a little above it satisfies the kernel assumption (Thm 5.19). Where it keeps
  growing with ``n``, the length-scale is too long for the plant (or the plant is not
  smooth at that scale) and the bounds will not hold.
- **Timing**: seconds per equilibrium, which decides how long a run takes.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from aiml.protocols import PluginContext, Problem


def probe(plant: Any, samples: int, rng: np.random.Generator, sequential: int = 8) -> dict[str, Any]:
    """Limits, bounding box, ``u0`` and its outcome, and the time per equilibrium.

    ``seconds_per_equilibrium`` is the mean wall time of ``sequential`` random commands applied one by
    one with :meth:`Plant.apply` (one core; each starts where the previous ended, as in a run);
    ``batch_equilibria_per_second`` the throughput of :meth:`Plant.apply_batch` on ``samples`` commands.
    """
    out0 = plant.apply(np.asarray(plant.u0, dtype=float))
    commands = plant.limits.sample(rng, samples)
    start = time.perf_counter()
    for command in commands[:sequential]:
        plant.apply(command)
    single = (time.perf_counter() - start) / min(sequential, samples)
    start = time.perf_counter()
    outcomes = plant.apply_batch(commands)
    batch = time.perf_counter() - start
    xs = np.stack([np.asarray(o.x, dtype=float) for o in outcomes])
    return {
        "limits": plant.limits.to_dict(),
        "bounding_box": plant.bounding_box.to_dict(),
        "x_units": getattr(plant, "x_units", "m"),
        "u0": [float(v) for v in plant.u0],
        "x_u0": [float(v) for v in out0.x],
        "u0_settled": bool(out0.settled),
        "seconds_per_equilibrium": single,
        "batch_equilibria_per_second": samples / max(batch, 1e-12),
        "outcome_range": {"low": xs.min(0).tolist(), "high": xs.max(0).tolist()},
        "settled_fraction": float(np.mean([o.settled for o in outcomes])),
        "all_inside_bounding_box": bool(np.all(plant.bounding_box.contains(xs, atol=1e-9))),
        "_commands": commands,
        "_outcomes": xs,
    }


def interpolant_norms(
    commands: np.ndarray, outcomes: np.ndarray, problem: Problem, length_scales: list[float], sigma: float = 1e-3
) -> dict[str, Any]:
    """Norm (4.16) of the kernel interpolant per output on the first n/4, n/2 and n samples."""
    from aiml import registry

    krr = registry.load("forward", "krr")
    n = len(commands)
    sizes = sorted({max(4, n // 4), max(4, n // 2), n})
    table: dict[str, Any] = {}
    for scale in length_scales:
        rows = {}
        for size in sizes:
            model = krr(krr.Config(length_scale=scale, sigma=sigma, mean_prior=list(outcomes[:size].mean(0))),
                        PluginContext(rng=np.random.default_rng(0), problem=problem))
            model.fit(commands[:size], outcomes[:size])
            rows[str(size)] = [float(v) for v in model.rkhs_norm()]
        growth = np.asarray(rows[str(sizes[-1])]) / np.maximum(np.asarray(rows[str(sizes[-2])]), 1e-300)
        table[str(scale)] = {"norm_by_n": rows, "growth_last_doubling": growth.tolist(),
                             "suggested_beta": float(np.ceil(1.5 * max(rows[str(sizes[-1])]) * 100) / 100)}
    return table
