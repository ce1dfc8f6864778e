"""Holding a command under hybrid control (6.5), with an optional force pulse at the hand.

The closed-loop counterpart of :func:`.simulate.simulate`: the same solver, tolerances, equilibrium
test and Newton polish, on the right-hand side of :mod:`.feedback`.

- The force pulse switches the ODE on and off, so the time axis is cut at the pulse's start and end
  and each piece is integrated by its own solver: no step straddles a jump of the right-hand side.
- The equilibrium test (``max|dq| < dq_tol`` and ``max|da/dt| < da_tol`` for ``hold`` simulated
  seconds, ``da/dt`` as the mean rate over each step) runs only after the pulse has ended; past
  ``pulse end + max_time`` the result is unsettled.
- The motion is sampled every ``sample_dt`` seconds from the solver's dense output (uniform in time,
  for deviations, recovery times and velocity profiles), with the final integrated state appended.
- A settled state is polished to the exact fixed point of the closed loop: at rest ``dl_CE = 0``,
  so the law is ``u(l_CE)`` and the reduced static equations of :mod:`.statics` take it as command.
  When ``lambda*`` is the open-loop equilibrium's ``l_CE`` the feedback vanishes there, and the
  closed loop ends exactly where the open-loop hold of ``u_ff`` does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.integrate as si

from aiml_std.plants.sim_arm.dynamics import ACT, DQ, LCE, forces
from aiml_std.plants.sim_arm.feedback import Feedback, jacobian, rhs
from aiml_std.plants.sim_arm.params import ArmConstants, ArmParams, derive
from aiml_std.plants.sim_arm.simulate import IMPLICIT, SettleDetector, SimSettings, _atol, polish

#: Default sampling interval of the recorded motion (s).
SAMPLE_DT = 0.005


@dataclass(frozen=True)
class Pulse:
    """An external force ``force`` ``(2,)`` (N, hand frame x forward, y up) from ``start`` for ``duration`` s."""

    force: np.ndarray
    start: float
    duration: float

    @property
    def end(self) -> float:
        return self.start + self.duration


@dataclass
class HoldResult:
    """What :func:`hold` returns.

    Attributes:
        t: sample times ``(T,)`` (s) from 0 (every ``sample_dt``, then the end time).
        states: the states ``(T, 16)`` at those times (integrated, not polished).
        u: the stimulation ``(T, 6)`` the law gave at those states.
        y: the final state ``(16,)``: the polished fixed point when settled and polished.
        settled: whether the equilibrium test held after the pulse, before ``pulse end + max_time``.
        polished: whether the Newton polish replaced the integrated final state.
        n_steps: solver steps over all pieces.
        message: ``""``, or why a solver stopped early.
    """

    t: np.ndarray
    states: np.ndarray
    u: np.ndarray
    y: np.ndarray
    settled: bool
    polished: bool = False
    n_steps: int = 0
    message: str = ""

    @property
    def time(self) -> float:
        return float(self.t[-1])


def _pieces(pulse: Pulse | None, t_limit: float) -> list[tuple[float, float, np.ndarray | None]]:
    """``(t0, t1, force)`` pieces of ``[0, t_limit]`` with a constant right-hand side each."""
    if pulse is None or pulse.duration <= 0.0 or not np.any(pulse.force):
        return [(0.0, t_limit, None)]
    cuts = [
        (0.0, pulse.start, None),
        (pulse.start, pulse.end, np.asarray(pulse.force, float)),
        (pulse.end, t_limit, None),
    ]
    return [piece for piece in cuts if piece[1] > piece[0]]


def hold(
    law: Feedback,
    start_state: np.ndarray,
    params: ArmParams | ArmConstants | None = None,
    settings: SimSettings | None = None,
    pulse: Pulse | None = None,
    sample_dt: float = SAMPLE_DT,
) -> HoldResult:
    """Hold ``law`` from ``start_state`` ``(16,)`` (at ``t = 0``) until the closed loop settles after ``pulse``."""
    C = derive(params)
    s = settings or SimSettings()
    y = np.array(start_state, dtype=np.float64)
    pulse_end = pulse.end if pulse is not None else 0.0
    t_limit = pulse_end + s.max_time
    times, states = [0.0], [y.copy()]
    next_sample = 1
    settled, n_steps, message = False, 0, ""
    for t0, t1, force in _pieces(pulse, t_limit):
        options = {"rtol": s.rtol, "atol": _atol(s), "max_step": s.max_step or s.hold / 4}
        if s.solver in IMPLICIT:
            options["jac"] = lambda t, z, f=force: jacobian(C, z, law, f)
        solver = getattr(si, s.solver)(lambda t, z, f=force: rhs(C, z, law, f), t0, y, t1, **options)
        detect = t0 >= pulse_end
        detector = SettleDetector(s)
        t_prev, a_prev = t0, y[ACT].copy()
        while solver.status == "running":
            message = solver.step() or ""
            n_steps += 1
            if solver.status == "failed":
                break
            t, y = solver.t, np.array(solver.y)
            grid = np.arange(next_sample, math.floor(t / sample_dt + 1e-9) + 1) * sample_dt
            if grid.size:
                dense = solver.dense_output()
                times.extend(grid.tolist())
                states.extend(np.asarray(dense(grid)).T)
                next_sample += grid.size
            da = (y[ACT] - a_prev) / (t - t_prev)
            t_prev, a_prev = t, y[ACT].copy()
            if not detect:
                continue
            if detector.still_long_enough(t, y[DQ], da):
                settled = True
                break
        if solver.status == "failed" or settled:
            break
    if times[-1] < t_prev:
        times.append(t_prev)
        states.append(y.copy())
    result_states = np.stack(states)
    velocity = forces(C, result_states)["v"]
    result = HoldResult(
        t=np.asarray(times),
        states=result_states,
        u=law.command(result_states[:, LCE], velocity),
        y=y.copy(),
        settled=settled,
        n_steps=n_steps,
        message=message if message and not settled else "",
    )
    if settled and s.polish:
        fixed = polish(C, y, law.at_rest)
        if fixed is not None:
            result.y, result.polished = fixed, True
    return result
