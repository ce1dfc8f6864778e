"""The four plugin contracts: Plant, ForwardModel, InverseModel, Explorer.

The core (loop, estimates, evaluation, storage, CLI) talks to plugins only through these
Protocols. A plugin is a class with a nested pydantic ``Config`` model, built as
``cls(config, ctx)`` where ``ctx`` is a :class:`PluginContext`; it uses no global RNG and
takes no ``**kwargs``. Learned state goes through ``state_dict()`` as a flat mapping of
names to NumPy arrays (stored as HDF5 datasets; never pickled) and comes back through
``load_state_dict``.

The optional capabilities a plugin may add (true reachable set, trajectories, carry-over
state, connection options, a calibrated bound, an explorer's reachable set, ...) live in
:mod:`aiml.capabilities` and are importable from here too.

Shapes follow :mod:`aiml.types`: ``u`` ``(m,)`` or ``(N, m)``, ``x`` ``(d,)`` or ``(N, d)``.
Tensors are float64 (kernel algebra is ill-conditioned: see thesis 5.5.1, calibration).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from aiml.capabilities import (  # re-exported: the optional capabilities
    CalibratesBound,
    CalibratesBoundFloor,
    EstimatesReachableSet,
    HasConnectionOptions,
    HasControlInverse,
    HasExperimentDefaults,
    HasKernelCoordinates,
    HasState,
    HasTargets,
    HasTaskParameters,
    KnowsTrueReachableSet,
    MeasuresStiffness,
    RecordsTrajectories,
    ReportsDiagnostics,
    SimulatesFeedback,
    StateDict,
)
from aiml.types import Box, FloatArray, Outcome

if TYPE_CHECKING:  # torch is heavy: only for type checkers
    import torch

    from aiml.method.estimate import ErrorEstimate

#: ``loss(u_pred, x) -> scalar``: the training objective handed to an inverse model.
InverseLoss = Callable[["torch.Tensor", "torch.Tensor"], "torch.Tensor"]

__all__ = [
    "ROLES",
    "CalibratesBound",
    "CalibratesBoundFloor",
    "CommandProposal",
    "EstimatesReachableSet",
    "ExplorationContext",
    "Explorer",
    "ForwardModel",
    "HasConnectionOptions",
    "HasControlInverse",
    "HasExperimentDefaults",
    "HasKernelCoordinates",
    "HasState",
    "HasTargets",
    "HasTaskParameters",
    "InverseLoss",
    "InverseModel",
    "KnowsTrueReachableSet",
    "MeasuresStiffness",
    "Plant",
    "PluginContext",
    "Problem",
    "RecordsTrajectories",
    "ReportsDiagnostics",
    "SimulatesFeedback",
    "StateDict",
]


@dataclass(frozen=True)
class Problem:
    """What every learner plugin needs to know about the plant it serves.

    Attributes:
        limits: the admissible commands ``U`` (Def. 5.1), usually ``[0, 1]^m``.
        bounding_box: a box containing the reachable set ``X`` (Def. 5.37); the grids
            of (5.79) are laid over it.
        x_units: unit of the outcome coordinates (``"m"`` or ``"rad"``).
        u0: the plant's first command ``(m,)`` (thesis 6.1: "the initial muscle stimulation"),
            or ``None``; an inverse model may start out as the constant ``u0`` so that its
            first commands lie where the first data are (as in goal babbling's home posture).
    """

    limits: Box
    bounding_box: Box
    x_units: str = "m"
    u0: tuple[float, ...] | None = None

    @property
    def m(self) -> int:
        return self.limits.dim

    @property
    def d(self) -> int:
        return self.bounding_box.dim


@dataclass
class PluginContext:
    """Everything a plugin constructor may use besides its own config.

    Attributes:
        rng: a generator derived from the run seed for this plugin alone; the only
            source of randomness a plugin may use (seeded determinism).
        torch_seed: a seed for a private ``torch.Generator`` (weight initialisation).
        device: ``"cpu"``, ``"cuda"`` or ``"cuda:N"``; plugins must run on the CPU.
        problem: the plant's limits and bounding box (``None`` while building the plant).
    """

    rng: np.random.Generator
    torch_seed: int = 0
    device: str = "cpu"
    problem: Problem | None = None
    extras: dict[str, Any] = field(default_factory=dict)


@runtime_checkable
class Plant(Protocol):
    """A system that holds a command until equilibrium: the true forward model (Def. 5.4).

    Attributes:
        limits: admissible commands ``U``; ``apply`` refuses commands outside it.
        bounding_box: contains every reachable ``x`` (the plant's default; a run may
            override it).
        u0: the manually chosen first command ``(m,)`` (thesis 6.1).
        x_units: unit of ``x`` (``"m"`` or ``"rad"``).
        antagonistic_pairs: index pairs ``(i, j)`` of inputs that act against each other,
            used by the antagonistic start noise; inputs in no pair get plain noise.
    """

    Config: ClassVar[type]
    limits: Box
    bounding_box: Box
    u0: FloatArray
    x_units: str
    antagonistic_pairs: tuple[tuple[int, int], ...]

    def apply(self, u: FloatArray) -> Outcome:
        """Hold command ``u`` ``(m,)`` until equilibrium and report the outcome."""
        ...

    def apply_batch(self, commands: FloatArray) -> list[Outcome]:
        """Apply ``commands`` ``(N, m)`` independently (a simulator may parallelise)."""
        ...

    @classmethod
    def method_defaults(cls, config: Any) -> dict[str, Any]:
        """Settings of the method that suit this plant (built with ``config``), as a nested mapping.

        A classmethod, so that ``aiml config validate`` can resolve a config without
        connecting to hardware.

        Keys are config sections (``"method"``, ``"forward"``, ``"inverse"``,
        ``"explorer"``) mapping to field values, e.g.
        ``{"method": {"beta": [2, 2], "c": 0.02}, "forward": {"length_scale": 0.2}}``.
        The run config overrides them. A ``method`` key the core does not know is an error
        (a typo); a learner section's key the chosen plugin does not know is a warning and is
        dropped (it was meant for another backend).
        """
        ...

    def close(self) -> None:
        """Release hardware or worker pools; safe to call twice."""
        ...


@runtime_checkable
class ForwardModel(Protocol):
    """A learned forward model ``phi: U -> R^d`` with a point-wise error scale (Def. 5.17).

    All query methods take and return float64 torch tensors and are differentiable in
    ``u``: the inverse model is trained through them.
    """

    Config: ClassVar[type]

    @property
    def n(self) -> int:
        """Number of data points the model holds."""
        ...

    def fit(self, commands: FloatArray, outcomes: FloatArray) -> None:
        """Refit from scratch on ``commands`` ``(n, m)`` and ``outcomes`` ``(n, d)``."""
        ...

    def add(self, u: FloatArray, x: FloatArray) -> None:
        """Add one data point (``(m,)``, ``(d,)``); cheaper than a refit."""
        ...

    def predict(self, u: torch.Tensor) -> torch.Tensor:
        """``phi(u)``: ``(N, m)`` -> ``(N, d)`` (4.18)."""
        ...

    def error_scale(self, u: torch.Tensor) -> torch.Tensor:
        """``s_i(u)``: ``(N, m)`` -> ``(N, d)``, so that ``|phi_hat_i - phi_i| <= ||phi_hat_i|| s_i`` (4.19)."""
        ...

    def predict_with_error_scale(self, u: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Both of the above, sharing the kernel evaluations: ``((N, d), (N, d))``."""
        ...

    def prepare(self) -> None:
        """Precompute whatever makes many queries fast after a change of data (optional work)."""
        ...

    def state_dict(self) -> StateDict: ...

    def load_state_dict(self, state: Mapping[str, np.ndarray]) -> None: ...


@runtime_checkable
class InverseModel(Protocol):
    """A learned inverse ``pi: R^d -> U`` (Def. 5.18), defined on all of ``R^d``."""

    Config: ClassVar[type]

    def predict(self, x: torch.Tensor) -> torch.Tensor:
        """``pi(x)``: ``(N, d)`` -> ``(N, m)`` inside ``limits``; differentiable in the weights."""
        ...

    def train(self, loss: InverseLoss, points: torch.Tensor, epochs: int) -> float:
        """Run ``epochs`` optimisation steps of ``loss(pi(points), points)``; return the last loss."""
        ...

    def state_dict(self) -> StateDict: ...

    def load_state_dict(self, state: Mapping[str, np.ndarray]) -> None: ...


@dataclass(frozen=True)
class CommandProposal:
    """An explorer's proposal of a command to apply as it is, instead of ``pi(target)``.

    Attributes:
        u: the command ``(m,)`` (clipped to the limits by the loop).
        predicted_x: where the forward model expects it to land ``(d,)``: stored as the row's
            ``target`` (so the target history ``d_T`` applies to it) with ``phase = 3``.
    """

    u: FloatArray
    predicted_x: FloatArray


class ExplorationContext(Protocol):
    """What an explorer may look at when choosing the next experiment (thesis 5.4, 5.5.1).

    The loop hands one to :meth:`Explorer.propose` per iteration (the core's implementation is
    :class:`aiml.method.estimate.GridExplorationContext`); explorers use only these members. The
    derived masks and distances are computed once per iteration and shared.

    Attributes:
        grid: the exploration grid ``X~`` ``(G, d)`` over the bounding box (5.79).
        data_x: reached configurations ``D_X`` ``(n, d)``.
        data_u: the commands ``D_U`` ``(n, m)`` that reached ``data_x`` (row for row).
        past_targets: previously chosen targets ``D_XT`` ``(k, d)``, oldest first.
        unsettled_u: commands ``(k, m)`` whose outcome did not settle, oldest first, or ``None``.
        inverse, forward: the current models (for ``eps_beta``, 5.71). ``inverse`` is the trained network
            ``pi``; with ``method.control_in_exploration`` the estimates (:meth:`estimate`,
            :meth:`reachable_grid`) are of ``pi(x)`` refined in the forward model, the commands the loop then
            applies for an explorer's target (docs/learned-settings.md, section 8).
        beta: the RKHS-norm bound used for exploration ``(d,)``.
        c, trust_radius, target_separation, target_memory: the method settings (x units, counts).
        rng: the explorer's generator (seeded: same seed, same run).
        bounding_box: the box ``X~`` spans; limits: the admissible commands ``U``.
        plant: the plant, for optional capabilities (:class:`KnowsTrueReachableSet` for oracles).
        device: the torch device of the models.
        n_parameters: ``k``, the task-parameter coordinates at the end of every row of ``grid``,
            ``data_x``, ``past_targets`` and ``bounding_box`` (an inverse with
            :class:`HasTaskParameters`, thesis 5.6: rows are ``(x, p)``, the box is the bounding box
            times the parameter box); 0 for a plain inverse. ``estimate`` takes such rows too.
        pending_x: with batch exploration (``run.batch = q``), the targets ``(q', d)`` this batch has
            chosen so far, not yet measured (empty for the first of a batch and without batches).
            They are already the newest rows of ``past_targets`` and :meth:`distance_to_data`
            counts them as data; an explorer that computes its own fill distance should count them
            too (:meth:`filled_points`), so that the ``q`` targets of a batch spread out.
    """

    grid: np.ndarray
    data_x: np.ndarray
    data_u: np.ndarray
    past_targets: np.ndarray
    unsettled_u: np.ndarray | None
    inverse: InverseModel
    forward: ForwardModel
    beta: np.ndarray
    c: float
    trust_radius: float
    target_separation: float
    target_memory: int
    rng: np.random.Generator
    bounding_box: Box
    limits: Box
    plant: Plant | None
    device: str
    n_parameters: int
    pending_x: np.ndarray | None

    def estimate(self, points: np.ndarray) -> ErrorEstimate:
        """``eps_beta`` and its parts at ``points`` ``(N, d)`` (5.71), of the commands the loop would apply there."""
        ...

    def filled_points(self) -> np.ndarray:
        """``D_X`` and the batch's ``pending_x`` ``(n + q', d)``: what the fill distance counts as data."""
        ...

    def distance_to_data(self) -> np.ndarray:
        """``dist(x, D_X ∪ pending_x)`` for every grid point ``(G,)`` (``dist(x, D_X)`` without batches)."""
        ...

    def history_allows(self, points: np.ndarray | None = None) -> np.ndarray:
        """``dist(x, last target_memory targets) >= target_separation`` (5.82b, 5.83c); the grid if ``None``."""
        ...

    def in_trust_region(self) -> np.ndarray:
        """``dist(x, D_X) <= trust_radius`` on the grid (5.83b)."""
        ...

    def reachable_grid(self) -> np.ndarray:
        """Mask of the estimated reachable set ``X~_c`` on the grid (5.80)."""
        ...

    def true_reachable_grid(self) -> np.ndarray:
        """Mask of the plant's true reachable set on the grid; ``TypeError`` if the plant does not know it."""
        ...

    def grid_residual(self) -> np.ndarray:
        """``||phi(pi(x)) - x||`` on the grid ``(G,)``, a lower bound of ``eps_beta``."""
        ...

    def argmax_fill_distance(self, candidates: np.ndarray, require_reachable: bool = False) -> int | None:
        """Grid index of the largest fill-distance lower bound (5.53) among ``candidates`` (a mask), exact."""
        ...


@runtime_checkable
class Explorer(Protocol):
    """Chooses the next experiment (thesis 5.4): a target ``x*`` for ``u = pi(x*)``, or a command.

    Returning an array ``(d,)`` proposes a target (the thesis's contract: the loop applies
    ``pi(x*)``); returning a :class:`CommandProposal` proposes a command directly (exploration in
    command space, e.g. where no target could lead yet). The run file records which kind each
    row was (``/samples/phase``: 2 = target, 3 = command).
    """

    Config: ClassVar[type]

    def propose(self, ctx: ExplorationContext) -> FloatArray | CommandProposal:
        """The next target ``(d,)`` or command, given the iteration's :class:`ExplorationContext`."""
        ...

    def state_dict(self) -> StateDict: ...

    def load_state_dict(self, state: Mapping[str, np.ndarray]) -> None: ...


ROLES: dict[str, type] = {
    "plant": Plant,
    "forward": ForwardModel,
    "inverse": InverseModel,
    "explorer": Explorer,
}
