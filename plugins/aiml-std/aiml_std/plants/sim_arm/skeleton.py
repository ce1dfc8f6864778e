"""Geometry and rigid-body mechanics of the arm: MTU lengths, moment arms, double pendulum, hand (spec §1, §5, §6).

Angles (spec §1): ``phi_s`` shoulder anteversion from the arm hanging down, ``phi_e`` elbow flexion
(0 = extended), both positive in the same rotational sense; ``x`` forward, ``y`` up, shoulder at 0.

- MTU lengths ``l_i = a0_i + a1s_i (phi_s - pi/2) + a1e_i phi_e + a2e_i phi_e^2`` and moment arms
  ``R_ji = -dl_i/dq_j`` (spec §5, variant C by default), so ``tau = R F`` and ``dl/dt = -R^T dq``.
- Euler-Lagrange for the planar double pendulum with gravity (spec §6.2):
  ``M(q) ddq + C(q, dq) + G(q) = R F + tau_lim``.
- Joint limits: linear damped springs outside the range (spec §6.3).
- The hand's Jacobian ``J(q)``, for external forces at the hand (``tau = J^T F``).

All functions accept leading batch axes (``q`` is ``(..., 2)``); scalar formulas for the 2x2 mass
matrix avoid small-matrix NumPy overhead.
"""

from __future__ import annotations

import numpy as np

from aiml_std.plants.sim_arm.params import ArmConstants


def mtu_lengths(C: ArmConstants, q: np.ndarray) -> np.ndarray:
    """``l_MTU(q)`` (m) ``(..., 6)`` for joint angles ``q`` ``(..., 2)`` (rad)."""
    s = q[..., 0:1] - C.offset
    e = q[..., 1:2]
    return C.a0 + C.a1s * s + (C.a1e + C.a2e * e) * e


def moment_arms(C: ArmConstants, q: np.ndarray) -> np.ndarray:
    """``R(q)`` (m) ``(..., 2, 6)``: ``R_si = -a1s_i``, ``R_ei = -(a1e_i + 2 a2e_i phi_e)``."""
    e = q[..., 1:2]
    r_s = np.broadcast_to(-C.a1s, (*e.shape[:-1], 6))
    r_e = -(C.a1e + 2.0 * C.a2e * e)
    return np.stack((r_s, r_e), axis=-2)


def hand(C: ArmConstants, q: np.ndarray) -> np.ndarray:
    """Hand position (m) ``(..., 2)``: ``x = L1 sin phi_s + L2 sin(phi_s + phi_e)``, ``y = -L1 cos phi_s - ..`` (§1)."""
    s, se = q[..., 0], q[..., 0] + q[..., 1]
    return np.stack((C.L1 * np.sin(s) + C.L2 * np.sin(se), -C.L1 * np.cos(s) - C.L2 * np.cos(se)), axis=-1)


def hand_jacobian(C: ArmConstants, q: np.ndarray) -> np.ndarray:
    """``J(q) = d hand / dq`` (m/rad) ``(..., 2, 2)``, rows ``(x, y)``, columns ``(phi_s, phi_e)``.

    A force ``F`` (N) ``(..., 2)`` at the hand acts on the joints as the torque ``J(q)^T F`` (N m).
    """
    s, se = q[..., 0], q[..., 0] + q[..., 1]
    c1, c2 = C.L1 * np.cos(s), C.L2 * np.cos(se)
    s1, s2 = C.L1 * np.sin(s), C.L2 * np.sin(se)
    return np.stack((np.stack((c1 + c2, c2), axis=-1), np.stack((s1 + s2, s2), axis=-1)), axis=-2)


def gravity_torque(C: ArmConstants, q: np.ndarray) -> np.ndarray:
    """``G(q)`` (N m) ``(..., 2)``: ``G1 = g[(m1 c1 + m2 L1) sin phi_s + m2 c2 sin(phi_s + phi_e)]``, ``G2 = ...``."""
    s, se = q[..., 0], q[..., 0] + q[..., 1]
    g2 = C.g2 * np.sin(se)
    return np.stack((C.g1 * np.sin(s) + g2, g2), axis=-1)


def limit_torque(C: ArmConstants, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
    """``tau_lim`` (N m) ``(..., 2)``: ``-k (q - limit) - d dq`` outside ``[low, high]``, else 0 (spec §6.3)."""
    below = q < C.q_low
    above = q > C.q_high
    pen = np.where(below, q - C.q_low, np.where(above, q - C.q_high, 0.0))
    tau = np.where(below | above, -C.k_lim * pen - C.d_lim * dq, 0.0)
    if C.one_sided:
        tau = np.where(below, np.maximum(tau, 0.0), np.where(above, np.minimum(tau, 0.0), tau))
    return tau


def accelerations(C: ArmConstants, q: np.ndarray, dq: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """``ddq = M(q)^-1 (tau - C(q, dq) - G(q))`` (rad/s^2) ``(..., 2)``, ``tau`` the muscle + limit torque."""
    s, e = q[..., 0], q[..., 1]
    ds, de = dq[..., 0], dq[..., 1]
    ce, se_ = np.cos(e), np.sin(e)
    m11 = C.alpha + 2.0 * C.beta * ce
    m12 = C.delta + C.beta * ce
    m22 = C.delta
    h = C.beta * se_
    g_se = C.g2 * np.sin(s + e)
    r1 = tau[..., 0] + h * (2.0 * ds * de + de * de) - (C.g1 * np.sin(s) + g_se)
    r2 = tau[..., 1] - h * ds * ds - g_se
    det = m11 * m22 - m12 * m12
    return np.stack(((m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det), axis=-1)
