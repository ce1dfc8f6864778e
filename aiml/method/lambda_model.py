"""The lambda model ``Lambda: U -> l`` of hybrid control: equilibrium internal lengths of a command (thesis 5.7).

Hybrid control (6.5) adds feedback on the plant's internal lengths (sim-arm: the contractile-element
lengths ``l_CE``) towards targets ``lambda* = Omega(x) = Lambda(pi(x))`` (5.104), which must be the
lengths at the equilibrium that ``pi(x)`` reaches on its own (3.6). ``Lambda`` is a plain regression on
the pairs the plant reported while exploring with constant commands,
``D_lambda = {(u_i, l_i)}`` (5.102), fitted to the squared error (5.103).

The thesis fits a neural network (Adam, learning rate 1e-3, 30 epochs after every point). Here the
regressor is the ``krr`` forward-model plugin with its ``'auto'`` hyperparameters (per-input
length-scales, input warping, regulariser and mean prior fitted once by marginal likelihood): the
map ``u -> l`` is as smooth as ``u -> x`` (both are read off the same equilibrium), the data are the
same few hundred commands, and krr interpolates them without training epochs or a learning rate to
choose. It is used through the plugin registry as any forward model is; nothing of it is specific to
lengths.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from aiml.protocols import PluginContext, Problem
from aiml.types import Box, FloatArray

#: Rows fewer than this cannot fit per-input length-scales sensibly.
MIN_ROWS = 10


@dataclass
class LambdaModel:
    """A fitted ``Lambda``: :meth:`predict` maps commands ``(N, m)`` to internal lengths ``(N, k)``."""

    model: Any
    n: int

    def predict(self, u: FloatArray) -> FloatArray:
        """``Lambda(u)`` ``(N, k)`` for commands ``u`` ``(N, m)`` (or ``(k,)`` for one ``(m,)`` command)."""
        import torch

        with torch.no_grad():
            out: FloatArray = self.model.predict(torch.as_tensor(np.asarray(u, dtype=np.float64))).cpu().numpy()
        return out


def usable_rows(u: FloatArray, lengths: FloatArray, settled: np.ndarray) -> np.ndarray:
    """Mask ``(n,)`` of the rows that belong in ``D_lambda`` (5.102): settled, with finite commands and lengths."""
    finite = np.all(np.isfinite(u), axis=1) & np.all(np.isfinite(lengths.reshape(len(lengths), -1)), axis=1)
    mask: np.ndarray = np.asarray(settled, dtype=bool) & finite
    return mask


def fit_lambda(u: FloatArray, lengths: FloatArray, limits: Box, units: str = "m") -> LambdaModel:
    """Fit ``Lambda`` on ``D_lambda`` (5.102, 5.103): commands ``u`` ``(n, m)`` in ``limits``, lengths ``(n, k)``.

    The problem handed to krr has the command box ``limits`` and, as the outcome box (used only for
    the centre of its default mean prior, which the fit replaces), the range of the data.
    """
    from aiml.errors import UsageError
    from aiml.running import registry

    u = np.asarray(u, dtype=np.float64)
    lengths = np.asarray(lengths, dtype=np.float64)
    if len(u) < MIN_ROWS:
        raise UsageError(f"the lambda model needs at least {MIN_ROWS} equilibria with internal lengths, got {len(u)}")
    low, high = lengths.min(axis=0), lengths.max(axis=0)
    pad = np.maximum(0.05 * (high - low), 1e-9)
    box = Box(tuple(low - pad), tuple(high + pad))
    krr = registry.load("forward", "krr")
    problem = Problem(limits=limits, bounding_box=box, x_units=units)
    model = krr(krr.Config(refit_at=[len(u)]), PluginContext(rng=np.random.default_rng(0), problem=problem))
    model.fit(u, lengths)
    return LambdaModel(model, len(u))


def held_out_residuals(
    u: FloatArray, lengths: FloatArray, limits: Box, fraction: float = 0.2, seed: int = 0, units: str = "m"
) -> FloatArray:
    """Residuals ``Lambda(u) - l`` ``(h, k)`` on a random ``fraction`` of the rows, ``Lambda`` fitted on the rest."""
    order = np.random.default_rng(seed).permutation(len(u))
    held = max(1, round(fraction * len(u)))
    test, train = order[:held], order[held:]
    model = fit_lambda(u[train], lengths[train], limits, units)
    residuals: FloatArray = model.predict(u[test]) - lengths[test]
    return residuals
