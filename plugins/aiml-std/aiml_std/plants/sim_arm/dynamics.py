"""The assembled ODE ``dy/dt = f(y, u)`` of the arm and its Jacobian (spec §7).

State ``y = (phi_s, phi_e, dphi_s, dphi_e, l_CE,1..6, a_1..6)`` (16,), in rad, rad/s, m and -.
Evaluation order (spec §7):

1. ``l_MTU(q)``, ``R(q)``, ``dl_MTU = -R^T dq`` (spec §5);
2. per muscle ``dl_CE`` and ``F_MTU`` from the MTU (spec §2.2);
3. ``da/dt`` from Hatze with that ``dl_CE`` (spec §3);
4. ``tau = R F_MTU + tau_lim``; ``ddq = M^-1 (tau - C - G)`` (spec §6);
5. ``dy = (dq, ddq, dl_CE, da)``.

:func:`rhs` accepts leading batch axes (``y`` ``(..., 16)``), so :func:`jacobian` evaluates the 16
forward-difference columns plus the base point in **one** vectorised call (17 states cost about as
much as one: the RHS is dominated by NumPy call overhead, not arithmetic). The Jacobian is dense
(``q`` reaches every muscle through ``l_MTU``), so a sparsity pattern would not save evaluations.
"""

from __future__ import annotations

import math

import numpy as np

from aiml_std.plants.sim_arm.activation import clamped_activation_rate
from aiml_std.plants.sim_arm.muscle import contraction, mtu
from aiml_std.plants.sim_arm.params import ArmConstants
from aiml_std.plants.sim_arm.skeleton import accelerations, limit_torque

N_STATE = 16
Q, DQ, LCE, ACT = slice(0, 2), slice(2, 4), slice(4, 10), slice(10, 16)

#: Typical magnitude of each state component (rad, rad/s, m, -): floors of the finite-difference steps.
TYPICAL = np.array([1.0, 1.0, 1.0, 1.0] + [0.1] * 6 + [1.0] * 6)
TYPICAL.setflags(write=False)


def forces(C: ArmConstants, y: np.ndarray) -> dict[str, np.ndarray]:
    """Muscle quantities at states ``y`` ``(..., 16)``: ``l_mtu``, ``dl_mtu``, ``r_e`` (elbow moment arms) and
    the outputs of :func:`.muscle.contraction` (``v`` = dl_CE/dt, ``F_mtu``, ...), each ``(..., 6)``."""
    q, dq, l_ce = y[..., Q], y[..., DQ], y[..., LCE]
    a = np.minimum(np.maximum(y[..., ACT], C.a_low), C.a_high)  # the guard of spec §3, also for the CE
    e = q[..., 1:2]
    r_e = -(C.a1e + 2.0 * C.a2e * e)  # elbow moment arms (..., 6); the shoulder ones are -a1s
    l_mtu = C.a0 + C.a1s * (q[..., 0:1] - C.offset) + (C.a1e + C.a2e * e) * e
    dl_mtu = C.a1s * dq[..., 0:1] - r_e * dq[..., 1:2]
    out = contraction(C, l_mtu, dl_mtu, l_ce, a)
    out.update(l_mtu=l_mtu, dl_mtu=dl_mtu, r_e=r_e)
    return out


def rhs(C: ArmConstants, y: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``dy/dt`` ``(..., 16)`` at states ``y`` ``(..., 16)`` under stimulation ``u`` ``(6,)`` (batched form)."""
    q, dq, l_ce = y[..., Q], y[..., DQ], y[..., LCE]
    a = np.minimum(np.maximum(y[..., ACT], C.a_low), C.a_high)
    m = forces(C, y)
    F, v = m["F_mtu"], m["v"]
    tau = np.stack((-(F @ C.a1s), np.sum(m["r_e"] * F, axis=-1)), axis=-1) + limit_torque(C, q, dq)
    ddq = accelerations(C, q, dq, tau)
    da = clamped_activation_rate(C, a, u, l_ce, v)
    return np.concatenate((dq, ddq, v, da), axis=-1)


def rhs_single(C: ArmConstants, y: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``dy/dt`` ``(16,)`` for one state ``y`` ``(16,)``: the same equations as :func:`rhs`, the solver's hot path.

    The muscles are the same vectorised NumPy code; the 2-joint mechanics (spec §6.2) use Python
    float arithmetic, which beats NumPy calls on 0-d arrays by an order of magnitude.
    """
    s, e, ds, de = y[:4].tolist()
    l_ce = y[LCE]
    a = np.minimum(np.maximum(y[ACT], C.a_low), C.a_high)
    r_e = C.n_a1e + C.n_2a2e * e
    l_mtu = C.a0 + C.a1s * (s - C.offset) + (C.a1e + C.a2e * e) * e
    w = C.a1s * ds - r_e * de
    v, F = mtu(C, l_mtu, w, l_ce, a)[:2]
    tau_s = -float(F @ C.a1s)
    tau_e = float(F @ r_e)
    # joint limits (spec §6.3)
    for j, (qj, dqj) in enumerate(((s, ds), (e, de))):
        lo, hi = C.q_low_f[j], C.q_high_f[j]
        if qj < lo or qj > hi:
            t = -C.k_lim_f[j] * (qj - (lo if qj < lo else hi)) - C.d_lim_f[j] * dqj
            if C.one_sided:
                t = max(t, 0.0) if qj < lo else min(t, 0.0)
            if j == 0:
                tau_s += t
            else:
                tau_e += t
    # double pendulum (spec §6.2)
    ce, se = math.cos(e), math.sin(e)
    m11 = C.alpha + 2.0 * C.beta * ce
    m12 = C.delta + C.beta * ce
    m22 = C.delta
    h = C.beta * se
    g_se = C.g2 * math.sin(s + e)
    r1 = tau_s + h * (2.0 * ds * de + de * de) - (C.g1 * math.sin(s) + g_se)
    r2 = tau_e - h * ds * ds - g_se
    det = m11 * m22 - m12 * m12
    out = np.empty(N_STATE)
    out[0], out[1] = ds, de
    out[2] = (m22 * r1 - m12 * r2) / det
    out[3] = (m11 * r2 - m12 * r1) / det
    out[LCE] = v
    out[ACT] = clamped_activation_rate(C, a, u, l_ce, v)
    return out


def fd_steps(y: np.ndarray) -> np.ndarray:
    """Forward-difference steps ``(16,)``: ``sqrt(eps) max(|y_j|, typical_j)``, exactly representable."""
    h = np.sqrt(np.finfo(np.float64).eps) * np.maximum(np.abs(y), TYPICAL)
    return (y + h) - y


def jacobian(C: ArmConstants, y: np.ndarray, u: np.ndarray, f0: np.ndarray | None = None) -> np.ndarray:
    """``df/dy`` ``(16, 16)`` at ``y`` ``(16,)`` by forward differences, all columns in one batched RHS call."""
    h = fd_steps(y)
    Y = np.tile(y, (N_STATE + 1 if f0 is None else N_STATE, 1))
    idx = np.arange(N_STATE)
    Y[idx, idx] += h
    F = rhs(C, Y, u)
    if f0 is None:
        f0, F = F[-1], F[:-1]
    return (F - f0).T / h
