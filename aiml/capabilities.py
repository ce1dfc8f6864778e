"""The optional capabilities: runtime-checkable protocols a plugin may implement beyond its role's contract.

Implement one and aiml uses it; leave it out and the feature is off or asks for the input
instead (docs/plugins.md, "Optional capabilities and what they enable"). Plant capabilities
first, then forward-model ones, then explorer ones. All are importable from :mod:`aiml.protocols` as well.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from aiml.types import Box, FloatArray, Trajectory

if TYPE_CHECKING:
    import torch

    from aiml.protocols import ExplorationContext, InverseModel

StateDict = dict[str, np.ndarray]

__all__ = [
    "CalibratesBound",
    "CalibratesBoundFloor",
    "EstimatesReachableSet",
    "HasConnectionOptions",
    "HasExperimentDefaults",
    "HasKernelCoordinates",
    "HasState",
    "HasTargets",
    "HasTaskParameters",
    "KnowsTrueReachableSet",
    "MeasuresStiffness",
    "RecordsTrajectories",
    "ReportsDiagnostics",
    "SimulatesFeedback",
]


@runtime_checkable
class KnowsTrueReachableSet(Protocol):
    """Optional plant capability: the true reachable set ``X`` (for oracles and metrics)."""

    def true_reachable(self, x: FloatArray) -> np.ndarray:
        """Boolean mask ``(N,)``: which rows of ``x`` ``(N, d)`` lie in ``X``."""
        ...

    def distance_to_reachable(self, x: FloatArray) -> FloatArray:
        """Distance ``(N,)`` from each row of ``x`` to ``X`` (0 inside), an upper bound."""
        ...


@runtime_checkable
class RecordsTrajectories(Protocol):
    """Optional plant capability: the motion between equilibria, for the reaching experiments (6.5, 6.6)."""

    def trajectory(self, u: FloatArray, start: FloatArray) -> Trajectory:
        """Bring the plant to the equilibrium of command ``start`` ``(m,)``, then switch to ``u`` ``(m,)``.

        Returns the motion after the switch until the new equilibrium (or the plant's time limit).
        Does not change where the next :meth:`Plant.apply` starts.
        """
        ...


@runtime_checkable
class SimulatesFeedback(Protocol):
    """Optional plant capability: hybrid control, a held command plus feedback on internal lengths (3.11, 6.5).

    The plant holds ``u(t) = clip(u + K_p L^-1 (l(t) - lambda*) - K_d dl/dt, limits)`` with the
    feedback closed inside its own dynamics, where ``l`` are internal lengths, one per input (sim-arm:
    the contractile-element lengths, m) and ``L`` their reference lengths (sim-arm: ``l_CE,opt``).
    ``lengths_extra`` names the :attr:`Outcome.extras` entry ``(m,)`` in which :meth:`Plant.apply`
    reports those lengths at equilibrium: the run file keeps it per row, and ``aiml experiment
    hybrid`` learns ``Lambda: U -> l`` from it (5.102-5.104). Used by ``aiml experiment hybrid``.
    """

    lengths_extra: str

    def hold_with_feedback(
        self,
        u: FloatArray,
        lam: FloatArray | None,
        kp: float | FloatArray,
        kd: float | FloatArray,
        start: FloatArray | None = None,
        force: FloatArray | None = None,
        pulse_start: float = 0.0,
        pulse_duration: float = 0.0,
    ) -> Trajectory:
        """Hold ``u`` ``(m,)`` with feedback towards lengths ``lam`` ``(m,)`` (``None``: open loop) until equilibrium.

        ``kp`` (-) and ``kd`` (s per length unit) are the diagonals of ``K_p``, ``K_d`` (scalars or ``(m,)``).
        ``start`` is a command ``(m,)``: the plant first settles under it without feedback and ``t = 0``
        is the switch to ``u``; ``None``: the plant first settles under this closed loop itself, so
        ``t = 0`` is a hold at its equilibrium. ``force`` is an external force on the plant (sim-arm:
        ``(2,)`` N at the hand, whatever the outcome), applied from ``pulse_start`` for ``pulse_duration``
        seconds after ``t = 0``. The equilibrium test starts once the pulse has ended. The returned
        outcome's extras hold ``trajectory_u`` ``(T, m)``, the command along the way. Does not change
        where the next :meth:`Plant.apply` starts.
        """
        ...


@runtime_checkable
class MeasuresStiffness(Protocol):
    """Optional plant capability: the joint stiffness at the equilibrium a command holds (thesis 3.4, 5.6.1).

    ``K = -d tau_ext / d q``: the external joint torque needed to hold the joints statically at
    ``q + dq`` with the muscles' activations of ``u`` (at rest), differentiated at the equilibrium
    ``q`` of ``u``. Positive definite where the equilibrium is stable; co-contraction raises it.
    """

    def stiffness(self, u: FloatArray) -> FloatArray:
        """``(n_q, n_q)`` joint stiffness (N m / rad) at the static equilibrium of command ``u`` ``(m,)``."""
        ...


@runtime_checkable
class HasState(Protocol):
    """Optional plant capability: state that carries over from one experiment to the next.

    A simulator whose experiments start where the previous one ended (sim-arm's ``start =
    "previous"``) returns that state here. The loop saves it with every checkpoint and gives it
    back on resume, so a resumed run continues bit for bit; a row committed after the checkpoint
    is re-applied from that state (its outcome discarded, the stored row kept) to reach the state
    after it. A physical plant has no such method: its state is the world's.
    """

    def state_dict(self) -> StateDict:
        """Arrays that restore the plant's carry-over state."""
        ...

    def load_state_dict(self, state: Mapping[str, np.ndarray]) -> None:
        """Restore what :meth:`state_dict` returned."""
        ...


@runtime_checkable
class HasExperimentDefaults(Protocol):
    """Optional plant capability: the geometry of the motor-control experiments that suits this plant.

    ``experiment_defaults[name]`` holds the options of ``aiml experiment NAME`` (e.g. sim-arm's
    ``{"out-of-center": {"centre": [0.4, -0.2], "radius": 0.2}}``, the thesis's 6.5); the
    command line overrides them. Without it the experiments use their own defaults.
    """

    experiment_defaults: Mapping[str, Mapping[str, Any]]


@runtime_checkable
class HasConnectionOptions(Protocol):
    """Optional plant capability (a class attribute): config fields about the connection, not the experiment.

    A robot that was replugged, or an emulator that was restarted, answers on a new port; a
    busier host wants a longer reply timeout. Such fields may change when a run is continued
    (``aiml resume RUN --set plant.port=/dev/pts/7``) or evaluated later, because they do not
    change what an experiment measures. Every other plant field is part of the run's
    definition and is refused there. Without this attribute no plant field may change.
    """

    connection_options: ClassVar[frozenset[str]]


@runtime_checkable
class ReportsDiagnostics(Protocol):
    """Optional plant capability: counters worth keeping with the run (a robot's link statistics)."""

    def diagnostics(self) -> Mapping[str, float | int]:
        """Cumulative counters since the plant was built, e.g. ``{"crc_errors": 3, "timeouts": 1}``."""
        ...


@runtime_checkable
class HasTargets(Protocol):
    """Optional plant capability: named evaluation target sets such as ``grid137``."""

    target_names: tuple[str, ...]

    def targets(self, name: str) -> FloatArray:
        """The target set ``(K, d)`` called ``name``; ``KeyError`` if unknown."""
        ...


@runtime_checkable
class CalibratesBound(Protocol):
    """Optional forward-model capability: choose ``beta`` from the data (``method.beta = "auto"``).

    The core asks after every new point and uses the answer for the error estimate (5.71), the
    reachable set (5.80), the training objective (5.81) and exploration.
    """

    def calibrated_beta(self, coverage: float) -> FloatArray | None:
        """``beta`` ``(d,)`` such that ``||phi_hat(u) - phi(u)|| <= sqrt(sum_i beta_i^2 s_i(u)^2)`` holds for
        about ``coverage`` of new commands near the data; ``None`` while there is too little data."""
        ...


@runtime_checkable
class CalibratesBoundFloor(Protocol):
    """Optional forward-model capability: ``beta`` and a jitter floor from the data (``method.bound_floor > 0``).

    The bound term of (5.71) becomes ``||beta * s(u) + floor||`` (:class:`aiml.method.estimate.ErrorBound`):
    where outcomes differ by a little at nearly equal commands, ``s`` is tiny there and ``beta``
    alone would have to grow to cover the difference everywhere.
    """

    def calibrated_bound(self, coverage: float, max_floor: float) -> tuple[FloatArray, FloatArray] | None:
        """``(beta, floor)`` ``(d,)`` each, ``0 <= floor_j <= max_floor`` (x units), such that
        ``||phi_hat(u) - phi(u)|| <= ||beta * s(u) + floor||`` holds for about ``coverage`` of new
        commands near the data; ``None`` while there is too little data."""
        ...


@runtime_checkable
class HasKernelCoordinates(Protocol):
    """Optional forward-model capability: the commands in the coordinates of the model's own kernel.

    Used where a distance between commands must mean the same on every plant: the
    ``reachable-forward`` branch and bound, and the expansion explorer's distance to commands
    that did not settle (one unit = one length-scale, after any input warping).
    """

    def kernel_coordinates(self, u: FloatArray) -> FloatArray:
        """``(d, N, m)``: the rows of ``u`` ``(N, m)`` in the coordinates where the kernel of output j is
        ``exp(-||z - z'||^2 / 2)``; monotone per input, so a box of commands maps to a box."""
        ...


@runtime_checkable
class EstimatesReachableSet(Protocol):
    """Optional explorer capability: the explorer's own estimate of the reachable set (thesis 5.8).

    With ``method.training_set = "explorer"`` the inverse is trained over this set instead of ``X~_c``
    (5.107: the objective of 5.81 summed over the set's integral-grid points and the data); ``X~_c``
    is still computed and recorded. The GP-classifier explorer's set is ``X_g = {x : g(x) > 0}`` (5.106).
    """

    def reachable_set(self, ctx: ExplorationContext, points: FloatArray) -> np.ndarray:
        """Boolean mask ``(N,)``: which rows of ``points`` ``(N, d)`` the explorer deems reachable.

        ``ctx`` is the current iteration's context (the data ``ctx.data_x`` include the newest point);
        the answer must depend on it alone and must not draw from ``ctx.rng``, so that it is the same
        after a resume and does not change the explorer's proposals.
        """
        ...


@runtime_checkable
class HasTaskParameters(Protocol):
    """Optional inverse-model capability: a parameter-dependent inverse ``pi(x, p)`` (thesis 5.6, (5.93)).

    The inverse takes rows ``(x, p)`` ``(N, d + k)``: ``x`` the target, ``p`` in ``parameter_box``
    (``k`` dimensions) a task parameter (``mlp-cocontraction``: the stimulation ground level of every
    muscle, (5.98)). The core then learns and explores in the target space ``bounding box x
    parameter_box`` (5.92, 5.97): the explorers see ``(x, p)`` rows, the training set is
    ``X~_c x P~``, the run file stores ``p`` with every sample (``/samples/parameters``).
    Rows of ``d`` columns mean ``p = parameter_box.low`` (the plain inverse's use: maps, reports).
    """

    parameter_box: Box

    def ground_command(self, parameters: torch.Tensor) -> torch.Tensor:
        """The command the regulariser pulls towards for parameters ``(N, k)``: ``(N, m)``.

        The objective's last term is ``eta ||u - ground_command(p)||^2`` ((5.100); ``mlp-cocontraction``:
        ``p`` in every input, so ``eta ||u - p||^2``); at ``p = 0`` it must be 0, giving (5.81)'s ``eta ||u||^2``.
        """
        ...


@runtime_checkable
class HasControlInverse(Protocol):
    """Optional inverse-model capability: a different inverse for control than for exploration.

    The run itself (exploration, the reachable-set estimate ``X~_c`` the inverse is trained on, the
    learner's bookkeeping) uses the plugin's own ``predict``; whatever reports what the run has learned,
    i.e. evaluation (``aiml evaluate``, the learning curve during a run), the maps and coverage of
    ``aiml report``/``aiml summarize`` and the experiments, uses ``control_inverse()``. Example: ``mlp`` with
    ``average_use = "control"`` returns its parameter average (Polyak averaging): the run collects exactly
    the data of an unaveraged run, and the reported inverse is the average.
    """

    def control_inverse(self) -> InverseModel:
        """The inverse model to control with now: an object with the plugin's ``predict`` (and its other
        capabilities), possibly the plugin itself."""
        ...


def control_inverse(inverse: InverseModel) -> InverseModel:
    """The inverse a run reports and controls with: ``inverse.control_inverse()`` when it has one
    (:class:`HasControlInverse`), else ``inverse`` itself."""
    return inverse.control_inverse() if isinstance(inverse, HasControlInverse) else inverse
