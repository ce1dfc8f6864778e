"""Kernel hyperparameters from the data: type-II maximum likelihood with ARD length-scales.

The thesis tunes the length-scale ``l``, the regulariser ``sigma`` and the mean prior by hand
(6.1). That does not transfer between plants: on a muscle arm whose activation saturates early
the map ``u -> x`` is much rougher along some inputs than along others, and one hand-picked
``l`` is too long for the rough inputs (the bound fails) or too short for the smooth ones
(exploration crawls). Here they are chosen by maximising the Gaussian-process marginal
likelihood (Rasmussen & Williams 2006, eq. 5.8) of the data under the model

    x_j = m_j + a_j f_j(u) + noise,   f_j ~ GP(0, k_l),   cov = a_j^2 (K_l + sigma^2 I)

with one set of per-input (ARD) length-scales ``l`` and one ratio ``sigma^2`` (noise to
signal variance) shared by all outputs, so that all outputs share one kernel matrix and one
Cholesky factor, as in the krr model. For fixed ``(l, sigma)`` the mean ``m_j`` (generalised
least squares) and the amplitude ``a_j^2 = r_j^T G^-1 r_j / n`` have closed forms and are
profiled out; what remains is maximised over ``log l`` and ``log sigma`` by L-BFGS-B with box
bounds (so that a fit can neither collapse to white noise nor to a constant), plus a weak
log-normal prior on each ``l`` (MAP-II) that matters only for the first few dozen points.

Everything is float64 and deterministic for given data and start point: the optimiser is
started from the previous fit (warm start) and from one fixed default, and the better of the
two is kept.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from scipy.optimize import minimize

__all__ = [
    "FitSettings",
    "Hyperparameters",
    "fit_from_row",
    "fit_hyperparameters",
    "fit_to_row",
    "history_width",
    "profiled_log_likelihood",
    "warp_with_linear_tails",
]

_DTYPE = torch.float64


@dataclass(frozen=True)
class Hyperparameters:
    """A fitted kernel: per-input length-scales, regulariser, and per-output mean and amplitude.

    Attributes:
        length_scale: ``(m,)`` in u units.
        sigma: the regulariser of ``G = K + sigma^2 I`` (dimensionless, as in (4.12)).
        mean: ``(d,)`` constant mean prior ``m_j`` in x units (4.17).
        amplitude: ``(d,)`` signal standard deviation ``a_j`` in x units; ``a_j sigma`` is the
            fitted outcome-noise standard deviation.
        log_likelihood: the maximised (profiled, penalised) log marginal likelihood per point.
        warp_a, warp_b: ``(m,)`` Kumaraswamy input warping (:func:`warp`), or ``None`` (no warping);
            the length-scales are then in warped units (``[0, 1]`` per input).
    """

    length_scale: np.ndarray
    sigma: float
    mean: np.ndarray
    amplitude: np.ndarray
    log_likelihood: float
    warp_a: np.ndarray | None = None
    warp_b: np.ndarray | None = None

    @property
    def noise_std(self) -> np.ndarray:
        """Fitted outcome-noise standard deviation ``a_j sigma`` per output ``(d,)``, x units."""
        return self.amplitude * self.sigma


def history_width(m: int, d: int) -> int:
    """Columns of a :func:`fit_to_row` row for ``m`` inputs and ``d`` outputs."""
    return 3 + 3 * m + 2 * d


def fit_to_row(n: int, fit: Hyperparameters, m: int) -> np.ndarray:
    """One row of the krr model's ``fit_history``: ``n, l (m), sigma, mean (d), amplitude (d),
    log-likelihood, warp a (m), warp b (m)`` (``a = b = 1`` without warping)."""
    ones = np.ones(m)
    a = ones if fit.warp_a is None else fit.warp_a
    b = ones if fit.warp_b is None else fit.warp_b
    return np.concatenate([[n], fit.length_scale, [fit.sigma], fit.mean, fit.amplitude, [fit.log_likelihood], a, b])


def fit_from_row(row: np.ndarray, m: int, d: int, warped: bool) -> Hyperparameters:
    """The fit stored in a :func:`fit_to_row` row (its warping only if ``warped``)."""
    tail = 3 + m + 2 * d
    return Hyperparameters(
        length_scale=row[1 : 1 + m].copy(),
        sigma=float(row[1 + m]),
        mean=row[2 + m : 2 + m + d].copy(),
        amplitude=row[2 + m + d : 2 + m + 2 * d].copy(),
        log_likelihood=float(row[tail - 1]),
        warp_a=row[tail : tail + m].copy() if warped else None,
        warp_b=row[tail + m : tail + 2 * m].copy() if warped else None,
    )


@dataclass(frozen=True)
class FitSettings:
    """Bounds and prior of the fit, in u units (length-scales) and dimensionless (sigma)."""

    length_scale_bounds: tuple[float, float] = (0.02, 5.0)
    sigma_bounds: tuple[float, float] = (1e-3, 1.0)
    prior_length_scale: float = 0.3  # centre of the log-normal prior on each l (u units)
    prior_log_std: float = 1.5  # its standard deviation in log l (weak: a factor e^1.5 ~ 4.5)
    max_iterations: int = 200
    warping: bool = False  # also fit a Kumaraswamy warping per input (commands scaled to [0, 1])
    warp_bounds: tuple[float, float] = (0.1, 10.0)  # range of the warping exponents a, b
    warp_prior_log_std: float = 1.0  # log-normal prior on a, b, centred on the identity (a = b = 1)
    max_points: int = 400  # fit on at most this many points (an even stride through the data)


#: commands are clamped to [WARP_EPS, 1 - WARP_EPS] before warping (finite gradients at the faces of U).
WARP_EPS = 1e-4


def warp(u: torch.Tensor, log_a: torch.Tensor, log_b: torch.Tensor) -> torch.Tensor:
    """Kumaraswamy input warping ``w(u) = 1 - (1 - u^a)^b`` per input, ``u`` in ``[0, 1]`` (Snoek et al. 2014).

    A monotone map of ``[0, 1]`` onto itself: ``a < 1`` stretches small commands (a response that is
    steep near 0), ``b > 1`` compresses large ones (a response that saturates). ``a = b = 1`` is the
    identity. The kernel is then stationary in ``w(u)``, not in ``u``.
    """
    uc = u.clamp(WARP_EPS, 1.0 - WARP_EPS)
    return 1.0 - (1.0 - uc ** torch.exp(log_a)) ** torch.exp(log_b)


def warp_with_linear_tails(
    u: torch.Tensor, log_a: torch.Tensor, log_b: torch.Tensor, low: torch.Tensor, high: torch.Tensor
) -> torch.Tensor:
    """:func:`warp` inside ``[low, high]`` per input (the range of the data it was fitted on), continued
    outside with the chord slope ``(w(high) - w(low)) / (high - low)``.

    A warping fitted to commands that all lie below 0.2 says nothing about 0.2 to 1, yet its curvature
    goes on there: stretching the unexplored range to tens of length-scales (the explorers never get
    there) or compressing it to a point (the model claims it knows it). Beyond the data this keeps
    the average sensitivity the data showed instead. Continuous, monotone, differentiable except at
    ``low`` and ``high``; on an input whose data do not vary (``high - low < 1e-9``) the slope is 1.
    """
    inside = u.clamp(low, high)
    w_low, w_high = warp(low, log_a, log_b), warp(high, log_a, log_b)
    span = high - low
    slope = torch.where(span > 1e-9, (w_high - w_low) / span.clamp(min=1e-9), torch.ones_like(span))
    return warp(inside, log_a, log_b) + slope * (u - inside)


def profiled_log_likelihood(
    U: torch.Tensor,
    X: torch.Tensor,
    log_l: torch.Tensor,
    log_sigma: torch.Tensor,
    log_a: torch.Tensor | None = None,
    log_b: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Log marginal likelihood summed over outputs, with ``m_j`` and ``a_j`` profiled out.

    Returns ``(log_lik, mean (d,), amplitude^2 (d,))``. With ``G = K_l + sigma^2 I``,
    ``m_j = 1^T G^-1 x_j / 1^T G^-1 1``, ``r_j = x_j - m_j``, ``a_j^2 = r_j^T G^-1 r_j / n``:
    ``log L = sum_j [-n/2 log(2 pi a_j^2) - n/2 - 1/2 log|G|]``.
    """
    n, d = X.shape
    if log_a is not None and log_b is not None:
        U = warp(U, log_a, log_b)
    Z = U / torch.exp(log_l)
    sq = (Z * Z).sum(1)
    dist2 = (sq[:, None] + sq[None, :] - 2.0 * Z @ Z.T).clamp(min=0.0)
    G = torch.exp(-0.5 * dist2) + (torch.exp(2.0 * log_sigma) + 0.0) * torch.eye(n, dtype=_DTYPE)
    L = torch.linalg.cholesky(G)
    ones = torch.ones(n, 1, dtype=_DTYPE)
    rhs = torch.cat([ones, X], dim=1)
    sol = torch.cholesky_solve(rhs, L)  # G^-1 [1, X]
    mean = (sol[:, 1:].sum(0)) / sol[:, 0].sum()
    R = X - mean
    quad = (R * torch.cholesky_solve(R, L)).sum(0)  # r_j^T G^-1 r_j
    amp2 = quad / n
    logdet = 2.0 * torch.log(torch.diagonal(L)).sum()
    log_lik = (-0.5 * n * (torch.log(2 * math.pi * amp2) + 1.0)).sum() - 0.5 * d * logdet
    return log_lik, mean.detach(), amp2.detach()


def _split(theta: torch.Tensor, m: int, warping: bool):
    """``theta`` = ``[log l (m), (log a (m), log b (m)), log sigma]``."""
    if warping:
        return theta[:m], theta[-1], theta[m : 2 * m], theta[2 * m : 3 * m]
    return theta[:m], theta[-1], None, None


def _objective_factory(U: torch.Tensor, X: torch.Tensor, settings: FitSettings):
    n, d = X.shape
    m = U.shape[1]
    mu = math.log(settings.prior_length_scale)

    def objective(theta: np.ndarray) -> tuple[float, np.ndarray]:
        t = torch.as_tensor(theta, dtype=_DTYPE).requires_grad_(True)
        log_l, log_sigma, log_a, log_b = _split(t, m, settings.warping)
        try:
            log_lik, _, _ = profiled_log_likelihood(U, X, log_l, log_sigma, log_a, log_b)
        except torch.linalg.LinAlgError:
            return 1e30, np.zeros_like(theta)
        prior = -0.5 * (((log_l - mu) / settings.prior_log_std) ** 2).sum()
        if log_a is not None and log_b is not None:
            prior = prior - 0.5 * ((log_a**2).sum() + (log_b**2).sum()) / settings.warp_prior_log_std**2
        loss = -(log_lik + prior) / (n * d)  # per point and output: a well-scaled objective
        loss.backward()
        assert t.grad is not None
        return float(loss.detach()), t.grad.numpy().copy()

    return objective


def fit_hyperparameters(
    commands: np.ndarray,
    outcomes: np.ndarray,
    start: Hyperparameters | None = None,
    settings: FitSettings | None = None,
) -> Hyperparameters:
    """MAP-II fit of ``(l, sigma)`` (and the warping) with profiled ``m``, ``a`` on ``commands`` ``(n, m)``.

    ``start`` is the previous fit (warm start); fixed default starts (every ``l`` at the prior's
    centre, ``sigma`` at its lower bound x 10, and with warping the identity and a warping that
    stretches small commands, ``a = 0.4``) are always tried too and the best optimum is kept, so a
    refit cannot get stuck at a stale optimum. With warping the commands must be scaled to
    ``[0, 1]``; without, any scaling works (the kernel is translation invariant). Beyond
    ``settings.max_points`` points the fit uses an even stride through the data.
    """
    settings = settings or FitSettings()
    commands = np.asarray(commands, dtype=np.float64)
    outcomes = np.asarray(outcomes, dtype=np.float64)
    if len(commands) > settings.max_points:
        stride = np.linspace(0, len(commands) - 1, settings.max_points).round().astype(int)
        commands, outcomes = commands[stride], outcomes[stride]
    U = torch.as_tensor(commands)
    X = torch.as_tensor(outcomes)
    m = U.shape[1]
    lo_l, hi_l = (math.log(v) for v in settings.length_scale_bounds)
    lo_s, hi_s = (math.log(v) for v in settings.sigma_bounds)
    lo_w, hi_w = (math.log(v) for v in settings.warp_bounds)
    warp_bounds = [(lo_w, hi_w)] * (2 * m) if settings.warping else []
    bounds = [(lo_l, hi_l)] * m + warp_bounds + [(lo_s, hi_s)]
    log_l0 = np.full(m, math.log(settings.prior_length_scale))
    log_s0 = [min(lo_s + math.log(10.0), hi_s)]
    starts = [np.concatenate([log_l0, np.zeros(2 * m) if settings.warping else [], log_s0])]
    if settings.warping:
        starts.append(np.concatenate([log_l0, np.full(m, math.log(0.4)), np.zeros(m), log_s0]))
    if start is not None:
        warm_warp = (
            [np.log(start.warp_a), np.log(start.warp_b)]
            if settings.warping and start.warp_a is not None and start.warp_b is not None
            else ([np.zeros(m), np.zeros(m)] if settings.warping else [])
        )
        warm = np.concatenate([np.log(start.length_scale), *warm_warp, [math.log(start.sigma)]])
        starts.insert(0, np.clip(warm, [b[0] for b in bounds], [b[1] for b in bounds]))
    objective = _objective_factory(U, X, settings)
    best_theta, best_value = starts[0], math.inf
    for theta0 in starts:
        result = minimize(
            objective,
            theta0,
            jac=True,
            method="L-BFGS-B",
            bounds=bounds,
            options={"maxiter": settings.max_iterations},
        )
        if np.isfinite(result.fun) and result.fun < best_value:
            best_theta, best_value = np.asarray(result.x, dtype=np.float64), float(result.fun)
    log_l, log_sigma, log_a, log_b = _split(torch.as_tensor(best_theta), m, settings.warping)
    with torch.no_grad():
        _, mean, amp2 = profiled_log_likelihood(U, X, log_l, log_sigma, log_a, log_b)
    return Hyperparameters(
        length_scale=np.exp(log_l.numpy()),
        sigma=float(np.exp(float(log_sigma))),
        mean=mean.numpy().copy(),
        amplitude=np.sqrt(amp2.numpy()),
        log_likelihood=-best_value,
        warp_a=None if log_a is None else np.exp(log_a.numpy()),
        warp_b=None if log_b is None else np.exp(log_b.numpy()),
    )
