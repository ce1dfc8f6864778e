"""Static equilibria of the arm: consistent initial states, the exact fixed point, joint stiffness.

At a fixed point of the ODE (``dq = 0``, ``ddq = 0``, ``dl_CE = 0``, ``da = 0``) the SDE carries no
force and the activation sits at its steady state, so the 16 equations reduce to 8 smooth ones in
``x = (q, l_CE)`` (spec §2.2 with ``v = w = 0``, §3, §6):

    F_SEE(l_MTU(q) - l_CE) = a_ss(u, l_CE) F_max F_isom(l_CE) + F_PEE(l_CE)      (6, force balance)
    R(q) F_SEE + tau_lim(q, 0) = G(q)                                            (2, torque balance)

Newton's method is applied to this reduced system and not to ``f(y) = 0``: ``f`` has a kink exactly
at every equilibrium (the force-velocity relation switches from the concentric to the eccentric
branch at ``v = 0``, with slopes differing by the factor ``S_e``), which slows Newton on ``f`` to a
crawl, while the reduced system is smooth there. Its torque-balance Jacobian also gives the static
joint stiffness (:func:`joint_stiffness`).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.optimize import brentq

from aiml_std.plants.sim_arm.activation import steady_activation
from aiml_std.plants.sim_arm.muscle import see_force, static_ce_force
from aiml_std.plants.sim_arm.params import ArmConstants, ArmParams, derive
from aiml_std.plants.sim_arm.skeleton import gravity_torque, limit_torque, moment_arms, mtu_lengths

#: Scale of the unknowns ``(q rad, l_CE m)`` for steps and convergence tests.
X_SCALE = np.array([1.0, 1.0] + [0.1] * 6)
X_SCALE.setflags(write=False)

#: A stimulation ``(6,)``, or a law ``u(l_CE)`` ``(..., 6) -> (..., 6)`` of it at rest: the feedback of
#: :mod:`.feedback` is a function of ``l_CE`` at a fixed point (``dl_CE = 0`` there).
Command = np.ndarray | Callable[[np.ndarray], np.ndarray]


def equilibrium_lce(q: np.ndarray, u: np.ndarray, params: ArmParams | ArmConstants | None = None) -> np.ndarray:
    """``l_CE`` ``(6,)`` (m) at force equilibrium for posture ``q`` ``(2,)`` and stimulation ``u`` ``(6,)`` (spec §7).

    Per muscle, Brent's bracketing method on ``F_SEE(l_MTU - l) - a_ss(u, l) F_max F_isom(l) - F_PEE(l)``
    over ``[1e-3 l_MTU, l_MTU - l_SEE,0]``: positive at the left end (the SEE pulls, the CE is nearly
    forceless), negative at the right end (slack SEE). Where the MTU is shorter than ``l_SEE,0`` plus
    the left end there is no equilibrium with a taut tendon, and the left end is returned.
    """
    C = derive(params)
    l_mtu = mtu_lengths(C, np.asarray(q, dtype=np.float64))
    u = np.asarray(u, dtype=np.float64)
    out = np.empty(6)
    for i in range(6):  # initialisation only, not in the RHS

        def balance(lce: float, i: int = i) -> float:
            ll = np.full(6, lce)
            a = steady_activation(C, u, ll)
            return float(see_force(C, l_mtu[i] - ll)[i] - static_ce_force(C, ll, a)[i])

        lo, hi = 1e-3 * l_mtu[i], l_mtu[i] - C.l_see0[i]
        if hi <= lo or balance(lo) <= 0.0:
            out[i] = lo
        else:
            out[i] = brentq(balance, lo, hi, xtol=1e-15, rtol=4 * np.finfo(float).eps, maxiter=200)
    return out


def initial_state(
    q: np.ndarray, u: np.ndarray, params: ArmParams | ArmConstants | None = None, dq: np.ndarray | None = None
) -> np.ndarray:
    """A consistent state ``(16,)``: posture ``q``, velocities ``dq`` (default 0), ``l_CE`` at force equilibrium,
    ``a = a_ss``."""
    C = derive(params)
    q = np.asarray(q, dtype=np.float64)
    u = np.asarray(u, dtype=np.float64)
    l_ce = equilibrium_lce(q, u, C)
    a = steady_activation(C, u, l_ce)
    return np.concatenate((q, np.zeros(2) if dq is None else np.asarray(dq, dtype=np.float64), l_ce, a))


def static_residual(C: ArmConstants, x: np.ndarray, u: Command, torque: np.ndarray | None = None) -> np.ndarray:
    """Residual ``(..., 8)`` of the reduced equilibrium at ``x = (q, l_CE)`` ``(..., 8)``: forces / F_max, torques.

    ``u`` is a stimulation or a law ``u(l_CE)`` (:data:`Command`); ``torque`` ``(2,)`` is an extra
    external joint torque (N m), used to measure stiffness.
    """
    q, l_ce = x[..., 0:2], x[..., 2:8]
    F_see = see_force(C, np.abs(mtu_lengths(C, q) - l_ce))
    a = steady_activation(C, u(l_ce) if callable(u) else u, l_ce)
    force = (F_see - static_ce_force(C, l_ce, a)) / C.F_max
    R = moment_arms(C, q)
    tau = np.einsum("...ji,...i->...j", R, F_see) + limit_torque(C, q, np.zeros_like(q)) - gravity_torque(C, q)
    if torque is not None:
        tau = tau + torque
    return np.concatenate((force, tau), axis=-1)


def static_jacobian(C: ArmConstants, x: np.ndarray, u: Command, torque: np.ndarray | None = None) -> np.ndarray:
    """``d residual / dx`` ``(8, 8)`` by central differences, all 16 points in one batched call."""
    h = np.cbrt(np.finfo(np.float64).eps) * np.maximum(np.abs(x), X_SCALE)
    X = np.tile(x, (16, 1))
    idx = np.arange(8)
    X[idx, idx] += h
    X[idx + 8, idx] -= h
    R = static_residual(C, X, u, torque)
    return (R[:8] - R[8:]).T / (2.0 * h)


def solve_static(
    C: ArmConstants,
    x0: np.ndarray,
    u: Command,
    torque: np.ndarray | None = None,
    tol: float = 1e-13,
    max_iter: int = 30,
    radius: np.ndarray | float = np.inf,
) -> np.ndarray | None:
    """The reduced equilibrium ``x = (q, l_CE)`` near ``x0`` by damped Newton, or ``None`` if it fails.

    Converged when the largest step (in units of :data:`X_SCALE`) is below ``tol``; abandoned when
    some ``|x_j - x0_j|`` exceeds ``radius`` (``(8,)`` or a scalar; rad and m) or after ``max_iter``
    iterations.
    """
    x = np.array(x0, dtype=np.float64)
    r = static_residual(C, x, u, torque)
    for _ in range(max_iter):
        try:
            step = np.linalg.solve(static_jacobian(C, x, u, torque), -r)
        except np.linalg.LinAlgError:
            return None
        norm = float(np.sum(r * r))
        lam = 1.0
        for _ in range(20):  # backtracking: accept the first step that lowers |r|
            new = x + lam * step
            r_new = static_residual(C, new, u, torque)
            if np.all(np.isfinite(r_new)) and float(np.sum(r_new * r_new)) <= norm:
                break
            lam *= 0.5
        moved = float(np.max(np.abs(new - x) / X_SCALE))
        x, r = new, r_new
        if not np.all(np.isfinite(x)) or np.any(np.abs(x - x0) > radius):
            return None
        if moved < tol:
            return x
    return None


def state_from_static(C: ArmConstants, x: np.ndarray, u: Command) -> np.ndarray:
    """The full state ``(16,)`` of a reduced equilibrium ``x = (q, l_CE)``: ``dq = 0``, ``a = a_ss(u, l_CE)``."""
    l_ce = x[2:8]
    return np.concatenate((x[0:2], np.zeros(2), l_ce, steady_activation(C, u(l_ce) if callable(u) else u, l_ce)))


def joint_stiffness(C: ArmConstants, y: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Static joint stiffness ``K = -d tau_net / dq`` ``(2, 2)`` (N m/rad) at an equilibrium state ``y`` ``(16,)``.

    The muscles re-equilibrate (``l_CE`` follows ``q`` at constant ``u``, ``a = a_ss``): with the reduced
    Jacobian ``J = [[A, B], [Cq, D]]`` (force rows, torque rows; ``q``, ``l_CE`` columns) the torque
    response is the Schur complement ``Cq - D A^-1 B`` (net torque per rad), and ``K`` is its negative.
    Includes gravity and joint-limit springs (this is the stiffness a small external torque feels).
    """
    x = np.concatenate((y[0:2], y[4:10]))
    J = static_jacobian(C, x, u)
    A, B, Cq, D = J[:6, 2:], J[:6, :2], J[6:, :2], J[6:, 2:]
    return -(Cq - D @ np.linalg.solve(A, B))
