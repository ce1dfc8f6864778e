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
        "x_units": plant.x_units,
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
    from aiml.running import registry

    krr = registry.load("forward", "krr")
    n = len(commands)
    sizes = sorted({max(4, n // 4), max(4, n // 2), n})
    table: dict[str, Any] = {}
    for scale in length_scales:
        rows = {}
        for size in sizes:
            model = krr(
                krr.Config(length_scale=scale, sigma=sigma, mean_prior=list(outcomes[:size].mean(0))),
                PluginContext(rng=np.random.default_rng(0), problem=problem),
            )
            model.fit(commands[:size], outcomes[:size])
            rows[str(size)] = [float(v) for v in model.rkhs_norm()]
        growth = np.asarray(rows[str(sizes[-1])]) / np.maximum(np.asarray(rows[str(sizes[-2])]), 1e-300)
        table[str(scale)] = {
            "norm_by_n": rows,
            "growth_last_doubling": growth.tolist(),
            "suggested_beta": float(np.ceil(1.5 * max(rows[str(sizes[-1])]) * 100) / 100),
        }
    return table


def automatic_fit_check(
    commands: np.ndarray, outcomes: np.ndarray, problem: Problem, coverage: float = 0.95
) -> dict[str, Any]:
    """The automatic path on probe samples: fit the default forward model on 2/3, check on the rest.

    Fits krr's ``'auto'`` hyperparameters (marginal likelihood, once, on the first two thirds),
    calibrates ``beta`` at ``coverage`` and reports the share of the held-out third whose error
    ``||phi_hat(u) - phi(u)||`` the bound ``sqrt(sum beta_i^2 s_i(u)^2)`` covers. Random commands
    spread over all of ``U`` are a harder test than a run's data, which cluster along the
    inverse's commands.
    """
    import torch

    from aiml.running import registry

    krr = registry.load("forward", "krr")
    n_train = max(10, (2 * len(commands)) // 3)
    model = krr(krr.Config(refit_at=[n_train]), PluginContext(rng=np.random.default_rng(0), problem=problem))
    model.fit(commands[:n_train], outcomes[:n_train])
    beta = model.calibrated_beta(coverage)
    held_u, held_x = commands[n_train:], outcomes[n_train:]
    with torch.no_grad():
        pred, scale = (t.cpu().numpy() for t in model.predict_with_error_scale(torch.as_tensor(held_u)))
    error = np.linalg.norm(pred - held_x, axis=1)
    bound = np.sqrt(((np.asarray(beta) * scale) ** 2).sum(1)) if beta is not None else np.full(len(error), np.inf)
    fit = model.fitted
    return {
        "train_points": n_train,
        "held_out_points": len(held_u),
        "length_scale": None if fit is None else [float(v) for v in fit.length_scale],
        "warp_a": None if fit is None or fit.warp_a is None else [float(v) for v in fit.warp_a],
        "warp_b": None if fit is None or fit.warp_b is None else [float(v) for v in fit.warp_b],
        "sigma": None if fit is None else float(fit.sigma),
        "noise_std": None if fit is None else [float(v) for v in fit.noise_std],
        "mean_prior": None if fit is None else [float(v) for v in fit.mean],
        "calibrated_beta": None if beta is None else [float(v) for v in beta],
        "held_out_bound_holds": float(np.mean(error <= bound)) if len(error) else None,
        "held_out_median_error": float(np.median(error)) if len(error) else None,
    }
