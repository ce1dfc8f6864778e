"""The method's shared maths: error estimate, reachable set, fill-distance bound.

Everything here is batched over query points and used alike by explorers, the loop,
evaluation and reports:

- :func:`error_estimate` — ``eps_beta(x) = ||phi(pi(x)) - x|| + sqrt(sum_i beta_i^2 s_i(pi(x))^2)``
  (5.71), an upper bound of the true reaching error ``||phi_hat(pi(x)) - x||`` wherever
  ``beta_i >= ||phi_hat_i||_H`` (Thm 5.19). With a calibrated jitter floor ``f`` (beyond the
  thesis, :class:`ErrorBound`) the bound term is ``||beta * s(pi(x)) + f||``.
- :func:`reachable_mask` — the discretised estimated reachable set
  ``X~_c = {x in grid : eps_beta(x) < c}`` (5.80), guaranteed inside the c-enlargement of
  the true set (Thm 5.27).
- :func:`min_distance` and the fill-distance lower bound ``min_i ||x - x_i|| - eps_beta(x)``
  (5.53, Thm 5.36), maximised exactly by :meth:`GridExplorationContext.argmax_fill_distance`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from aiml.types import FloatArray

if TYPE_CHECKING:
    from aiml.protocols import ForwardModel, InverseModel, Plant
    from aiml.types import Box

CHUNK = 4096  # query points per batch: bounds memory at CHUNK x n kernel entries


def as_tensor(points: FloatArray | torch.Tensor, device: str | torch.device = "cpu") -> torch.Tensor:
    """A float64 tensor on ``device`` (no copy when it already is one)."""
    return torch.as_tensor(points, dtype=torch.float64, device=device)


def outcome_part(points: torch.Tensor, phi: torch.Tensor) -> torch.Tensor:
    """The ``x`` columns of target rows ``(x, p)`` (the first ``d = phi.shape[-1]``); all of them when ``k = 0``."""
    return points if points.shape[-1] == phi.shape[-1] else points[..., : phi.shape[-1]]


def beta_vector(beta: float | Sequence[float] | np.ndarray, d: int) -> np.ndarray:
    """``beta`` as one value per output ``(d,)``; a scalar applies to every output."""
    values = np.atleast_1d(np.asarray(beta, dtype=np.float64))
    if values.size == 1:
        return np.full(d, float(values[0]))
    if values.size != d:
        raise ValueError(f"beta has {values.size} values but the plant has {d} outputs")
    return values


@dataclass(frozen=True)
class ErrorBound:
    """The bound term of (5.71), ``||beta * s(u) + floor||`` (per output ``beta_j s_j(u) + floor_j``).

    ``floor = 0`` is the thesis's ``sqrt(sum_j beta_j^2 s_j(u)^2)``. A floor ``f_j > 0`` covers what
    ``beta s`` cannot where ``s`` is tiny: outcomes that differ by a little at nearly equal commands
    (a simulator's settling tolerance, a robot's friction); chosen with ``beta`` from the data
    (:class:`aiml.capabilities.CalibratesBoundFloor`, ``method.bound_floor``).
    """

    beta: np.ndarray  # (d,)
    floor: np.ndarray  # (d,), x units

    @classmethod
    def of(cls, beta: BoundLike, d: int, floor: np.ndarray | None = None) -> ErrorBound:
        """An :class:`ErrorBound` from one (a passthrough), a ``beta`` (scalar or ``(d,)``) and an optional floor."""
        if isinstance(beta, ErrorBound):
            return beta
        values = beta_vector(beta, d)
        if floor is None:
            return cls(values, np.zeros(d))
        floor = np.asarray(floor, dtype=np.float64).reshape(-1)
        if floor.size != d or np.any(floor < 0):
            raise ValueError(f"the bound's floor must be {d} values >= 0, got {floor.tolist()}")
        return cls(values, floor)

    def terms(self, s: torch.Tensor) -> torch.Tensor:
        """``beta_j s_j + floor_j`` ``(..., d)`` for error scales ``s`` ``(..., d)`` (differentiable in ``s``)."""
        beta = torch.as_tensor(self.beta, dtype=s.dtype, device=s.device)
        if not self.floor.any():
            return beta * s
        return beta * s + torch.as_tensor(self.floor, dtype=s.dtype, device=s.device)

    def norm(self, s: torch.Tensor) -> torch.Tensor:
        """``||beta * s + floor||`` ``(...,)`` over the last axis."""
        norm: torch.Tensor = torch.linalg.vector_norm(self.terms(s), dim=-1)
        return norm


#: what the estimate functions accept as the bound: an :class:`ErrorBound` or a ``beta`` alone.
BoundLike = float | Sequence[float] | np.ndarray | ErrorBound


@dataclass
class ErrorEstimate:
    """Per-point parts of ``eps_beta`` (all ``(N,)`` except ``u`` ``(N, m)``)."""

    u: np.ndarray
    residual: np.ndarray  # ||phi(pi(x)) - x||
    bound: np.ndarray  # ||beta * s(pi(x)) + floor|| (floor 0: sqrt(sum beta_i^2 s_i^2))

    @property
    def eps(self) -> np.ndarray:
        eps: np.ndarray = self.residual + self.bound
        return eps


@torch.no_grad()
def error_estimate(
    x: FloatArray,
    inverse: InverseModel,
    forward: ForwardModel,
    beta: BoundLike,
    device: str = "cpu",
) -> ErrorEstimate:
    """``eps_beta`` (5.71) at the rows of ``x`` ``(N, d)``, in chunks of :data:`CHUNK`.

    ``beta``: a ``beta`` (scalar or ``(d,)``) or an :class:`ErrorBound` (``beta`` and a floor).
    Rows ``(x, p)`` of a parameter-dependent inverse (thesis 5.6) are compared on ``x`` alone: the
    parameter part of ``(phi(pi(x, p)), p) - (x, p)`` is 0 ((5.94)-(5.96)).
    """
    x = np.atleast_2d(np.asarray(x, dtype=np.float64))
    us, residuals, bounds = [], [], []
    for start in range(0, len(x), CHUNK):
        xt = as_tensor(x[start : start + CHUNK], device)
        u = inverse.predict(xt)
        phi, s = forward.predict_with_error_scale(u)
        bound = ErrorBound.of(beta, phi.shape[1])
        us.append(u.cpu().numpy())
        residuals.append(torch.linalg.vector_norm(phi - outcome_part(xt, phi), dim=-1).cpu().numpy())
        bounds.append(bound.norm(s).cpu().numpy())
    if not us:
        empty = np.zeros(0)
        return ErrorEstimate(np.zeros((0, 0)), empty, empty)
    return ErrorEstimate(np.concatenate(us), np.concatenate(residuals), np.concatenate(bounds))


@torch.no_grad()
def residual(x: FloatArray, inverse: InverseModel, forward: ForwardModel, device: str = "cpu") -> np.ndarray:
    """``||phi(pi(x)) - x||`` ``(N,)``: the cheap part of ``eps_beta`` (no ``n x n`` products)."""
    x = np.atleast_2d(np.asarray(x, dtype=np.float64))
    out = []
    for start in range(0, len(x), CHUNK):
        xt = as_tensor(x[start : start + CHUNK], device)
        phi = forward.predict(inverse.predict(xt))
        out.append(torch.linalg.vector_norm(phi - outcome_part(xt, phi), dim=-1).cpu().numpy())
    return np.concatenate(out) if out else np.zeros(0)


def reachable_mask(
    points: np.ndarray,
    inverse: InverseModel,
    forward: ForwardModel,
    beta: BoundLike,
    c: float,
    device: str = "cpu",
    residuals: np.ndarray | None = None,
) -> np.ndarray:
    """``X~_c``: the mask of ``eps_beta(x) < c`` over the rows of ``points`` (5.80).

    ``eps_beta >= residual``, so points whose residual ``||phi(pi(x)) - x||`` already reaches
    ``c`` are outside without the costly bound term; ``residuals`` may pass them precomputed.
    """
    res = residual(points, inverse, forward, device) if residuals is None else residuals
    mask: np.ndarray = res < c
    idx = np.flatnonzero(mask)
    if len(idx):
        mask[idx] = error_estimate(points[idx], inverse, forward, beta, device).eps < c
    return mask


def min_distance(points: FloatArray, references: FloatArray) -> np.ndarray:
    """Distance ``(N,)`` from each row of ``points`` to the nearest row of ``references``.

    ``inf`` where ``references`` is empty. A k-d tree: ``O((N + n) log n)``.
    """
    points = np.atleast_2d(points)
    if len(references) == 0:
        return np.full(len(points), np.inf)
    from scipy.spatial import cKDTree

    dist, _ = cKDTree(np.asarray(references)).query(points, k=1)
    return np.asarray(dist, dtype=np.float64)


def fill_distance_bound(distance_to_data: np.ndarray, eps: np.ndarray) -> np.ndarray:
    """The lower bound ``min_i ||x - x_i|| - eps_beta(x)`` on the true fill distance (5.53)."""
    bound: np.ndarray = distance_to_data - eps
    return bound


@dataclass
class GridExplorationContext:
    """The core's :class:`aiml.protocols.ExplorationContext`: one iteration's view for explorers (thesis 5.4, 5.5.1).

    Derived quantities (distances, residuals, masks) are computed on first use and kept for the
    iteration, so several explorer steps share them; those that depend on the models alone
    (residuals, ``X~_c``, the true set) live in ``model_cache``, which the contexts of one batch share.

    Attributes:
        grid: the exploration grid ``X~`` ``(G, d)`` over the bounding box (5.79).
        data_x: reached configurations ``D_X`` ``(n, d)``.
        past_targets: previously chosen targets ``D_XT`` ``(k, d)``, oldest first.
        inverse, forward: the current models (for ``eps_beta``).
        beta: the RKHS-norm bound used for exploration.
        floor: the bound's jitter floor ``(d,)`` (:class:`ErrorBound`); ``None`` = 0, the thesis's bound.
        c, trust_radius, target_separation, target_memory: the method settings
            (x units and counts; thesis 6.1).
        rng: the explorer's generator.
        plant: the plant, for optional capabilities (``true_reachable`` for oracles).
        data_u: the commands ``D_U`` ``(n, m)`` that reached ``data_x`` (row for row).
        limits: the admissible commands ``U`` (a :class:`aiml.types.Box`), for explorers that
            propose commands (:class:`aiml.protocols.CommandProposal`).
        unsettled_u: the commands ``(k, m)`` whose outcome did not settle (kept out of the data
            by ``method.skip_unsettled``), oldest first: where not to propose commands again.
        n_parameters: task-parameter coordinates at the end of each row (thesis 5.6); 0: rows are ``x``.
        controller: what commands the estimates are of (``method.control_in_exploration``: ``pi`` refined in the
            forward model, :class:`aiml.method.control.RefinedControl`); ``None`` = ``inverse``, the thesis.
            ``inverse`` stays the trained network (explorers that step from ``pi(x_i)`` use it).
        pending_x: targets ``(q', d)`` chosen earlier in the same batch (``run.batch``), not measured yet:
            :meth:`distance_to_data` counts them as data (the fill distance of a batch), the trust
            region does not; they are also the newest rows of ``past_targets``. Empty without batches.
    """

    grid: np.ndarray
    data_x: np.ndarray
    past_targets: np.ndarray
    inverse: InverseModel
    forward: ForwardModel
    beta: np.ndarray
    c: float
    trust_radius: float
    target_separation: float
    target_memory: int
    rng: np.random.Generator
    bounding_box: Box
    data_u: np.ndarray
    limits: Box
    plant: Plant | None = None
    device: str = "cpu"
    unsettled_u: np.ndarray | None = None
    floor: np.ndarray | None = None
    n_parameters: int = 0
    pending_x: np.ndarray | None = None
    controller: InverseModel | None = None
    model_cache: dict[str, Any] = field(default_factory=dict, repr=False)  # what depends on the models only
    _cache: dict[str, Any] = field(default_factory=dict, repr=False)

    # ------------------------------------------------------------------ pieces
    @property
    def bound(self) -> ErrorBound:
        """``beta`` and ``floor`` as the :class:`ErrorBound` of the estimate."""
        return ErrorBound.of(self.beta, self.grid.shape[1] - self.n_parameters, self.floor)

    @property
    def commanding(self) -> InverseModel:
        """The inverse whose commands the estimates are of: ``controller`` if set, else ``inverse``."""
        return self.inverse if self.controller is None else self.controller

    def estimate(self, points: np.ndarray) -> ErrorEstimate:
        return error_estimate(points, self.commanding, self.forward, self.bound, self.device)

    def filled_points(self) -> np.ndarray:
        """``D_X`` and the batch's pending targets ``(n + q', d)``: the points the fill distance counts."""
        if self.pending_x is None or len(self.pending_x) == 0:
            return self.data_x
        return np.concatenate([self.data_x.reshape(-1, self.grid.shape[1]), self.pending_x], axis=0)

    def distance_to_data(self) -> np.ndarray:
        """``dist(x, D_X ∪ pending_x)`` for every grid point ``(G,)`` (cached): ``dist(x, D_X)`` outside batches."""
        if "dist_filled" not in self._cache:
            self._cache["dist_filled"] = min_distance(self.grid, self.filled_points())
        dist: np.ndarray = self._cache["dist_filled"]
        return dist

    def distance_to_measured(self) -> np.ndarray:
        """``dist(x, D_X)`` for every grid point ``(G,)`` (cached), the measured data only."""
        if self.pending_x is None or len(self.pending_x) == 0:
            return self.distance_to_data()
        if "dist_data" not in self._cache:
            self._cache["dist_data"] = min_distance(self.grid, self.data_x)
        dist: np.ndarray = self._cache["dist_data"]
        return dist

    def history_allows(self, points: np.ndarray | None = None) -> np.ndarray:
        """``dist(x, last n_T targets) >= d_T`` (5.82b, 5.83c); for the grid when ``points`` is None."""
        pts = self.grid if points is None else np.atleast_2d(points)
        recent = self.past_targets[-self.target_memory :] if self.target_memory > 0 else self.past_targets[:0]
        if len(recent) == 0 or self.target_separation <= 0:
            return np.ones(len(pts), dtype=bool)
        return min_distance(pts, recent) >= self.target_separation

    def in_trust_region(self) -> np.ndarray:
        """``dist(x, D_X) <= d_X`` on the grid (5.83b), measured data only (a batch does not widen it)."""
        return self.distance_to_measured() <= self.trust_radius

    def reachable_grid(self) -> np.ndarray:
        """Mask of ``X~_c`` on the exploration grid (5.80), evaluating ``s`` only where needed.

        ``eps_beta >= residual``, so grid points whose residual already reaches ``c`` are
        outside without computing the costly bound term.
        """
        if "reachable" not in self.model_cache:
            self.model_cache["reachable"] = reachable_mask(
                self.grid, self.commanding, self.forward, self.bound, self.c, self.device, self.grid_residual()
            )
        reachable: np.ndarray = self.model_cache["reachable"]
        return reachable

    def true_reachable_grid(self) -> np.ndarray:
        """Mask of the grid inside the plant's true reachable set (cached; oracles only).

        Raises ``TypeError`` when the plant is not :class:`KnowsTrueReachableSet`.
        """
        if "true_reachable" not in self.model_cache:
            from aiml.protocols import KnowsTrueReachableSet

            if not isinstance(self.plant, KnowsTrueReachableSet):
                raise TypeError("the plant does not know its true reachable set")
            x = self.grid[:, : self.grid.shape[1] - self.n_parameters]  # the plant knows x, not p
            self.model_cache["true_reachable"] = np.asarray(self.plant.true_reachable(x), dtype=bool)
        mask: np.ndarray = self.model_cache["true_reachable"]
        return mask

    def grid_residual(self) -> np.ndarray:
        if "residual" not in self.model_cache:
            self.model_cache["residual"] = residual(self.grid, self.commanding, self.forward, self.device)
        res: np.ndarray = self.model_cache["residual"]
        return res

    # ------------------------------------------------------------------ search
    def argmax_fill_distance(self, candidates: np.ndarray, require_reachable: bool = False) -> int | None:
        """Index (into the grid) of ``argmax_x min_i ||x - x_i|| - eps_beta(x)`` over ``candidates``.

        Exact branch and bound: ``eps_beta >= residual``, so ``dist - residual`` is an upper
        bound of the objective; candidates are visited in decreasing order of that bound and
        ``eps_beta`` (which needs the ``n x n`` product) is computed in blocks until no
        remaining bound can beat the best value found. Returns ``None`` when no candidate
        exists. With ``require_reachable``, only points with ``eps_beta < c`` count (5.82).
        """
        idx = np.flatnonzero(candidates)
        if len(idx) == 0:
            return None
        dist = self.distance_to_data()[idx]
        res = self.grid_residual()[idx]
        if require_reachable:
            keep = res < self.c
            idx, dist, res = idx[keep], dist[keep], res[keep]
            if len(idx) == 0:
                return None
        upper = dist - res
        order = np.argsort(-upper, kind="stable")
        best_value, best_index = -np.inf, None
        block = 256
        known = self.model_cache.setdefault("eps", np.full(len(self.grid), np.nan))  # eps depends on the models
        for start in range(0, len(order), block):
            chunk = order[start : start + block]
            if upper[chunk[0]] <= best_value:
                break
            points = idx[chunk]
            missing = points[np.isnan(known[points])]  # a batch's later targets reuse its earlier estimates
            if len(missing):
                known[missing] = self.estimate(self.grid[missing]).eps
            eps = known[points]
            value = fill_distance_bound(dist[chunk], eps)
            if require_reachable:
                value = np.where(eps < self.c, value, -np.inf)
            j = int(np.argmax(value))
            if value[j] > best_value:
                best_value, best_index = float(value[j]), int(idx[chunk[j]])
            block = min(block * 2, 4096)
        return best_index
