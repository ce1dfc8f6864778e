"""A learner on a prepared state of n planar-arm points, for timing one iteration without a long run.

Used by ``bench/run.py`` (``learner_state``) and ``bench/profile_learner.py``: ``n - 1`` random
commands in the limits and their outcomes told to the forward model directly, with the thesis's
settings (l = 0.5, beta = 2, 30 epochs, grids 30 x 30 and 100 x 100, the fill-distance explorer).
"""

from __future__ import annotations

from typing import Any

import numpy as np


def prepared_learner(
    n: int, device: str = "cpu", extra_rows: int = 3, inverse: dict[str, Any] | None = None
) -> tuple[Any, Any, Any]:
    """``(learner, plugins, resolved)`` holding ``n - 1`` data points, past the bootstrap.

    ``inverse`` overrides fields of the inverse model's config (e.g. ``{"width": 256}``).
    """
    from aiml.method.learner import ActiveLearner
    from aiml.running.assemble import build, resolve

    raw = {
        "plant": {"name": "planar-arm"},
        "run": {"budget": n + extra_rows, "seed": 0, "device": device},
        "method": {"beta": 2.0},
        "forward": {"name": "krr", "length_scale": 0.5, "sigma": 1e-3},
        "explorer": {"name": "fill-distance"},
        "inverse": {"name": "mlp", **(inverse or {})},
    }
    resolved = resolve(raw)
    plugins = build(resolved)
    learner = ActiveLearner(plugins, resolved.config.method, device)
    limits = plugins.problem.limits
    commands = limits.low_array + np.random.default_rng(0).random((n - 1, plugins.problem.m)) * limits.width
    for u, outcome in zip(commands, plugins.plant.apply_batch(commands), strict=True):
        plugins.forward.add(u, np.asarray(outcome.x))
        learner.data_u.append(u)
        learner.data_x.append(np.asarray(outcome.x))
    learner.n_rows = len(learner.data_x) + 1  # past u0: every proposal comes from the explorer
    learner.refresh_beta()
    return learner, plugins, resolved
