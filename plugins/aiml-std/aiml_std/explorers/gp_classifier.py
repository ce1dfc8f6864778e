"""``gp-classifier``: the thesis's alternative reachable set, a Gaussian-process discriminant (thesis 5.8).

The thesis learns a discriminative function ``g`` with ``g(x) > 0`` on the reachable set and
``g(x) <= 0`` outside (5.105), takes ``X_g = {x : g(x) > 0}`` (5.106) as the reachable set, trains
the inverse over ``X_g`` (5.107, through ``method.training_set = "explorer"``) and explores at the
boundary of ``X_g`` where the GP's uncertainty ``nu`` is largest (5.108)::

    x* = argmax_x nu(x)   s.t.   g(x) = 0

Its first variant, built here, has positive samples only (every reached position ``D_X``) and sets
the mean prior of ``g`` to a negative value ``m0``: away from the data ``g`` falls back to ``m0`` and
predicts unreachability, so the margin of ``X_g`` around the data is set by the kernel.

**Why GP regression and not a GP classifier (Laplace/EP, e.g. scikit-learn's
``GaussianProcessClassifier``).** With one class only there is nothing to discriminate: such a
classifier refuses to fit one label, and its constant-zero prior mean could not express "unreachable
away from the data" anyway. The discriminant is therefore the GP posterior mean of targets ``+1`` at
``D_X`` under the prior ``GP(m0, k)``, with a Gaussian kernel in x units::

    g(x)  = m0 + k(x, D) (K + s^2 I)^-1 (1 - m0) 1
    nu(x) = k(x, x) - k(x, D) (K + s^2 I)^-1 k(D, x),     k(x, x') = exp(-||x - x'||^2 / (2 l^2))

and the probit of this latent gives the probability of being reachable,
``P(x) = Phi(g(x) / sqrt(nu(x) + s^2))``; ``{P > 0.5} = {g > 0} = X_g`` by construction.

**The length-scale** ``l`` defaults to the method's trust radius ``d_X`` (``method.trust_radius``, x
units): the distance around the data the method already trusts (5.83b), not a value tuned to a plant.
A single data point then claims a disc of radius ``l sqrt(2 ln(2 / (1 + s^2)))`` (about ``1.17 l``) for
``m0 = -1``.

**The boundary** ``g = 0`` is taken on the exploration grid as the grid points of ``X_g`` that have an
axis neighbour outside ``X_g``: a discrete level set one grid step wide that exists whenever ``X_g`` is
a non-empty proper part of the grid and does not depend on the slope of ``g`` (a band ``|g| < b`` is
empty or several cells thick depending on ``l``, ``m0`` and the grid spacing), and that never proposes a
target outside ``X_g``. Among its points allowed by the target history (5.83c) the explorer takes the
largest ``nu``.

**The thesis's caveat** holds by design: no negative sample is ever added, so ``X_g`` only grows and the
explorer keeps pushing its boundary outward without learning where the true boundary is; it explores
quickly at first and then stops improving (docs/gp-classifier.md).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, ConfigDict, Field
from scipy.linalg import cho_factor, cho_solve, solve_triangular
from scipy.spatial.distance import cdist
from scipy.stats import norm

from aiml.protocols import ExplorationContext, PluginContext, StateDict

#: Rows of query points per kernel block: bounds the ``(rows, n)`` kernel matrix held at once.
CHUNK = 4096


class GPClassifierConfig(BaseModel):
    """The discriminant's prior: mean, kernel length-scale and label noise (thesis 5.8)."""

    model_config = ConfigDict(extra="forbid")

    mean_prior: float = Field(
        -1.0,
        lt=0.0,
        description="m0: constant prior mean of g (-), negative so that g predicts unreachability away from the "
        "data; the data's labels are +1",
    )
    length_scale: float | None = Field(
        None,
        gt=0.0,
        description="l of the Gaussian kernel k(x, x') = exp(-|x - x'|^2 / 2 l^2), x units; None = the method's "
        "trust radius d_X (method.trust_radius)",
    )
    noise: float = Field(
        0.1,
        gt=0.0,
        le=1.0,
        description="s: standard deviation of the label noise (-), the regulariser s^2 of K + s^2 I",
    )


@dataclass(frozen=True)
class GPDiscriminant:
    """The GP posterior of ``g`` given labels ``+1`` at ``data_x`` under the prior ``GP(m0, k)`` (5.105)."""

    data_x: np.ndarray
    length_scale: float
    noise: float
    mean_prior: float
    factor: tuple[np.ndarray, bool] | None  # Cholesky factor of K + s^2 I; None without data
    weights: np.ndarray  # (K + s^2 I)^-1 (1 - m0) 1, shape (n,)

    @classmethod
    def fit(cls, data_x: np.ndarray, length_scale: float, noise: float, mean_prior: float) -> GPDiscriminant:
        data = np.array(data_x, dtype=np.float64, copy=True)
        if len(data) == 0:
            return cls(data, length_scale, noise, mean_prior, None, np.zeros(0))
        gram = _kernel(data, data, length_scale)
        gram[np.diag_indices_from(gram)] += noise**2
        factor = cho_factor(gram, lower=True)
        weights = cho_solve(factor, np.full(len(data), 1.0 - mean_prior))
        return cls(data, length_scale, noise, mean_prior, factor, weights)

    def latent(self, points: np.ndarray) -> np.ndarray:
        """``g(x)`` ``(N,)``, the posterior mean: ``m0 + k(x, D) (K + s^2 I)^-1 (1 - m0) 1``."""
        pts = np.atleast_2d(np.asarray(points, dtype=np.float64))
        if self.factor is None:
            return np.full(len(pts), self.mean_prior)
        blocks = [_kernel(block, self.data_x, self.length_scale) @ self.weights for block in _chunks(pts)]
        return self.mean_prior + np.concatenate(blocks) if blocks else np.zeros(0)

    def variance(self, points: np.ndarray) -> np.ndarray:
        """``nu(x)`` ``(N,)``, the posterior variance ``k(x, x) - k(x, D) (K + s^2 I)^-1 k(D, x)`` (>= 0)."""
        pts = np.atleast_2d(np.asarray(points, dtype=np.float64))
        if self.factor is None:
            return np.ones(len(pts))
        chol = self.factor[0]
        blocks = []
        for block in _chunks(pts):
            v = solve_triangular(chol, _kernel(self.data_x, block, self.length_scale), lower=True, check_finite=False)
            blocks.append(np.maximum(1.0 - np.einsum("ij,ij->j", v, v), 0.0))
        return np.concatenate(blocks) if blocks else np.zeros(0)

    def probability(self, points: np.ndarray) -> np.ndarray:
        """``P(x in X)`` ``(N,)``: the probit ``Phi(g / sqrt(nu + s^2))`` of the latent; > 0.5 exactly on ``X_g``."""
        g = self.latent(points)
        return np.asarray(norm.cdf(g / np.sqrt(self.variance(points) + self.noise**2)))

    def reachable(self, points: np.ndarray) -> np.ndarray:
        """``X_g`` (5.106): the mask ``g(x) > 0`` ``(N,)``."""
        return self.latent(points) > 0.0


def _kernel(a: np.ndarray, b: np.ndarray, length_scale: float) -> np.ndarray:
    """``exp(-||a_i - b_j||^2 / (2 l^2))`` ``(len(a), len(b))``; ``k(x, x) = 1``."""
    return np.exp(-0.5 * cdist(a, b, "sqeuclidean") / length_scale**2)


def _chunks(points: np.ndarray) -> list[np.ndarray]:
    return [points[i : i + CHUNK] for i in range(0, len(points), CHUNK)]


def grid_shape(grid: np.ndarray) -> tuple[int, ...]:
    """Points per dimension of a regular grid in C order (:meth:`aiml.types.Box.grid`); ``ValueError`` otherwise."""
    axes = [np.unique(grid[:, j]) for j in range(grid.shape[1])]
    shape = tuple(len(axis) for axis in axes)
    mesh = np.stack([m.ravel() for m in np.meshgrid(*axes, indexing="ij")], axis=-1) if axes else grid
    if int(np.prod(shape)) != len(grid) or not np.array_equal(mesh, grid):
        raise ValueError("gp-classifier needs the exploration grid to be a regular grid in C order (Box.grid)")
    return shape


def boundary_band(grid: np.ndarray, inside: np.ndarray) -> np.ndarray:
    """Grid points of ``inside`` with an axis neighbour outside it: the discrete ``{g = 0}`` of (5.108)."""
    shape = grid_shape(grid)
    inner = inside.reshape(shape)
    outside_next = np.zeros(shape, dtype=bool)
    for axis in range(len(shape)):
        lead = [slice(None)] * len(shape)
        tail = [slice(None)] * len(shape)
        lead[axis], tail[axis] = slice(1, None), slice(None, -1)
        outside_next[tuple(tail)] |= ~inner[tuple(lead)]  # the next point along the axis is outside
        outside_next[tuple(lead)] |= ~inner[tuple(tail)]  # the previous point along the axis is outside
    return (inner & outside_next).ravel()


class GPClassifier:
    """(5.108): the largest GP uncertainty on the boundary of ``X_g``; ``X_g`` for training (5.107).

    Falls back, in this order, when no candidate qualifies: the boundary without the target-history
    constraint; the largest ``nu`` inside ``X_g``, with and then without that constraint (``X_g``
    covers the whole grid, so it has no boundary there); the grid point of largest ``g`` (``X_g``
    holds no grid point). Deterministic: no random draws.
    """

    Config = GPClassifierConfig

    def __init__(self, config: GPClassifierConfig, ctx: PluginContext) -> None:
        self.config = config
        self._fitted: GPDiscriminant | None = None  # the last fit, reused while the data are the same

    def discriminant(self, ctx: ExplorationContext) -> GPDiscriminant:
        """The discriminant of the context's data ``D_X`` (refitted when they or ``l`` change)."""
        length = self.config.length_scale if self.config.length_scale is not None else float(ctx.trust_radius)
        data = np.asarray(ctx.data_x, dtype=np.float64)
        last = self._fitted
        if last is None or last.length_scale != length or not np.array_equal(last.data_x, data):
            last = GPDiscriminant.fit(data, length, self.config.noise, self.config.mean_prior)
            self._fitted = last
        return last

    def reachable_set(self, ctx: ExplorationContext, points: np.ndarray) -> np.ndarray:
        """``X_g`` at ``points`` ``(N, d)`` (5.106): the :class:`aiml.protocols.EstimatesReachableSet` capability."""
        return self.discriminant(ctx).reachable(points)

    def propose(self, ctx: ExplorationContext) -> np.ndarray:
        gp = self.discriminant(ctx)
        g = gp.latent(ctx.grid)
        inside = g > 0.0
        band, history = boundary_band(ctx.grid, inside), ctx.history_allows()
        for candidates in (band & history, band, inside & history, inside):
            idx = np.flatnonzero(candidates)
            if len(idx):
                return ctx.grid[idx[int(np.argmax(gp.variance(ctx.grid[idx])))]].copy()
        return ctx.grid[int(np.argmax(g))].copy()

    def state_dict(self) -> StateDict:
        return {}  # the discriminant is a function of the data, which the context hands over

    def load_state_dict(self, state: Mapping[str, np.ndarray]) -> None:
        self._fitted = None
