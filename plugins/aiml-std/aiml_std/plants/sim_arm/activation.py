"""Hatze (1977) activation dynamics written in the activation ``a`` itself (spec §3).

Hatze's model with the free Ca2+ concentration ``gamma``::

    dgamma/dt = m (u - gamma),   a = (q0 + (rho gamma)^nu) / (1 + (rho gamma)^nu),
    rho(l_CE) = c eta (k - 1) l_rel / (k - l_rel),   l_rel = l_CE / l_CE,opt

The thesis's state holds ``a``, so we integrate the equivalent ODE in ``a`` (spec §3, from
``x = (rho gamma)^nu = (a - q0) / (1 - a)``)::

    da/dt = nu m / (1 - q0) [rho u (1 - a)^(1 + 1/nu) (a - q0)^(1 - 1/nu) - (1 - a)(a - q0)]
          + nu (1 - a)(a - q0) / (1 - q0) * (dl_CE/dt / l_CE,opt) * k / (l_rel (k - l_rel))

The second line is ``nu (1 - a)(a - q0)/(1 - q0) * rho'/rho``; it makes the ODE identical to the
``gamma`` form (the spec's recommendation, ``ActivationParams.full_ode``). Guards (spec §3 notes):
``a`` is clamped to ``[q0 + eps, 1 - eps]`` and ``l_rel`` to ``[l_rel_min, l_rel_max]`` wherever it
enters ``rho`` and ``1/l_rel``. Sources: constants and ``rho`` from the Haeufle repository
(``init_muscle_force_equilib_with_Hatze_ActDyn.m`` @ c25e600), Kistemaker et al. (2006).
"""

from __future__ import annotations

import numpy as np

from aiml_std.plants.sim_arm.params import ArmConstants


def _guard(C: ArmConstants, l_rel: np.ndarray) -> np.ndarray:
    return np.minimum(np.maximum(l_rel, C.l_rel_min), C.l_rel_max)


def rho(C: ArmConstants, l_rel: np.ndarray) -> np.ndarray:
    """``rho(l_rel) = c eta (k - 1) l_rel / (k - l_rel)`` (-), with the ``l_rel`` guard."""
    lr = _guard(C, l_rel)
    return C.rho_scale * lr / (C.k_act - lr)


def steady_activation(C: ArmConstants, u: np.ndarray, l_ce: np.ndarray) -> np.ndarray:
    """``a_ss = (q0 + (rho u)^nu) / (1 + (rho u)^nu)``: the fixed point for constant ``u``, ``l_CE`` (``gamma = u``)."""
    x = (rho(C, l_ce * C.inv_l_opt) * u) ** C.nu_act
    return np.minimum(np.maximum((C.q0 + x) / (1.0 + x), C.a_low), C.a_high)


def activation_rate(C: ArmConstants, a: np.ndarray, u: np.ndarray, l_ce: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``da/dt`` (1/s) at activation ``a`` (clamped), stimulation ``u``, ``l_CE`` (m) and ``v = dl_CE/dt`` (m/s)."""
    return clamped_activation_rate(C, np.minimum(np.maximum(a, C.a_low), C.a_high), u, l_ce, v)


def clamped_activation_rate(
    C: ArmConstants, a: np.ndarray, u: np.ndarray, l_ce: np.ndarray, v: np.ndarray
) -> np.ndarray:
    """:func:`activation_rate` for an ``a`` already clamped to ``[q0 + eps, 1 - eps]`` (the RHS's hot path)."""
    nu, k = C.nu_act, C.k_act
    lr = _guard(C, l_ce * C.inv_l_opt)
    k_lr = k - lr
    one, act = 1.0 - a, a - C.q0
    prod = one * act
    scale = nu / (1.0 - C.q0)
    rate = ((C.rho_scale * C.m_act * scale) * lr / k_lr * u) * one ** (1.0 + 1.0 / nu) * act ** (1.0 - 1.0 / nu)
    rate = rate - (scale * C.m_act) * prod
    if C.full_ode:
        rate = rate + (scale * k) * prod * (v * C.inv_l_opt) / (lr * k_lr)
    return rate
