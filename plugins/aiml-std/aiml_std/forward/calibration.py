"""``beta`` for the error bound ``|x - phi(u)| <= beta s(u)`` chosen from the data (thesis 4.16, 4.19, 5.71).

Two calibrations of ``method.beta = 'auto'`` (``forward.calibration``):

- ``'loo'`` (:func:`loo_residuals`, :func:`loo_beta`): the leave-one-out residuals
  ``x_i - phi_-i(u_i) = alpha_i / A_ii`` (closed form, Rasmussen & Williams 2006 eq. 5.12, with
  ``A = G^-1``) normalised by their error scales ``s_-i(u_i)``; per output a quantile of these
  ratios gives the shape, scaled so that the *joint* condition of (5.71) holds at the same share
  of the points. An empirical (conformal-style) calibration, not the worst-case guarantee of
  Thm 4.16. With a floor (:func:`loo_beta_floor`, ``method.bound_floor > 0``) the bound is
  ``||beta * s + f||``: a per-output floor ``f_j <= max_floor`` chosen with ``beta_j``.
- ``'noise-aware'`` (:func:`noise_aware_beta`): the bound for noisy observations of Fiedler,
  Scherer & Trimpe 2021 (Thm 1), ``beta_j = B_j + a_j sqrt(ln det(I + K / sigma^2) + 2 ln(1/delta))``
  with ``B_j = beta_margin ||phi_j||_H`` (4.16), used with the GP error scale (4.42).

Functions of the groups' prepared state (:func:`aiml_std.forward.factor.prepare`) and arrays;
the model decides when there are enough points to calibrate on.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from aiml.types import FloatArray
from aiml_std.forward.factor import Group

__all__ = [
    "FLOOR_QUANTILES",
    "MIN_CALIBRATION_POINTS",
    "loo_beta",
    "loo_beta_floor",
    "loo_residuals",
    "noise_aware_beta",
]

#: fewest data points from which calibrated_beta gives a value.
MIN_CALIBRATION_POINTS = 10

#: quantiles of ``|r_.j|`` tried as the floor ``f_j`` (with 0 and ``max_floor``) by :func:`loo_beta_floor`.
FLOOR_QUANTILES = (0.1, 0.25, 0.5, 0.75, 0.9)


def loo_residuals(groups: list[Group], n: int, d: int) -> tuple[FloatArray, FloatArray]:
    """Leave-one-out residuals ``x_i - phi_-i(u_i)`` ``(n, d)`` and error scales ``s_-i(u_i)`` ``(n, d)``.

    ``x_i - phi_-i(u_i) = alpha_i / A_ii`` (closed form, R&W 2006 eq. 5.12), exact for every i at
    the cost of one ``n x n`` inverse (already computed by :func:`~aiml_std.forward.factor.prepare`).
    """
    resid = np.zeros((n, d))
    scale = np.zeros((n, d))
    for g in groups:
        if n == 0:
            break
        assert g.alpha is not None and g.loo_s2 is not None
        assert g.ginv_diag is not None
        resid[:, g.outputs] = (g.alpha / g.ginv_diag[:, None]).cpu().numpy()
        scale[:, g.outputs] = torch.sqrt(g.loo_s2).cpu().numpy()[:, None]
    return resid, scale


def loo_beta(resid: FloatArray, scale: FloatArray, coverage: float, margin: float) -> FloatArray:
    """``beta`` ``(d,)`` from leave-one-out residuals and scales ``(n, d)`` (``calibration = 'loo'``).

    Per output the ``coverage``-quantile ``q_j`` of ``|x_ij - phi_-i,j(u_i)| / s_-i,j(u_i)`` gives the
    shape; it is scaled by the factor that makes the joint condition of (5.71),
    ``||x_i - phi_-i(u_i)|| <= sqrt(sum_j beta_j^2 s_-i,j^2)``, hold at the same share of the points,
    then by ``margin``. An empirical (conformal-style) calibration: it estimates the share of new
    commands, distributed like the data, whose error the bound covers; it is not the worst-case
    guarantee of Thm 4.16.
    """
    ratios = np.abs(resid) / scale
    shape = np.quantile(ratios, coverage, axis=0)
    shape = np.maximum(shape, 1e-6 * max(float(shape.max()), 1e-12))
    joint = np.linalg.norm(resid, axis=1) / np.sqrt(((shape * scale) ** 2).sum(1))
    factor = float(np.quantile(joint, coverage))
    return margin * factor * shape


def loo_beta_floor(
    resid: FloatArray, scale: FloatArray, coverage: float, margin: float, max_floor: float
) -> tuple[FloatArray, FloatArray]:
    """``(beta, floor)`` ``(d,)`` each for the bound ``||beta * s + floor||``, from leave-one-out residuals.

    Where outcomes jitter by a little at nearly equal commands, the ratios ``|r_ij| / s_ij`` of
    :func:`loo_beta` are largest at the points with the smallest ``s`` (a tiny ``s`` divides a
    jitter-sized residual), and ``beta`` grows everywhere to cover them. Here, per output, each
    candidate floor ``f`` (0 and the :data:`FLOOR_QUANTILES` of ``|r_.j|``, at most the median and
    at most ``max_floor``) gets the shape ``b(f)``, the ``coverage``-quantile of
    ``max(|r_ij| - f, 0) / s_ij``, and the pair of the smallest mean bound ``mean_i(b s_ij + f)`` over
    the data is kept. A floor of at most the median leaves at least half of the residuals to
    determine ``b``, so the bound keeps growing with ``s`` away from the data (a floor alone would
    trust the forward model's extrapolation). Then the whole bound is scaled by the factor ``t``,
    the ``coverage``-quantile of ``||r_i|| / ||b * s_i + f||`` (the joint condition of (5.71)), and by
    ``margin``. Where ``margin t f`` would exceed ``max_floor`` the floors are shrunk and the
    pair recomputed, so the floor never exceeds ``max_floor`` (the core passes a share of ``c``).
    With ``max_floor = 0`` this is :func:`loo_beta`. Empirical, like :func:`loo_beta`.
    """
    d = resid.shape[1]
    if max_floor <= 0:
        return loo_beta(resid, scale, coverage, margin), np.zeros(d)
    abs_r = np.abs(resid)
    cap = np.minimum(np.median(abs_r, axis=0), max_floor / margin)  # (d,)
    norm_r = np.linalg.norm(resid, axis=1)
    for _ in range(20):  # each pass shrinks the caps; usually one pass is enough
        shape, floor = np.zeros(d), np.zeros(d)
        for j in range(d):  # d outputs (2-3), each vectorised over the points and the candidate floors
            quantiles = np.quantile(abs_r[:, j], FLOOR_QUANTILES)
            candidates = np.unique(np.concatenate([[0.0, cap[j]], quantiles[quantiles < cap[j]]]))
            excess = np.maximum(abs_r[:, j][None, :] - candidates[:, None], 0.0) / scale[:, j][None, :]
            b = np.quantile(excess, coverage, axis=1)  # (F,)
            best = int(np.argmin(b * scale[:, j].mean() + candidates))
            shape[j], floor[j] = b[best], candidates[best]
        shape = np.maximum(shape, 1e-6 * max(float(shape.max()), 1e-12))
        factor = margin * float(np.quantile(norm_r / np.linalg.norm(shape * scale + floor, axis=1), coverage))
        if factor * floor.max() <= max_floor * (1 + 1e-12):
            return factor * shape, factor * floor
        cap = np.minimum(cap, 0.999 * max_floor / factor)
    return loo_beta(resid, scale, coverage, margin), np.zeros(d)


def noise_aware_beta(
    groups: list[Group],
    n: int,
    X: torch.Tensor,
    mean: torch.Tensor,
    norms: FloatArray,
    margin: float,
    delta: float,
) -> FloatArray:
    """``beta_j = margin ||phi_j||_H + a_j sqrt(ln det(I + K / sigma^2) + 2 ln(1/delta))`` ``(d,)``.

    Fiedler, Scherer & Trimpe 2021, Thm 1, with ``lambda = sigma^2`` and ``R / sqrt(lambda) = a_j``,
    the amplitude ``a_j^2 = r_j^T G^-1 r_j / n`` fitted from the residuals ``r_j = x_j - m_j``;
    ``norms`` ``(d,)`` are the RKHS norms (4.16). Used with the GP error scale (4.42): valid with
    probability ``1 - delta`` over sub-Gaussian noise of level ``a_j sigma`` if
    ``||phi_hat_j - m_j||_H <= B_j = margin ||phi_j||_H``. ``X`` ``(cap, d)`` and ``mean`` ``(d,)`` are
    the model's outcomes and mean prior; the groups must be prepared.
    """
    beta = np.zeros(len(norms))
    for g in groups:
        assert g.factor is not None and g.alpha is not None
        logdet = 2.0 * float(torch.log(g.factor.diagonal()).sum()) - n * math.log(g.sigma2)
        resid = X[:n, g.outputs] - mean[g.outputs]
        amplitude = torch.sqrt((resid * g.alpha).sum(0) / n).cpu().numpy()
        radius = math.sqrt(max(logdet, 0.0) + 2.0 * math.log(1.0 / delta))
        beta[g.outputs] = margin * norms[g.outputs] + amplitude * radius
    return beta
