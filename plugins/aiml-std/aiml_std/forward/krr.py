"""Kernel ridge regression forward model with the RKHS error scale (thesis 4.1, Def. 5.17).

Per output ``j`` the model is kernel ridge regression with a Gaussian kernel
``k(u, u') = exp(-1/2 sum_k (u_k - u'_k)^2 / l_jk^2)`` (4.1), a constant mean prior ``m_j``
and a regulariser ``sigma_j``:

- ``G = K + sigma^2 I``, ``phi_j(u) = (x_j - m_j)^T G^-1 kappa(u) + m_j``                 (4.18)
- ``s_j(u)^2 = k(u,u) - kappa^T G^-1 kappa - sigma^2 kappa^T G^-2 kappa``                (4.20)
  so that ``|phi_hat_j(u) - phi_j(u)| <= ||phi_hat_j||_H s_j(u)`` (4.19) for every
  ``phi_hat_j`` in the RKHS (tighter than the GP standard deviation, Prop. 4.20)
- ``||phi_j||_H = sqrt((x_j - m_j)^T G^-1 K G^-1 (x_j - m_j))``                            (4.16)

Numerics (thesis 5.5.1, and measured in this project's design phase): ``sigma = 1e-3`` makes ``G`` ill-conditioned
(condition numbers ~1e8) and ``s^2`` is a difference of nearly equal numbers, so all kernel
algebra is float64. ``G`` is held as a Cholesky factor ``L`` that grows by one bordered row
per added point (O(n^2)), refactored from the data every ``refactor_every`` points. The
state is a deterministic function of the sequence of added points: ``fit`` replays ``add``
row by row and ``load_state_dict`` replays ``fit``, so a reloaded model is bit-identical
(on the same device, library build and torch thread count: BLAS results may depend on them).

Query cost is dominated by one ``(N, n) x (n, n)`` product per call: ``prepare`` folds both
quadratic forms of (4.20) into ``B = G^-1 + sigma^2 G^-2``, and the hand-written autograd
Functions of :mod:`aiml_std.forward.kernels` reuse their forward
products in the backward pass, so a forward+backward costs about one large GEMM.

This module holds the model class; the pieces it delegates to: options (:mod:`~aiml_std.forward.krr_config`),
the per-group growing Cholesky factor (:mod:`~aiml_std.forward.factor`), queries and input checks
(:mod:`~aiml_std.forward.query`), the calibrated ``beta`` (:mod:`~aiml_std.forward.calibration`) and
the ``'auto'`` refits (:mod:`~aiml_std.forward.autofit`, :mod:`~aiml_std.forward.hyperfit`).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import torch

from aiml.errors import UsageError
from aiml.protocols import PluginContext, StateDict
from aiml.types import FloatArray
from aiml_std.forward import factor
from aiml_std.forward.autofit import AutoFit
from aiml_std.forward.calibration import (
    MIN_CALIBRATION_POINTS,
    loo_beta,
    loo_beta_floor,
    loo_residuals,
    noise_aware_beta,
)
from aiml_std.forward.factor import Group
from aiml_std.forward.hyperfit import Hyperparameters, warp, warp_with_linear_tails
from aiml_std.forward.kernels import gaussian_kernel, kernel_query, row_quadratic_form
from aiml_std.forward.krr_config import KrrConfig, fit_settings_of, initial_kernel
from aiml_std.forward.query import as_data, as_point, as_query, prior_query, query_groups, state_data

__all__ = ["KernelRidgeForward", "gaussian_kernel", "kernel_query", "row_quadratic_form"]

_DTYPE = torch.float64
#: initial capacity of the growing data / Cholesky buffers (doubled when full).
_INITIAL_CAPACITY = 64


class KernelRidgeForward:
    """Kernel ridge regression forward model ``phi`` with the error scale ``s`` (4.18, 4.20).

    Built as ``KernelRidgeForward(config, ctx)``; ``ctx.problem`` gives ``m`` (the commands'
    box, ``limits``) and ``d`` (the outcomes' ``bounding_box``, whose centre is the default
    mean prior). Query methods take ``(N, m)`` float64 tensors (a ``(m,)`` tensor gives
    ``(d,)`` results) and are differentiable in ``u``.
    """

    Config = KrrConfig

    def __init__(self, config: KrrConfig, ctx: PluginContext) -> None:
        if ctx.problem is None:
            raise UsageError("forward model 'krr' needs the plant's problem (ctx.problem is None)")
        self.config = config
        self._device = torch.device(ctx.device)
        m, d = ctx.problem.m, ctx.problem.d
        self._m, self._d = m, d
        self._noise_aware = config.calibration == "noise-aware"
        self._gp = config.error_scale == "gp" or self._noise_aware
        self._refactor_every = int(config.refactor_every)
        limits = ctx.problem.limits
        self._u_width = np.asarray(limits.width, dtype=np.float64)
        self._box_centre = 0.5 * (ctx.problem.bounding_box.low_array + ctx.problem.bounding_box.high_array)
        # 'auto': hyperparameters fitted from the data at the points of refit_at (autofit.py, hyperfit.py)
        settings = fit_settings_of(config)
        refit_at = frozenset(int(n) for n in config.refit_at) if config.length_scale == "auto" else frozenset()
        self._autofit = AutoFit(settings, refit_at, m, d)
        self._low = torch.as_tensor(limits.low_array, dtype=_DTYPE, device=self._device)
        self._width = torch.as_tensor(self._u_width, dtype=_DTYPE, device=self._device)
        self._warp: tuple[torch.Tensor, torch.Tensor] | None = None  # (log a, log b) of the input warping
        # with warp_extrapolation = "linear": the data's range per input ([0, 1] units) at the refit
        self._warp_range: tuple[torch.Tensor, torch.Tensor] | None = None
        self._linear_tails = config.warp_extrapolation == "linear"
        ls, sigma, mean = initial_kernel(config, settings, self._u_width, self._box_centre, m, d)
        self._pinned_mean = config.mean_prior is not None
        # distances are translation invariant: centring u on the limits' centre halves ||u||
        # and so the rounding error of the expansion ||a||^2 + ||b||^2 - 2 a.b.
        self._centre = torch.as_tensor(0.5 * (limits.low_array + limits.high_array), dtype=_DTYPE, device=self._device)
        self._initial_kernel = (ls, sigma, mean)
        self._set_kernel(ls, sigma, mean)
        self._reset(_INITIAL_CAPACITY)

    def _kernel_input(self, u: torch.Tensor, g: Group) -> torch.Tensor:
        """Commands as the kernel sees them: ``(u - centre) / l``, or ``(w((u - low) / width) - 1/2) / l`` with warping.

        Differentiable in ``u`` (the inverse model is trained through it).
        """
        if self._warp is None:
            return (u - self._centre) / g.length_scale
        unit = (u - self._low) / self._width
        if self._warp_range is not None:
            return (warp_with_linear_tails(unit, *self._warp, *self._warp_range) - 0.5) / g.length_scale
        return (warp(unit, *self._warp) - 0.5) / g.length_scale

    def kernel_coordinates(self, u: FloatArray) -> FloatArray:
        """``(d, N, m)``: the rows of ``u`` ``(N, m)`` in the coordinates where the kernel of output j is
        ``exp(-||z - z'||^2 / 2)``. Monotone per input (warping is), so a box of commands maps to a box."""
        t = torch.as_tensor(np.asarray(u, dtype=np.float64), dtype=_DTYPE, device=self._device)
        out = np.zeros((self._d, t.shape[0], self._m))
        with torch.no_grad():
            for g in self._groups:
                out[g.outputs] = self._kernel_input(t, g).cpu().numpy()[None]
        return out

    def _set_kernel(self, ls: FloatArray, sigma: FloatArray, mean: FloatArray) -> None:
        """Install length-scales ``(d, m)``, regularisers ``(d,)`` and mean ``(d,)`` (no data change)."""
        self._length_scales = np.asarray(ls, dtype=np.float64)
        self._sigmas = np.asarray(sigma, dtype=np.float64)
        self._mean_np = np.asarray(mean, dtype=np.float64)
        self._mean = torch.as_tensor(self._mean_np, dtype=_DTYPE, device=self._device)
        self._group_keys = factor.group_outputs(self._length_scales, self._sigmas, self._d)
        self._perm = factor.output_order(self._group_keys, self._d, self._device)

    # ------------------------------------------------------------------ properties

    @property
    def n(self) -> int:
        """Number of data points the model holds."""
        return self._n

    @property
    def m(self) -> int:
        return self._m

    @property
    def d(self) -> int:
        return self._d

    @property
    def length_scales(self) -> FloatArray:
        """Length-scales ``(d, m)`` (row j: output j): u units, or warped units with input warping
        (see :meth:`kernel_coordinates` for distances in the kernel's own coordinates)."""
        return self._length_scales.copy()

    @property
    def sigmas(self) -> FloatArray:
        """Regularisers ``(d,)``."""
        return self._sigmas.copy()

    @property
    def mean_prior(self) -> FloatArray:
        """Constant mean prior ``(d,)`` in x units."""
        return self._mean_np.copy()

    # ------------------------------------------------------------------ data

    def _reset(self, capacity: int) -> None:
        """Forget all data; allocate empty buffers of ``capacity`` points."""
        dev = self._device
        self._n = 0
        self._version = 0
        self._prepared_version = -1
        self._U = torch.zeros(capacity, self._m, dtype=_DTYPE, device=dev)
        self._X = torch.zeros(capacity, self._d, dtype=_DTYPE, device=dev)
        self._groups: list[Group] = factor.new_groups(self._group_keys, capacity, self._m, dev)

    def _rebuild(self) -> None:
        """Rebuild every group (scaled data, Cholesky factor) for new kernel settings, keeping the data."""
        n = self._n
        self._groups = factor.new_groups(self._group_keys, self._U.shape[0], self._m, self._device)
        for g in self._groups:
            g.U_scaled[:n] = self._kernel_input(self._U[:n], g)
        if n:
            self._refactor()
        self._version += 1

    def _refactor(self) -> None:
        """Recompute every Cholesky factor from the data (removes drift; :func:`factor.refactor`)."""
        for g in self._groups:
            factor.refactor(g, self._n)

    def _grow(self) -> None:
        """Double the capacity of every buffer, keeping the data (deterministic in n)."""
        new = 2 * self._U.shape[0]
        self._U = factor.enlarged(self._U, (new, self._m))
        self._X = factor.enlarged(self._X, (new, self._d))
        for g in self._groups:
            factor.grow(g, new)

    # ------------------------------------------------------------------ hyperparameters from the data

    @property
    def fitted(self) -> Hyperparameters | None:
        """The latest marginal-likelihood fit (``None`` before the first refit or when settings are pinned)."""
        return self._autofit.fit

    @property
    def fit_history(self) -> FloatArray:
        """One row per refit: ``n, l_1..l_m, sigma, m_1..m_d, a_1..a_d (x units), log-likelihood, warp a_1..a_m,
        warp b_1..b_m`` (length-scales in units of each input's width, warped units with warping; a = b = 1: none)."""
        return self._autofit.history.copy()

    def _fit_data(self) -> tuple[FloatArray, FloatArray]:
        """What a refit is fitted on: the commands scaled to ``[0, 1]`` ``(n, m)`` and the outcomes ``(n, d)``."""
        n = self._n
        unit = ((self._U[:n] - self._low) / self._width).cpu().numpy()
        X = self._X[:n].cpu().numpy()
        return unit, X

    def _data_range(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Per input, the smallest and largest command of the data, in ``[0, 1]`` units ``((m,), (m,))``."""
        unit = (self._U[: self._n] - self._low) / self._width
        return unit.min(dim=0).values.clamp(0.0, 1.0), unit.max(dim=0).values.clamp(0.0, 1.0)

    def _install(self, fit: Hyperparameters) -> None:
        """Install a fit's kernel (and, unless pinned, its mean prior) and rebuild the factors."""
        mean = self._mean_np if self._pinned_mean else fit.mean
        if fit.warp_a is not None and fit.warp_b is not None:
            self._warp = (
                torch.as_tensor(np.log(fit.warp_a), dtype=_DTYPE, device=self._device),
                torch.as_tensor(np.log(fit.warp_b), dtype=_DTYPE, device=self._device),
            )
            length_scale = fit.length_scale  # in warped units ([0, 1] per input)
            # the range of the data the fit was made on: the first n rows, so a replay finds the same
            self._warp_range = self._data_range() if self._linear_tails else None
        else:
            self._warp = None
            self._warp_range = None
            length_scale = fit.length_scale * self._u_width  # fitted on commands scaled to [0, 1]
        self._set_kernel(np.tile(length_scale, (self._d, 1)), np.full(self._d, fit.sigma), mean)
        self._rebuild()

    # ------------------------------------------------------------------ adding data

    def fit(self, commands: FloatArray, outcomes: FloatArray) -> None:
        """Refit from scratch on ``commands`` ``(n, m)`` and ``outcomes`` ``(n, d)``.

        Implemented as replaying :meth:`add` row by row from an empty model, so that
        ``fit(U, X)`` is bit-identical to the same points added one at a time (including the
        periodic refactorisations at n = k, 2k, ... and, with ``'auto'`` settings, the
        marginal-likelihood refits at the counts of ``refit_at``).
        """
        self._replay(commands, outcomes, {})

    def _replay(self, commands: FloatArray, outcomes: FloatArray, stored_fits: dict[int, FloatArray]) -> None:
        U, X = as_data(commands, outcomes, self._m, self._d, self._device)
        self._autofit.restart(stored_fits)
        self._warp = None
        self._warp_range = None
        self._set_kernel(*self._initial_kernel)
        self._reset(_INITIAL_CAPACITY)
        try:
            for i in range(U.shape[0]):
                self._append(U[i], X[i])
        finally:
            self._autofit.end_replay()
        self._version += 1

    def add(self, u: FloatArray, x: FloatArray) -> None:
        """Add one data point ``u`` ``(m,)``, ``x`` ``(d,)`` with an O(n^2) bordered Cholesky update."""
        u_t, x_t = as_point(u, x, self._m, self._d, self._device)
        self._append(u_t, x_t)
        self._version += 1

    def _append(self, u: torch.Tensor, x: torch.Tensor) -> None:
        """Append one point and border the Cholesky factor of every group by one row (:func:`factor.border`).

        Every ``refactor_every``-th point the factors are recomputed from the data; with ``'auto'``
        settings the hyperparameters are refitted (or, replaying a saved state, re-installed) at
        the counts of ``refit_at``.
        """
        n = self._n
        if n == self._U.shape[0]:
            self._grow()
        self._U[n] = u
        self._X[n] = x
        for g in self._groups:
            factor.border(g, self._kernel_input(u, g), n)
        self._n = n + 1
        if self._n % self._refactor_every == 0:
            self._refactor()
        else:
            for g in self._groups:
                factor.commit_if_due(g, self._n)
        if self._n in self._autofit.refit_at:
            self._install(self._autofit.fit_at(self._n, self._fit_data))

    def cholesky_factor(self, output: int = 0) -> FloatArray:
        """The lower Cholesky factor ``(n, n)`` of ``G`` used for ``output`` (diagnostics, tests)."""
        for g in self._groups:
            if output in g.outputs:
                return g.L[: self._n, : self._n].detach().cpu().numpy().copy()
        raise IndexError(f"output {output} out of range for d = {self._d}")

    # ------------------------------------------------------------------ precomputation

    def prepare(self) -> None:
        """Precompute ``alpha = G^-1 (X - m)`` and ``B = G^-1 + sigma^2 G^-2`` (4.18, 4.20).

        With ``B`` the error scale is ``s^2 = k(u,u) - kappa^T B kappa``: one ``(N, n) x (n, n)``
        product per query instead of two. In ``"gp"`` mode ``B = G^-1`` (4.42). ``G^-1`` comes
        from the Cholesky factor (``cholesky_inverse``); ``B`` is symmetrised. Done once per
        change of data; the query methods call it when needed.
        """
        if self._prepared_version == self._version:
            return
        for g in self._groups:
            factor.prepare(g, self._n, self._X, self._mean, self._gp)
        self._prepared_version = self._version

    def loo_residuals(self) -> tuple[FloatArray, FloatArray]:
        """Leave-one-out residuals ``x_i - phi_-i(u_i)`` ``(n, d)`` and error scales ``s_-i(u_i)`` ``(n, d)``.

        ``x_i - phi_-i(u_i) = alpha_i / A_ii`` (closed form, R&W 2006 eq. 5.12), exact for every i at
        the cost of one ``n x n`` inverse (already computed by :meth:`prepare`).
        """
        self.prepare()
        return loo_residuals(self._groups, self._n, self._d)

    # ------------------------------------------------------------------ calibrated bound

    def calibrated_beta(self, coverage: float) -> FloatArray | None:
        """``beta`` ``(d,)`` chosen from the data so that the error estimate covers what it must.

        ``calibration = 'loo'``: :func:`~aiml_std.forward.calibration.loo_beta` (empirical, conformal-style,
        not the worst-case guarantee of Thm 4.16); ``'noise-aware'``: Fiedler, Scherer & Trimpe 2021
        (Thm 1), :func:`~aiml_std.forward.calibration.noise_aware_beta`. ``None`` below 10 points.
        """
        if self._n < MIN_CALIBRATION_POINTS:
            return None
        margin = self.config.beta_margin
        if self._noise_aware:
            self.prepare()
            norms = self.rkhs_norm()
            return noise_aware_beta(self._groups, self._n, self._X, self._mean, norms, margin, self.config.delta)
        resid, scale = self.loo_residuals()
        return loo_beta(resid, scale, coverage, margin)

    def calibrated_bound(self, coverage: float, max_floor: float) -> tuple[FloatArray, FloatArray] | None:
        """``(beta, floor)`` for the bound ``||beta * s + floor||``, ``floor_j <= max_floor`` (``method.bound_floor``).

        ``'loo'``: :func:`~aiml_std.forward.calibration.loo_beta_floor`; ``'noise-aware'`` has no floor (its
        ``beta`` already covers the noise). ``None`` while there are fewer than 10 points.
        """
        if self._n < MIN_CALIBRATION_POINTS:
            return None
        if self._noise_aware:
            beta = self.calibrated_beta(coverage)
            return None if beta is None else (beta, np.zeros(self._d))
        resid, scale = self.loo_residuals()
        return loo_beta_floor(resid, scale, coverage, self.config.beta_margin, max_floor)

    # ------------------------------------------------------------------ queries

    def _query(self, u: torch.Tensor, want_pred: bool, want_s: bool) -> tuple[torch.Tensor | None, torch.Tensor | None]:
        """``phi(u)`` and/or ``s(u)`` for ``(N, m)`` inputs, one kernel matrix per group."""
        if self._n == 0:
            return prior_query(u, self._mean, want_pred, want_s)
        self.prepare()
        return query_groups(self._groups, self._kernel_input, u, want_pred, want_s, self._gp, self._perm)

    def predict(self, u: torch.Tensor) -> torch.Tensor:
        """``phi(u) = (x - m)^T G^-1 kappa(u) + m`` (4.18): ``(N, m)`` -> ``(N, d)``; the mean prior if n = 0."""
        t, single = as_query(u, self._m, self._device)
        pred, _ = self._query(t, True, False)
        assert pred is not None
        return pred[0] if single else pred

    def error_scale(self, u: torch.Tensor) -> torch.Tensor:
        """``s_j(u)`` of (4.20) (or the GP std (4.42) in ``"gp"`` mode): ``(N, m)`` -> ``(N, d)``; 1 if n = 0.

        ``s^2 = 1 - kappa^T B kappa`` is clamped at 0 (rounding) and its square root has a
        finite gradient everywhere (floor 1e-30 on ``s^2``, so ``s >= 1e-15``).
        """
        t, single = as_query(u, self._m, self._device)
        _, s = self._query(t, False, True)
        assert s is not None
        return s[0] if single else s

    def predict_with_error_scale(self, u: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(phi(u), s(u))``, both ``(N, d)``, sharing the kernel matrix ``kappa(u)``."""
        t, single = as_query(u, self._m, self._device)
        pred, s = self._query(t, True, True)
        assert pred is not None and s is not None
        return (pred[0], s[0]) if single else (pred, s)

    def rkhs_norm(self) -> FloatArray:
        """``||phi_j||_H = sqrt((x_j - m_j)^T G^-1 K G^-1 (x_j - m_j))`` (4.16) per output, ``(d,)``."""
        if self._n == 0:
            return np.zeros(self._d)
        self.prepare()
        return factor.rkhs_norms(self._groups, self._n, self._d)

    # ------------------------------------------------------------------ state

    def state_dict(self) -> StateDict:
        """The data (``commands`` ``(n, m)``, ``outcomes`` ``(n, d)``) and the refits so far
        (``fit_history``, see :attr:`fit_history`); the rest is recomputed by replay."""
        return {
            "commands": self._U[: self._n].cpu().numpy().copy(),
            "outcomes": self._X[: self._n].cpu().numpy().copy(),
            "fit_history": self._autofit.history.copy(),
        }

    def load_state_dict(self, state: Mapping[str, np.ndarray]) -> None:
        """Rebuild from :meth:`state_dict` by replaying the adds: bit-identical to the original.

        The stored refits are re-installed at their n instead of being optimised again (same
        numbers, so the same factors, and no optimiser cost on resume).
        """
        commands, outcomes = state_data(state, self._m, self._d)
        self._replay(commands, outcomes, self._autofit.stored_fits(state))
