"""Holding a command until equilibrium: initial states, stiff integration, equilibrium detection, polish.

:func:`simulate` is the one entry point, a pure function of picklable inputs (used in-process and
by the worker pool of :class:`~.plant.SimArm`, and the hook for the reachable-set tools):

1. integrate ``dy/dt = f(y, u)`` (:mod:`.dynamics`) from ``start_state`` with a SciPy solver
   (default LSODA; see ``bench/sim_arm_solvers.py``), stepping the solver object directly and
   giving implicit methods the batched finite-difference Jacobian of :func:`.dynamics.jacobian`;
2. **equilibrium detection**: after every step check ``max|dq| < dq_tol`` and ``max|da/dt| < da_tol``
   (``da/dt`` from the solver's last ``f`` where it keeps one, Radau and the explicit methods; else
   the mean rate over the step, which costs no extra RHS call); once both have held at every step
   for ``hold`` simulated seconds the arm counts as settled (``max_step <= hold / 4`` by default, so
   a hold spans several checks); if ``max_time`` passes first, the **fixed-point test** decides
   (``fixed_point_at_timeout``, default on): Newton on the static equilibrium from the final state
   (:func:`stable_fixed_point`) once the joints alone have been still (``|dq| < dq_tol``) for ``hold``
   seconds; if it lands within :data:`POLISH_RADIUS_Q` of the joints on a fixed point whose
   linearisation is stable (every eigenvalue of the Jacobian with real part below :data:`STABILITY_MARGIN`), that fixed
   point is the outcome (the integrated state with ``polish=False``) and the result counts as
   settled (``fixed_point=True``).
   Why: most commands that miss the hold do so while the joints are already still, pinned at a
   joint limit or held by a muscle whose CE creeps at almost no force with a slack tendon, the
   activations drifting slowly with ``l_CE`` (measured on 3 sim-arm runs, 2026-12-21: all of 40
   such commands settled by 120 s, their hand within 0.55 mm of where it was at 6 s, and the fixed
   point equal to the 120 s equilibrium to better than 1e-4 mm; docs/sim-arm.md). A command still moving at
   ``max_time`` (the slowly decaying swing of a nearly relaxed arm: ``u = 0`` needs ~13 s) fails
   the test and stays unsettled;
3. **polish** (optional, default on): a settled state is still a little off the fixed point (a
   velocity of 1e-3 rad/s decays with time constants of ~0.1 s: ~1e-4 rad). Newton steps on the
   reduced static equilibrium (:mod:`.statics`) from there land on the exact equilibrium the
   trajectory converges to, so the outcome no longer depends on the start state, the solver or its
   tolerances (to ~1e-12). The result is kept only if Newton converges within
   :data:`POLISH_RADIUS_Q` and :data:`POLISH_RADIUS_LCE` of the integrated state; otherwise the
   integrated state is reported.

Cost (``bench/sim_arm_solvers.py``, 20 random commands, this 2-core machine under load): the
default LSODA at rtol 1e-6 needs ~300 steps, ~460 RHS calls (~80 us each, NumPy call overhead) and
~26 Jacobians (~180 us each) per equilibrium: 0.06-0.07 CPU seconds. Radau 0.14, BDF 0.08-0.10,
RK45 0.12, DOP853 0.14-0.17 s, all to the same equilibrium (the system is only mildly stiff).

Start states: :func:`.statics.initial_state` (``l_CE`` at force equilibrium for a posture, by
bracketing root search, spec §7) and :func:`rest_state`, the equilibrium under the thesis's ``u0``
reached from the posture :data:`REST_GUESS_DEG`, cached per parameter set.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Literal

import numpy as np
import scipy.integrate as si
from pydantic import BaseModel, ConfigDict, Field

from aiml.running.config import older_runs
from aiml_std.plants.sim_arm.dynamics import ACT, DQ, LCE, N_STATE, jacobian, rhs_single
from aiml_std.plants.sim_arm.params import ArmConstants, ArmParams, derive
from aiml_std.plants.sim_arm.skeleton import hand
from aiml_std.plants.sim_arm.statics import Command, initial_state, solve_static, state_from_static

#: The thesis's first command (6.1), in spec muscle order.
U0 = (0.22, 0.05, 0.12, 0.05, 0.15, 0.12)
#: Posture (deg) from which :func:`rest_state` settles under ``u0`` (near the spec §8 equilibrium).
REST_GUESS_DEG = (60.0, 80.0)
#: Newton polish: largest accepted move of the joint angles away from the integrated state (rad).
POLISH_RADIUS_Q = 0.02
#: Newton polish: largest accepted move of ``l_CE`` (in ``l_CE,opt``); large because a muscle with a slack
#: tendon still shortens slowly (at ~0 force) when the joints are already still: it is taut at the fixed point.
POLISH_RADIUS_LCE = 0.3
#: Fixed-point test at ``max_time``: largest accepted move of ``l_CE`` (in ``l_CE,opt``). Wider than the polish's:
#: a slack muscle creeps up to ~0.35 ``l_CE,opt`` at ~0 force while the joints stay within 0.015 rad (measured on the
#: commands of 3 sim-arm runs that missed the 6 s hold); the joint radius, which bounds the outcome, stays.
FIXED_POINT_RADIUS_LCE = 1.0
#: Fixed-point test: Newton iterations allowed (a creeping muscle's ``l_CE`` can take ~100 damped steps).
FIXED_POINT_MAX_ITER = 200
#: Fixed-point test: largest real part of the Jacobian's eigenvalues that counts as stable (1/s). A margin below 0
#: because the finite-difference Jacobian is one-sided at the force-velocity kink (v = 0) and a slack muscle's creep
#: mode is nearly neutral (-0.016 1/s on the test's command); the margin keeps the sign decision off rounding noise.
STABILITY_MARGIN = -1e-4
#: Newton polish: stop when the largest step (units of ``statics.X_SCALE``) is below this.
POLISH_TOL = 1e-13

Solver = Literal["Radau", "BDF", "LSODA", "RK45", "DOP853", "RK23"]
IMPLICIT = ("Radau", "BDF", "LSODA")


class SimSettings(BaseModel):
    """How a command is held until equilibrium (solver, tolerances, detection); all picklable plain data."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    solver: Solver = Field(
        "LSODA",
        description="SciPy solve_ivp method; the stiff ones (Radau, BDF, LSODA) get the "
        "batched finite-difference Jacobian; default chosen by bench/sim_arm_solvers.py",
    )
    rtol: float = Field(1e-6, gt=0, lt=1, description="relative tolerance of the solver (-)")
    atol: tuple[float, float, float, float] = Field(
        (1e-6, 1e-5, 1e-7, 1e-6),
        description="absolute tolerances of the state groups (q rad, dq rad/s, l_CE m, a -); with rtol 1e-6 they "
        "cost 20 % fewer RHS calls than 10x tighter ones, and the polish makes the outcome independent of them",
    )
    max_time: float = Field(
        6.0, gt=0, description="longest simulated hold (s); past it the fixed-point test decides, else unsettled"
    )
    hold: float = Field(0.2, gt=0, description="how long the thresholds must hold for equilibrium (simulated s)")
    dq_tol: float = Field(1e-3, gt=0, description="equilibrium threshold on every joint velocity |dq| (rad/s)")
    da_tol: float = Field(1e-3, gt=0, description="equilibrium threshold on every activation rate |da/dt| (1/s)")
    max_step: float | None = Field(None, gt=0, description="largest solver step (s); default hold / 4")
    polish: bool = Field(True, description="refine a settled state to the exact fixed point by Newton steps")
    fixed_point_at_timeout: bool = Field(
        True,
        description="when the hold is not complete at max_time, report the exact equilibrium if Newton from the "
        "final state finds a linearly stable fixed point within 0.02 rad of the joints (counts as settled; "
        "docs/sim-arm.md; held commands only, the closed-loop hold of hybrid control keeps the hold test alone); "
        "false: every such outcome is unsettled (the behaviour before 2026-12-21, and what a "
        "run file made before then resumes with)",
        json_schema_extra=older_runs(False),
    )
    record_trajectory: bool = Field(False, description="keep the states at every solver step")


@dataclass
class SimResult:
    """What :func:`simulate` returns.

    Attributes:
        y: final state ``(16,)`` (the polished equilibrium when settled and polished).
        y_integrated: the integrated final state ``(16,)`` before the polish.
        t: simulated time at the end (s): when equilibrium was detected, or ``max_time``.
        settled: whether the thresholds held for ``hold`` seconds before ``max_time``.
        t_settle: start of the final hold (s), the time from which the arm stayed still (nan if unsettled).
        polished: whether the Newton polish replaced the integrated state.
        fixed_point: whether the hold was incomplete at ``max_time`` and the fixed-point test made the
            outcome settled (``t_settle`` is then nan).
        n_steps, n_rhs, n_jac: solver statistics (steps taken; RHS and Jacobian evaluations).
        message: ``""``, or why the integration stopped early (solver failure).
        times, states: the trajectory ``(T,)``, ``(T, 16)`` when recorded (else ``None``).
    """

    y: np.ndarray
    y_integrated: np.ndarray
    t: float
    settled: bool
    t_settle: float = math.nan
    polished: bool = False
    fixed_point: bool = False
    n_steps: int = 0
    n_rhs: int = 0
    n_jac: int = 0
    message: str = ""
    times: np.ndarray | None = None
    states: np.ndarray | None = field(default=None, repr=False)

    @property
    def q(self) -> np.ndarray:
        return self.y[0:2]

    @property
    def l_ce(self) -> np.ndarray:
        return self.y[LCE]

    @property
    def a(self) -> np.ndarray:
        return self.y[ACT]


def hand_position(q: np.ndarray, params: ArmParams | ArmConstants | None = None) -> np.ndarray:
    """Hand position (m) ``(..., 2)`` of joint angles ``q`` ``(..., 2)`` (rad), spec §1."""
    return hand(derive(params), np.asarray(q, dtype=np.float64))


def _atol(settings: SimSettings) -> np.ndarray:
    q, dq, lce, a = settings.atol
    return np.array([q, q, dq, dq] + [lce] * 6 + [a] * 6)


@dataclass
class SettleDetector:
    """The equilibrium test of step 2 (module docstring): still for ``hold`` s of simulated time.

    Fed after every solver step; ``t_enter`` is when the arm last became still (``None`` while moving),
    ``t_joints_still`` when the joints alone last became still (``|dq| < dq_tol``; the fixed-point test
    asks for ``hold`` seconds of it, so that a swing passing its rest point is not taken for rest).
    """

    settings: SimSettings
    t_enter: float | None = None
    t_joints_still: float | None = None
    t_last: float = 0.0

    def still_long_enough(self, t: float, dq: np.ndarray, da: np.ndarray) -> bool:
        """Whether, with joint velocities ``dq`` and activation rates ``da`` at ``t``, the hold is complete."""
        s = self.settings
        self.t_last = t
        joints_still = bool(np.max(np.abs(dq)) < s.dq_tol)
        if not joints_still:
            self.t_joints_still = None
        elif self.t_joints_still is None:
            self.t_joints_still = t
        if not (joints_still and np.max(np.abs(da)) < s.da_tol):
            self.t_enter = None
        elif self.t_enter is None:
            self.t_enter = t
        elif t - self.t_enter >= s.hold:
            return True
        return False

    @property
    def joints_held_still(self) -> bool:
        """Whether the joints have been still (``|dq| < dq_tol``) for the last ``hold`` seconds."""
        return self.t_joints_still is not None and self.t_last - self.t_joints_still >= self.settings.hold


def polish(C: ArmConstants, y: np.ndarray, u: Command) -> np.ndarray | None:
    """The exact fixed point ``(16,)`` near the settled state ``y``, or ``None`` (see :mod:`.statics`).

    ``u`` is the held stimulation or, for a closed loop, the law ``u(l_CE)`` at rest (:mod:`.hold`).
    """
    return _newton_fixed_point(C, y, u, POLISH_RADIUS_LCE, max_iter=30)


def _newton_fixed_point(
    C: ArmConstants, y: np.ndarray, u: Command, radius_lce: float, max_iter: int
) -> np.ndarray | None:
    """The full state ``(16,)`` of the static equilibrium Newton reaches from ``y`` within the radii, or ``None``."""
    radius = np.concatenate(([POLISH_RADIUS_Q] * 2, radius_lce * C.l_opt))
    x = solve_static(C, np.concatenate((y[0:2], y[LCE])), u, tol=POLISH_TOL, max_iter=max_iter, radius=radius)
    return None if x is None else state_from_static(C, x, u)


def stable_fixed_point(C: ArmConstants, y: np.ndarray, u: np.ndarray) -> np.ndarray | None:
    """The stable fixed point ``(16,)`` the unsettled state ``y`` converges to, or ``None`` (module docstring, 2).

    Newton from ``y`` may move the joints at most :data:`POLISH_RADIUS_Q` and ``l_CE`` at most
    :data:`FIXED_POINT_RADIUS_LCE`; the fixed point counts only if every eigenvalue of the full Jacobian
    there has a real part below :data:`STABILITY_MARGIN` (an attractor, assumption 3.10), so a saddle is
    refused. :func:`simulate` calls it only once the joints have been still for ``hold`` seconds.
    """
    fixed = _newton_fixed_point(C, y, u, FIXED_POINT_RADIUS_LCE, FIXED_POINT_MAX_ITER)
    if fixed is None:
        return None
    stable = bool(np.max(np.linalg.eigvals(jacobian(C, fixed, u)).real) < STABILITY_MARGIN)
    return fixed if stable else None


def simulate(
    u: np.ndarray,
    start_state: np.ndarray,
    params: ArmParams | ArmConstants | None = None,
    settings: SimSettings | None = None,
) -> SimResult:
    """Hold stimulation ``u`` ``(6,)`` from ``start_state`` ``(16,)`` until equilibrium (see the module docstring)."""
    C = derive(params)
    s = settings or SimSettings()
    u = np.array(u, dtype=np.float64)
    y0 = np.array(start_state, dtype=np.float64)
    if u.shape != (6,) or y0.shape != (N_STATE,):
        raise ValueError(f"need u (6,) and a start state (16,), got {u.shape} and {y0.shape}")
    counts = {"rhs": 0, "jac": 0}

    def fun(t: float, y: np.ndarray) -> np.ndarray:
        counts["rhs"] += 1
        return rhs_single(C, y, u)

    def jac(t: float, y: np.ndarray) -> np.ndarray:
        counts["jac"] += 1
        return jacobian(C, y, u)

    options = {"rtol": s.rtol, "atol": _atol(s), "max_step": s.max_step or s.hold / 4}
    if s.solver in IMPLICIT:
        options["jac"] = jac
    solver = getattr(si, s.solver)(fun, 0.0, y0, s.max_time, **options)
    has_f = s.solver in ("Radau", "RK45", "DOP853", "RK23")  # solvers that keep f(t, y) of the last step
    times, states = ([0.0], [y0.copy()]) if s.record_trajectory else (None, None)
    detector = SettleDetector(s)
    settled, n_steps = False, 0
    t_prev, a_prev = 0.0, y0[ACT].copy()
    message = ""
    while solver.status == "running":
        message = solver.step() or ""
        n_steps += 1
        if solver.status == "failed":
            break
        t, y = solver.t, solver.y
        if states is not None:
            times.append(t)
            states.append(y.copy())
        # activation rate: exact where the solver has f, else the mean rate over the step (no extra RHS call)
        da = solver.f[ACT] if has_f else (y[ACT] - a_prev) / (t - t_prev)
        t_prev, a_prev = t, y[ACT].copy()
        if detector.still_long_enough(t, y[DQ], da):
            settled = True
            break
    t_enter = detector.t_enter
    y_end = np.array(solver.y, dtype=np.float64)
    result = SimResult(
        y=y_end,
        y_integrated=y_end.copy(),
        t=float(solver.t),
        settled=settled,
        t_settle=float(t_enter) if settled and t_enter is not None else math.nan,
        n_steps=n_steps,
        message=message if solver.status == "failed" else "",
    )
    if settled and s.polish:
        fixed = polish(C, y_end, u)
        if fixed is not None:
            result.y, result.polished = fixed, True
    elif not settled and s.fixed_point_at_timeout and detector.joints_held_still and np.all(np.isfinite(y_end)):
        fixed = stable_fixed_point(C, y_end, u)
        if fixed is not None:
            result.settled = result.fixed_point = True
            if s.polish:
                result.y, result.polished = fixed, True
    result.n_rhs, result.n_jac = counts["rhs"], counts["jac"]
    if states is not None:
        result.times, result.states = np.asarray(times), np.stack(states)
    return result


def simulate_many(
    commands: np.ndarray,
    start_state: np.ndarray,
    params: ArmParams | ArmConstants | None = None,
    settings: SimSettings | None = None,
) -> list[SimResult]:
    """:func:`simulate` for each row of ``commands`` ``(N, 6)``, each from ``start_state`` (a pool's work unit)."""
    return [simulate(u, start_state, params, settings) for u in np.asarray(commands, dtype=np.float64)]


@lru_cache(maxsize=16)
def _rest_cached(params_json: str, u_json: str) -> np.ndarray:
    params = ArmParams.model_validate_json(params_json)
    u = np.asarray(json.loads(u_json), dtype=np.float64)
    start = initial_state(np.radians(REST_GUESS_DEG), u, params)
    res = simulate(u, start, params, SimSettings(max_time=30.0, dq_tol=1e-6, da_tol=1e-6))
    if not res.settled:
        raise RuntimeError(f"sim-arm: the arm does not settle under {u.tolist()} (rest state)")
    res.y.setflags(write=False)
    return res.y


def rest_state(params: ArmParams | None = None, u: tuple[float, ...] = U0) -> np.ndarray:
    """The fixed rest state ``(16,)``: the (polished) equilibrium under ``u`` (default the thesis's ``u0``).

    Cached per parameter set; the returned array is read-only (copy it before changing it).
    """
    return _rest_cached((params or ArmParams()).model_dump_json(), json.dumps([float(v) for v in u]))
