"""Hybrid control inside the ODE: a feed-forward stimulation plus lambda feedback on ``l_CE`` (thesis 3.11, 6.5).

The stimulation the muscles receive at state ``y`` is

    u(y) = clip(u_ff + K_p L_opt^-1 (l_CE - lambda*) - K_d dl_CE/dt, 0, 1)        (6.5)

with ``u_ff`` the static open-loop command (``pi(x)``), ``lambda*`` the target contractile-element
lengths (``Lambda(pi(x))``, 5.104), ``L_opt = diag(l_CE,opt)`` (3.11's normalisation), diagonal gains
``K_p`` (-) and ``K_d`` (s/m), and ``dl_CE/dt`` the contraction velocity the muscle model computes from
the same state (positive = lengthening; the sign of the ``K_d`` term is the thesis's). An external
force ``F`` (N) at the hand adds ``J(q)^T F`` to the joint torques (a disturbance, e.g. a push).

:func:`rhs` is :func:`.dynamics.rhs` with ``u`` replaced by ``u(y)``: the feedback closes inside the
right-hand side, so the stiff solver sees one autonomous ODE (no sampling delay). It accepts leading
batch axes like :func:`.dynamics.rhs`, so :func:`jacobian` evaluates the 16 forward differences in one
call. At a fixed point ``dl_CE = 0``, so the law is a function of ``l_CE`` alone there
(:meth:`Feedback.at_rest`), which the Newton polish of :mod:`.statics` takes as its command.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from aiml_std.plants.sim_arm.activation import clamped_activation_rate
from aiml_std.plants.sim_arm.dynamics import DQ, LCE, N_STATE, Q, fd_steps, forces
from aiml_std.plants.sim_arm.params import ArmConstants
from aiml_std.plants.sim_arm.skeleton import accelerations, hand_jacobian, limit_torque


@dataclass(frozen=True)
class Feedback:
    """The law (6.5): ``u_ff``, ``lam`` (m), ``kp`` (-), ``kd`` (s/m), each ``(6,)``; ``inv_l_opt`` ``(6,)`` (1/m)."""

    u_ff: np.ndarray
    lam: np.ndarray
    kp: np.ndarray
    kd: np.ndarray
    inv_l_opt: np.ndarray

    @classmethod
    def of(
        cls, C: ArmConstants, u_ff: np.ndarray, lam: np.ndarray | None, kp: float | np.ndarray, kd: float | np.ndarray
    ) -> Feedback:
        """The law for arm ``C``; ``lam=None`` (or zero gains) is the open-loop hold of ``u_ff``."""
        u = np.asarray(u_ff, dtype=np.float64)
        kp_, kd_ = (np.broadcast_to(np.asarray(k, dtype=np.float64), (6,)).copy() for k in (kp, kd))
        if lam is None:
            kp_[:], kd_[:] = 0.0, 0.0
        target = np.zeros(6) if lam is None else np.asarray(lam, dtype=np.float64)
        return cls(u, target, kp_, kd_, np.asarray(C.inv_l_opt, dtype=np.float64))

    def command(self, l_ce: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``u`` ``(..., 6)`` at ``l_CE`` (m) and ``dl_CE/dt`` (m/s) ``(..., 6)``: (6.5), clipped to ``[0, 1]``."""
        u = self.u_ff + self.kp * self.inv_l_opt * (l_ce - self.lam) - self.kd * v
        return np.minimum(np.maximum(u, 0.0), 1.0)

    def at_rest(self, l_ce: np.ndarray) -> np.ndarray:
        """The law at a fixed point (``dl_CE = 0``), a :data:`.statics.Command` for the polish."""
        return self.command(l_ce, np.zeros_like(l_ce))


def rhs(C: ArmConstants, y: np.ndarray, law: Feedback, force: np.ndarray | None = None) -> np.ndarray:
    """``dy/dt`` ``(..., 16)`` at states ``y`` ``(..., 16)`` under the law, with an optional hand force ``(2,)`` (N)."""
    q, dq, l_ce = y[..., Q], y[..., DQ], y[..., LCE]
    a = np.minimum(np.maximum(y[..., 10:16], C.a_low), C.a_high)
    m = forces(C, y)
    F, v = m["F_mtu"], m["v"]
    tau = np.stack((-(F @ C.a1s), np.sum(m["r_e"] * F, axis=-1)), axis=-1) + limit_torque(C, q, dq)
    if force is not None:
        tau = tau + np.einsum("...ij,i->...j", hand_jacobian(C, q), force)
    ddq = accelerations(C, q, dq, tau)
    da = clamped_activation_rate(C, a, law.command(l_ce, v), l_ce, v)
    return np.concatenate((dq, ddq, v, da), axis=-1)


def jacobian(C: ArmConstants, y: np.ndarray, law: Feedback, force: np.ndarray | None = None) -> np.ndarray:
    """``df/dy`` ``(16, 16)`` at ``y`` ``(16,)`` by forward differences, in one batched :func:`rhs` call."""
    h = fd_steps(y)
    Y = np.tile(y, (N_STATE + 1, 1))
    idx = np.arange(N_STATE)
    Y[idx, idx] += h
    F = rhs(C, Y, law, force)
    return (F[:-1] - F[-1]).T / h
