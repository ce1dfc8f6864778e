"""The active learner (thesis 5.5) as ask/tell: it chooses commands and learns from outcomes.

:class:`ActiveLearner` holds the four collaborators and the data; ``propose()`` asks the
explorer for the next target and the inverse for its command, ``tell()`` adds the outcome,
re-estimates the reachable set on the integral grid and retrains the inverse (5.81). It
never touches the plant or the file (:mod:`aiml.running.loop` does): a hardware user can drive
``propose``/``tell`` by hand. ``propose_batch(q)`` / ``tell_batch(rows)`` are the same for ``q``
experiments at a time (``run.batch``, docs/batch-exploration.md): greedy targets, one training.

Bootstrap (thesis 6.1): the first command is the plant's ``u0``; the next
``n_noisy - 1`` are ``pi(x*)`` plus antagonistic noise (one part common to both inputs
of a pair, one part opposite), then exploration proper begins.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from aiml.capabilities import control_inverse
from aiml.errors import UsageError
from aiml.method.control import RefinedControl
from aiml.method.estimate import (
    ErrorBound,
    GridExplorationContext,
    as_tensor,
    beta_vector,
    error_estimate,
    reachable_mask,
)
from aiml.method.objective import DirectTerm, InverseObjective, direct_term, training_points
from aiml.method.target_space import ScaledParameterInverse, TargetSpace, parameter_scale, target_box
from aiml.protocols import (
    CalibratesBound,
    CalibratesBoundFloor,
    CommandProposal,
    EstimatesReachableSet,
    HasState,
    HasTaskParameters,
    InverseModel,
)
from aiml.store.schema import Phase
from aiml.types import Box, Outcome

if TYPE_CHECKING:  # the learner's inputs: importing aiml.method imports nothing of aiml.running
    from aiml.running.assemble import Plugins
    from aiml.running.config import MethodConfig

PHASE_U0, PHASE_BOOTSTRAP, PHASE_EXPLORE, PHASE_COMMAND = Phase.U0, Phase.BOOTSTRAP, Phase.EXPLORE, Phase.COMMAND


#: ``k`` of ``method.adaptive_noise`` before the first noisy row: a cautious start (on a robot too), which
#: the rule raises to 1 within a few rows where the configured noise moves the outcome less than ``d_X``.
INITIAL_NOISE_SCALE = 0.25

#: ``method.control_in_exploration = "when-model-predicts"``: how many recent target rows the forward model's
#: one-step-ahead prediction error and ``pi``'s miss are compared on (medians).
MODEL_TRUST_WINDOW = 20


def model_predicts_better(prediction_errors: Sequence[float], misses: Sequence[float], window: int) -> bool:
    """Whether, over the last ``window`` rows, the forward model predicted the outcomes better than ``pi`` reached
    the targets: ``median ||phi_(n-1)(u_n) - x_n|| < median ||x_n - x*_n||`` (False with fewer rows).

    Why: a command refined in the forward model lands where the model says, so it beats ``pi(x*)`` exactly when
    the model's prediction error is smaller than ``pi``'s miss. Exploring with refined commands from row 0 lost a
    sim-arm seed (it never entered part of X), from row 100 it did not (docs/results.md, 2026-12-22, later); the
    prediction error on the default runs' target rows fell below the miss at rows 50-100 on one seed and at 150 on
    another, so the switch is taken from this signal of the plant's and the model's own, not from a row count.
    """
    if len(prediction_errors) < window or len(misses) < window:
        return False
    return bool(np.median(prediction_errors[-window:]) < np.median(misses[-window:]))


def antagonistic_noise(
    rng: np.random.Generator, m: int, pairs: Sequence[tuple[int, int]], sigma_common: float, sigma_opposite: float
) -> np.ndarray:
    """Start noise ``(m,)``: per antagonistic pair ``(i, j)``, ``n_i = a + b``, ``n_j = a - b``
    with ``a ~ N(0, sigma_common^2)`` shared and ``b ~ N(0, sigma_opposite^2)`` opposed;
    inputs in no pair get ``N(0, sigma_common^2)`` (thesis 6.1, after its ref. [13])."""
    noise = rng.normal(0.0, sigma_common, m) if sigma_common > 0 else np.zeros(m)
    if pairs:
        idx = np.asarray(pairs, dtype=int)
        common = rng.normal(0.0, sigma_common, len(idx))
        opposite = rng.normal(0.0, sigma_opposite, len(idx))
        noise[idx[:, 0]] = common + opposite
        noise[idx[:, 1]] = common - opposite
    return noise


@dataclass
class Proposal:
    """The next experiment: command ``u`` ``(m,)`` for target ``x*`` ``(d,)`` (NaN for ``u0``).

    ``parameters``: the task parameters ``p*`` ``(k,)`` the command was chosen for (an inverse with
    :class:`HasTaskParameters`, thesis 5.6), stored with the row; ``None`` for a plain inverse.
    """

    u: np.ndarray
    target: np.ndarray
    phase: int
    target_estimate: float
    seconds: float
    parameters: np.ndarray | None = None


@dataclass
class Update:
    """What one ``tell`` did (one metrics row)."""

    n: int
    n_xc: int
    train_loss: float
    seconds: float


class ActiveLearner:
    """Active inverse model learning (5.5) over one set of plugins."""

    def __init__(self, plugins: Plugins, method: MethodConfig, device: str = "cpu") -> None:
        self.plugins = plugins
        self.method = method
        self.device = device
        problem = plugins.problem
        self.d, self.m = problem.d, problem.m
        self._check_beta_support()
        self._check_training_set()
        self.beta, self.beta_explore = self._initial_beta(), self._initial_beta()
        self.floor = np.zeros(self.d)  # the bound's jitter floor (x units), with beta when calibrated
        self.floor_explore = np.zeros(self.d)
        self.refresh_beta()
        inverse = plugins.inverse
        self.parameter_box: Box | None = inverse.parameter_box if isinstance(inverse, HasTaskParameters) else None
        self.k = 0 if self.parameter_box is None else self.parameter_box.dim
        self.target_box = target_box(problem.bounding_box, self.parameter_box)
        self.integral_grid = self.target_box.grid(self._grid_counts(method.integral_grid))
        self.explore_grid = self.target_box.grid(self._grid_counts(method.explore_grid))
        self.space: TargetSpace | None = None  # the explorers' view of (x, p) rows (k > 0)
        if self.parameter_box is not None:
            scale = parameter_scale(
                method.parameter_scale, self.parameter_box, method.parameter_levels, method.trust_radius
            )
            self.space = TargetSpace(self.d, problem.bounding_box, self.parameter_box, scale)
            self.explore_grid = self.space.to_explorer(self.explore_grid)
        self.explorer_rng = plugins.streams["explorer"][0]
        self.noise_rng = plugins.streams["noise"][0]
        self.noise_scale = INITIAL_NOISE_SCALE if method.adaptive_noise else 1.0  # k of method.adaptive_noise
        self._noisy_rows: set[int] = set()  # adaptive_noise: rows proposed with noise and not yet told
        self._target_rows: set[int] = set()  # (5.83) rows not yet told ("when-model-predicts")
        self.prediction_errors: list[float] = []  # one-step-ahead ||phi(u) - x|| of recent target rows
        self.target_misses: list[float] = []  # and ||x - x*|| of the same rows
        self.refining_since: int | None = None  # the row from which exploration refines ("when-model-predicts")
        self.data_u: list[np.ndarray] = []
        self.data_x: list[np.ndarray] = []
        self.data_p: list[np.ndarray] = []  # the task parameters of each data row (k = 0: empty rows)
        self.targets: list[np.ndarray] = []  # x* (d,)
        self.target_p: list[np.ndarray] = []  # p* (k,) of each target (k = 0: empty)
        self.n_rows = 0  # rows told so far (including unsettled ones kept out of the data)
        self.unsettled_u: list[np.ndarray] = []  # commands whose outcome did not settle
        self.last_reachable = np.zeros(len(self.integral_grid), dtype=bool)
        self.last_direct_rows = 0  # data rows under the direct-inverse term in the last training round

    def _grid_counts(self, per_x: int) -> int | tuple[int, ...]:
        """Points per dimension of a grid over the target space: ``per_x`` for x, ``parameter_levels`` for p."""
        if self.k == 0:
            return per_x
        return (per_x,) * self.d + (self.method.parameter_levels,) * self.k

    @property
    def default_parameters(self) -> np.ndarray:
        """``p`` of rows chosen without one (``u0``, a command proposal without ``p``): the box's low corner."""
        return np.zeros(0) if self.parameter_box is None else self.parameter_box.low_array

    def data_rows(self) -> np.ndarray:
        """``D_X`` in the target space: ``(x_i, p_i)`` rows ``(n, d + k)`` (``x_i`` alone when ``k = 0``)."""
        data_x = np.asarray(self.data_x).reshape(-1, self.d)
        if self.k == 0:
            return data_x
        return np.concatenate([data_x, np.asarray(self.data_p).reshape(-1, self.k)], axis=1)

    # ------------------------------------------------------------------ beta
    def _auto(self, value: Any) -> bool:
        return isinstance(value, str) and value == "auto"

    def _check_beta_support(self) -> None:
        wants = self._auto(self.method.beta) or self._auto(self.method.beta_explore)
        if wants and not isinstance(self.plugins.forward, CalibratesBound):
            raise UsageError(
                "method.beta: 'auto' needs a forward model that calibrates its bound (CalibratesBound, e.g. krr); "
                "set method.beta to a number or one number per output"
            )
        if wants and self.method.bound_floor > 0 and not isinstance(self.plugins.forward, CalibratesBoundFloor):
            raise UsageError(
                "method.bound_floor > 0 needs a forward model that calibrates a floor (CalibratesBoundFloor, "
                "e.g. krr); "
                "set method.bound_floor = 0"
            )

    def _check_training_set(self) -> None:
        if self.method.training_set == "explorer" and not isinstance(self.plugins.explorer, EstimatesReachableSet):
            raise UsageError(
                "method.training_set = 'explorer' needs an explorer that estimates the reachable set "
                "(EstimatesReachableSet, e.g. gp-classifier); "
                f"{type(self.plugins.explorer).__name__} does not: set method.training_set = 'xc'"
            )

    def _initial_beta(self) -> np.ndarray:
        """``beta`` before there are data to calibrate on: half the bounding box's width per output.

        For a kernel with ``k(u, u) = 1`` the RKHS norm bounds the sup norm, and ``|phi - m| <= width/2``
        when ``m`` is the box's centre: a lower bound of the norm that the plant's box declares.
        """
        return 0.5 * np.asarray(self.plugins.problem.bounding_box.width, dtype=np.float64)

    def refresh_beta(self) -> None:
        """Set ``beta``, ``beta_explore`` and the floor: fixed as configured, or ``'auto'`` from the forward model.

        The floor is calibrated with ``beta`` (``method.bound_floor > 0``) and applies wherever the
        calibrated ``beta`` does; a fixed ``beta`` has no floor (the thesis's bound).
        """
        calibrated, floor = None, None
        if self._auto(self.method.beta) or self._auto(self.method.beta_explore):
            forward = self.plugins.forward
            if self.method.bound_floor > 0 and isinstance(forward, CalibratesBoundFloor):
                pair = forward.calibrated_bound(self.method.bound_coverage, self.method.bound_floor * self.method.c)
                if pair is not None:
                    calibrated, floor = pair
            else:
                calibrated = forward.calibrated_beta(self.method.bound_coverage)
        auto_value = self._initial_beta() if calibrated is None else np.asarray(calibrated, dtype=np.float64)
        auto_floor = np.zeros(self.d) if floor is None else np.asarray(floor, dtype=np.float64)
        beta = self.method.beta
        self.beta = auto_value if beta == "auto" else beta_vector(beta, self.d)
        self.floor = auto_floor if beta == "auto" else np.zeros(self.d)
        explore = self.method.beta_explore
        if explore is None:
            self.beta_explore, self.floor_explore = self.beta, self.floor
        elif explore == "auto":
            self.beta_explore, self.floor_explore = auto_value, auto_floor
        else:
            self.beta_explore, self.floor_explore = beta_vector(explore, self.d), np.zeros(self.d)

    @property
    def bound(self) -> ErrorBound:
        """The bound term of the estimate (5.71): ``beta`` and the floor."""
        return ErrorBound(self.beta, self.floor)

    def controller(self) -> InverseModel:
        """The inverse model to control with (evaluation, maps, experiments): the plugin's control inverse
        (:class:`aiml.capabilities.HasControlInverse`), refined in the forward model by ``method.control_steps``
        Gauss-Newton steps from it and from the ``method.control_branches`` nearest data commands
        (:class:`aiml.method.control.RefinedControl`); the control inverse itself when both are 0 or the inverse
        has task parameters (a refinement on ``||phi(u) - x||`` would not keep ``p``)."""
        return self._refined(control_inverse(self.plugins.inverse))

    def _refined(self, inverse: InverseModel, exploring: bool = False) -> InverseModel:
        """``inverse`` refined as ``method.control_steps`` and ``method.control_branches`` say (or itself).

        ``exploring``: the explorers' controller (``method.control_in_exploration``): the exploration bound
        (``beta_explore``), ``method.exploration_control_steps`` and ``_branches``, and the iterate chosen by its
        residual alone, so that a map of the exploration grid needs no error scale per candidate (the estimate
        of the chosen command still has its bound).
        """
        steps, branches = self.method.control_steps, self.method.control_branches
        if exploring:
            steps, branches = self.method.exploration_control_steps, self.method.exploration_control_branches
        if (steps == 0 and branches == 0) or self.k:
            return inverse
        return RefinedControl(
            inverse,
            self.plugins.forward,
            ErrorBound(self.beta_explore, self.floor_explore) if exploring else self.bound,
            self.plugins.problem.limits,
            steps,
            branches,
            np.asarray(self.data_u, dtype=np.float64).reshape(-1, self.m),
            np.asarray(self.data_x, dtype=np.float64).reshape(-1, self.d),
            select="residual" if exploring else "estimate",
        )

    def _refines_exploration(self) -> bool:
        """Whether exploration estimates and applies refined commands (``method.control_in_exploration``; with
        ``"when-model-predicts"`` from the row :func:`model_predicts_better` first held)."""
        mode = self.method.control_in_exploration
        if mode == "when-model-predicts":
            return self.refining_since is not None and not self.k
        return bool(mode) and not self.k

    def _record_prediction(self, u: np.ndarray, x: np.ndarray, target: np.ndarray) -> None:
        """``"when-model-predicts"``: the forward model's prediction of a settled target row before it joins the
        data, against ``pi``'s miss; switches exploration to refined commands once the model predicts better."""
        with torch.no_grad():
            phi = self.plugins.forward.predict(as_tensor(u[None], self.device)).cpu().numpy()[0]
        self.prediction_errors = [*self.prediction_errors, float(np.linalg.norm(phi - x))][-MODEL_TRUST_WINDOW:]
        self.target_misses = [*self.target_misses, float(np.linalg.norm(x - target))][-MODEL_TRUST_WINDOW:]
        if model_predicts_better(self.prediction_errors, self.target_misses, MODEL_TRUST_WINDOW):
            self.refining_since = self.n_rows

    # ------------------------------------------------------------------ ask
    def exploration_context(
        self, pending: Sequence[np.ndarray] = (), model_cache: dict[str, Any] | None = None
    ) -> GridExplorationContext:
        """The explorer's view (5.4); with task parameters rows ``(x, p * parameter_scale)`` (:mod:`.target_space`).

        ``pending``: target-space rows ``(d + k,)`` chosen earlier in this batch and not measured yet
        (``run.batch``): they count as data for the fill distance and as recent targets, not for the
        trust region (:attr:`GridExplorationContext.pending_x`). ``model_cache``: shared by the contexts
        of one batch (the models do not change within it).
        """
        data, targets = self.data_rows(), np.asarray(self.targets).reshape(-1, self.d)
        if self.k:  # (x*, p*) rows
            targets = np.concatenate([targets, np.asarray(self.target_p).reshape(-1, self.k)], axis=1)
        pending_rows = np.asarray(pending, dtype=np.float64).reshape(-1, self.d + self.k)
        targets = np.concatenate([targets, pending_rows], axis=0)
        inverse: Any = self.plugins.inverse
        box = self.target_box
        if self.space is not None:
            data, targets = self.space.to_explorer(data), self.space.to_explorer(targets)
            pending_rows = self.space.to_explorer(pending_rows)
            inverse = ScaledParameterInverse(inverse, self.d, self.space.factor[self.d :])
            box = self.space.explorer_box
        return GridExplorationContext(
            grid=self.explore_grid,
            data_x=data,
            past_targets=targets,
            inverse=inverse,
            forward=self.plugins.forward,
            beta=self.beta_explore,
            floor=self.floor_explore,
            c=self.method.c,
            trust_radius=self.method.trust_radius,
            target_separation=self.method.target_separation,
            target_memory=self.method.target_memory,
            rng=self.explorer_rng,
            bounding_box=box,
            plant=self.plugins.plant,
            device=self.device,
            data_u=np.asarray(self.data_u).reshape(-1, self.m),
            limits=self.plugins.problem.limits,
            unsettled_u=np.asarray(self.unsettled_u).reshape(-1, self.m),
            n_parameters=self.k,
            pending_x=pending_rows,
            controller=self._refined(self.plugins.inverse, exploring=True) if self._refines_exploration() else None,
            model_cache={} if model_cache is None else model_cache,
        )

    def propose(self) -> Proposal:
        """The next command: ``u0`` first, then ``pi(x*)`` (+ noise during the bootstrap)."""
        return self.propose_batch(1)[0]

    def propose_batch(self, q: int) -> list[Proposal]:
        """The next ``q`` commands (``run.batch``; fewer only at ``u0``, which is always alone).

        Greedy: each target is chosen with the earlier ones of the batch counted as data points at
        their targets for the fill distance and as recent targets (5.83c), so the ``q`` spread out;
        the trust region (5.83b) stays that of the measured data. The models do not change within a
        batch, so ``q = 1`` is exactly :meth:`propose`.
        """
        if q < 1:
            raise ValueError(f"a batch needs at least one proposal, got q = {q}")
        proposals: list[Proposal] = []
        pending: list[np.ndarray] = []
        model_cache: dict[str, Any] = {}
        while len(proposals) < q:
            proposal = self._propose_row(self.n_rows + len(proposals), pending, model_cache)
            proposals.append(proposal)
            if proposal.phase == PHASE_U0:
                break
            pending.append(np.concatenate([proposal.target, self._parameters_or_empty(proposal)]))
        return proposals

    def _parameters_or_empty(self, proposal: Proposal) -> np.ndarray:
        return np.zeros(0) if proposal.parameters is None else np.asarray(proposal.parameters, dtype=np.float64)

    def _propose_row(self, row_index: int, pending: Sequence[np.ndarray], model_cache: dict[str, Any]) -> Proposal:
        """The proposal for row ``row_index`` of the run, after the not yet measured rows ``pending``."""
        start = time.perf_counter()
        plant = self.plugins.plant
        if row_index == 0:
            u = np.asarray(plant.u0, dtype=np.float64).copy()
            return Proposal(
                u, np.full(self.d, np.nan), PHASE_U0, float("nan"), time.perf_counter() - start, self._parameters()
            )
        proposed = self.plugins.explorer.propose(self.exploration_context(pending, model_cache))
        if isinstance(proposed, CommandProposal):
            return self._command_proposal(proposed, start)
        row = np.asarray(proposed, dtype=np.float64).reshape(self.d + self.k)  # (x*, p*) (5.97)
        if self.space is not None:
            row = self.space.from_explorer(row)
        if self.k and row_index < self.method.n_noisy:
            row[self.d :] = self.bootstrap_parameters(row_index)
        target = row[: self.d]
        inverse = self.plugins.inverse
        if self._refines_exploration() and row_index >= self.method.n_noisy:
            inverse = self._refined(inverse, exploring=True)  # the command whose estimate the explorer saw
        est = error_estimate(row[None], inverse, self.plugins.forward, self.bound, self.device)
        u = est.u[0]
        phase = PHASE_EXPLORE
        if row_index < self.method.n_noisy:
            noise = antagonistic_noise(
                self.noise_rng,
                self.m,
                plant.antagonistic_pairs,
                self.method.noise_common,
                self.method.noise_opposite,
            )
            limits = self.plugins.problem.limits
            u = np.clip(u + self.noise_scale * noise, limits.low_array, limits.high_array)
            phase = PHASE_BOOTSTRAP
            if self.method.adaptive_noise:
                self._noisy_rows.add(row_index)
        elif self.method.control_in_exploration == "when-model-predicts" and self.refining_since is None:
            self._target_rows.add(row_index)
        return Proposal(u, target, phase, float(est.eps[0]), time.perf_counter() - start, self._parameters(row))

    def _adapt_noise(self, x: np.ndarray, target: np.ndarray) -> None:
        """``method.adaptive_noise``: ``k <- min(1, k sqrt(d_X / miss))`` after a settled noisy row.

        Why (sim-arm, docs/results.md 2026-12-21): the thesis's noise, set by hand for its arm, moved
        sim-arm's hand 12-25 cm (median) from the bootstrap's targets against the explorer's step
        ``d_X = 10`` cm, and on some seeds put 42-47 % of the bootstrap's outcomes on the elbow's
        extension limit, where those runs stayed. Adapting from the full noise down was too late (the
        first rows decide); starting at a quarter and growing while the outcomes stay within ``d_X``
        kept the share at or below 19 % on 9 of 9 seeds. The square root damps the update.
        """
        miss = float(np.linalg.norm(x - target))
        if np.isfinite(miss) and miss > 0:
            self.noise_scale = min(1.0, self.noise_scale * float(np.sqrt(self.method.trust_radius / miss)))

    def bootstrap_parameters(self, row_index: int) -> np.ndarray:
        """``p*`` of bootstrap row ``row_index`` (thesis 6.1's noisy start, extended to 5.6): the levels in turn.

        Why: ``pi(x, p) ~ u0 + g(p)`` before training, so a bootstrap at the explorer's ``p`` (the low
        corner, where ``u0`` is) leaves every other level without data; commands at a higher ground
        level then lie far from every datum in ``U``, their error estimate is large, and the
        fill-distance explorers never choose them (on sim-arm, 600 points explored p = 0-0.1 of
        0-0.2). Cycling the levels puts start data at every level of ``method.parameter_levels``.
        """
        levels = self.integral_grid[: self.method.parameter_levels**self.k, self.d :]
        level: np.ndarray = levels[row_index % len(levels)].copy()
        return level

    def _parameters(self, row: np.ndarray | None = None) -> np.ndarray | None:
        """``p`` of a proposal: the last ``k`` entries of a target-space ``row``, else the default; None if k = 0."""
        if self.k == 0:
            return None
        if row is not None and row.size == self.d + self.k:
            return row[self.d :].copy()
        return self.default_parameters.copy()

    def _command_proposal(self, proposed: CommandProposal, start: float) -> Proposal:
        """A command chosen by the explorer: clipped to the limits; its estimate is the bound ``||beta s(u) + f||``."""
        limits = self.plugins.problem.limits
        u = np.clip(np.asarray(proposed.u, dtype=np.float64).reshape(self.m), limits.low_array, limits.high_array)
        predicted = np.asarray(proposed.predicted_x, dtype=np.float64).reshape(-1)
        if self.space is not None:
            predicted = self.space.from_explorer(predicted)
        target = predicted[: self.d].reshape(self.d)
        with torch.no_grad():
            s = self.plugins.forward.error_scale(as_tensor(u[None], self.device))
        bound = float(self.bound.norm(s)[0])
        parameters = self._parameters(predicted)
        return Proposal(u, target, PHASE_COMMAND, bound, time.perf_counter() - start, parameters)

    # ------------------------------------------------------------------ tell
    def tell(self, u: np.ndarray, target: np.ndarray, outcome: Outcome, parameters: np.ndarray | None = None) -> Update:
        """Add one outcome, refit, re-estimate ``X~_c`` and retrain ``pi`` (one iteration of 5.5).

        ``parameters``: the row's task parameters ``p`` ``(k,)`` (an inverse with task parameters;
        default: the parameter box's low corner); ignored for a plain inverse.
        """
        return self.tell_batch([(u, target, outcome, parameters)])

    def tell_batch(self, rows: Sequence[tuple[np.ndarray, np.ndarray, Outcome, np.ndarray | None]]) -> Update:
        """Add the outcomes of a batch ``(u, target, outcome, parameters)`` in order, then learn once.

        The forward model takes every row as in :meth:`tell` (its refit schedule counts points);
        ``beta`` (a function of the data), ``X~_c`` and the inverse's ``method.epochs`` training steps
        (5.81) are computed once, after all of them (``run.batch``).
        """
        start = time.perf_counter()
        joined = [self._add_row(u, target, outcome, parameters) for u, target, outcome, parameters in rows]
        if any(joined):  # beta is a function of the data: calibrated once, after the last new point
            self.refresh_beta()
        loss = self._learn()
        return Update(len(self.data_x), int(self.last_reachable.sum()), loss, time.perf_counter() - start)

    def _add_row(self, u: np.ndarray, target: np.ndarray, outcome: Outcome, parameters: np.ndarray | None) -> bool:
        """Record one row; a settled outcome (or any, without ``skip_unsettled``) joins the data (True)."""
        reached = np.asarray(outcome.x, dtype=np.float64).reshape(-1)[: self.d]
        aimed = np.asarray(target, dtype=np.float64).reshape(-1)[: self.d]
        if self.n_rows in self._noisy_rows:  # only with method.adaptive_noise
            self._noisy_rows.discard(self.n_rows)
            if outcome.settled:
                self._adapt_noise(reached, aimed)
        if self.n_rows in self._target_rows:  # only with control_in_exploration = "when-model-predicts"
            self._target_rows.discard(self.n_rows)
            if outcome.settled and self.data_x and self.refining_since is None:
                self._record_prediction(np.asarray(u, dtype=np.float64), reached, aimed)
        self.n_rows += 1
        p = self.default_parameters if parameters is None else np.asarray(parameters, dtype=np.float64).reshape(-1)
        if self.k and p.size != self.k:
            raise ValueError(f"expected {self.k} task parameters, got {p.size}")
        if not np.any(np.isnan(target)):
            target = np.asarray(target, dtype=np.float64)
            self.targets.append(target)
            if self.k:
                self.target_p.append(p.copy())
        if not outcome.settled:
            self.unsettled_u.append(np.asarray(u, dtype=np.float64))
        keep = bool(outcome.settled) or not self.method.skip_unsettled
        if keep:
            x = np.asarray(outcome.x, dtype=np.float64).reshape(self.d)
            self.plugins.forward.add(np.asarray(u, dtype=np.float64), x)
            self.data_u.append(np.asarray(u, dtype=np.float64))
            self.data_x.append(x)
            if self.k:
                self.data_p.append(p.copy())
        return keep

    def _learn(self) -> float:
        """Re-estimate ``X~_c`` on the integral grid and train the inverse (5.81); the last loss (NaN: no data)."""
        if not self.data_x:
            return float("nan")
        reachable = self.estimate_reachable(self.integral_grid)
        self.last_reachable = reachable
        points = training_points(
            self.integral_grid, self.training_mask(reachable), self.data_rows(), self.method.use_integral
        )
        if self.k:
            points = self.parameter_training_points(self.training_mask(reachable))
        inverse = self.plugins.inverse
        ground = inverse.ground_command if self.k and isinstance(inverse, HasTaskParameters) else None
        direct = self._direct_term(len(points)) if self.method.direct_weight > 0 else None
        self.last_direct_rows = 0 if direct is None else len(direct.rows)
        objective = InverseObjective(
            self.plugins.forward,
            self.bound,
            self.method.eta,
            self.d,
            self.method.use_bound,
            self.device,
            ground,
            direct,
        )
        return float(inverse.train(objective, as_tensor(points, self.device), self.method.epochs))

    def _direct_term(self, n_points: int) -> DirectTerm | None:
        """This round's direct-inverse term (``method.direct_weight``) over the data rows of the training points."""
        data_rows = self.data_rows()
        return direct_term(
            self.plugins.forward,
            self.plugins.inverse,
            data_rows,
            np.asarray(self.data_u).reshape(-1, self.m),
            n_points - len(data_rows),  # the data rows come last (training_points, parameter_training_points)
            n_points,
            self.method.c,
            self.method.direct_weight,
            self.d,
            self.device,
        )

    def parameter_training_points(self, mask: np.ndarray) -> np.ndarray:
        """The training set of a parameter-dependent inverse: ``(X~_c ∪ D_X) x P~`` and the data ``(x_i, p_i)``.

        (5.101) integrates over all of ``P``: every ``x`` that is reachable at some level of ``p`` (the
        union of ``mask`` over the levels) is trained at every level, and so is every datum's ``x``.
        Without this the inverse would be trained only where ``X~_c`` already holds ``(x, p)``, that is
        at the ``p`` of the first data, and the explorers would never find ``p`` levels it reaches.
        """
        levels = self.integral_grid[: self.method.parameter_levels**self.k, self.d :]
        n_levels = len(levels)
        per_x = mask.reshape(-1, n_levels).any(axis=1)  # C order: the parameters vary fastest
        grid_x = self.integral_grid[::n_levels, : self.d]
        data_rows = self.data_rows()
        base = grid_x[per_x] if self.method.use_integral else grid_x[:0]
        xs = np.concatenate([base, data_rows[:, : self.d]], axis=0)
        product = np.concatenate([np.repeat(xs, n_levels, axis=0), np.tile(levels, (len(xs), 1))], axis=1)
        return np.concatenate([product, data_rows], axis=0)

    def training_mask(self, reachable: np.ndarray) -> np.ndarray:
        """The integral-grid points (5.81) runs over: ``reachable`` (``X~_c``), or with ``method.training_set =
        "explorer"`` the explorer's own estimate (5.107, e.g. the GP classifier's ``X_g``)."""
        explorer = self.plugins.explorer
        if self.method.training_set == "explorer" and isinstance(explorer, EstimatesReachableSet):
            points = self.integral_grid if self.space is None else self.space.to_explorer(self.integral_grid)
            mask = explorer.reachable_set(self.exploration_context(), points)
            return np.asarray(mask, dtype=bool).reshape(len(self.integral_grid))
        return reachable

    def estimate_reachable(self, grid: np.ndarray) -> np.ndarray:
        """``X~_c`` mask on ``grid`` (5.80); the bound term only where the residual is below c."""
        return reachable_mask(grid, self.plugins.inverse, self.plugins.forward, self.bound, self.method.c, self.device)

    # ------------------------------------------------------------------ state
    def state(self) -> tuple[dict[str, dict[str, np.ndarray]], dict[str, Any]]:
        states = {
            "forward": self.plugins.forward.state_dict(),
            "inverse": self.plugins.inverse.state_dict(),
            "explorer": self.plugins.explorer.state_dict(),
        }
        if isinstance(self.plugins.plant, HasState):
            states["plant"] = self.plugins.plant.state_dict()
        extra = {
            "n_rows": self.n_rows,
            "rng_explorer": self.explorer_rng.bit_generator.state,
            "rng_noise": self.noise_rng.bit_generator.state,
            "last_reachable": np.flatnonzero(self.last_reachable).tolist(),
            "beta": self.beta.tolist(),
            "beta_explore": self.beta_explore.tolist(),
            "floor": self.floor.tolist(),
            "noise_scale": self.noise_scale,
            "prediction_errors": list(self.prediction_errors),
            "target_misses": list(self.target_misses),
            "refining_since": -1 if self.refining_since is None else int(self.refining_since),
        }
        return states, extra

    def restore(
        self, states: dict[str, dict[str, np.ndarray]], extra: dict[str, Any], rows: dict[str, np.ndarray]
    ) -> None:
        """Return to the state after ``extra['n_rows']`` rows of ``rows`` (a checkpoint)."""
        n = int(extra["n_rows"])
        self.plugins.forward.load_state_dict(states.get("forward", {}))
        self.plugins.inverse.load_state_dict(states.get("inverse", {}))
        self.plugins.explorer.load_state_dict(states.get("explorer", {}))
        if isinstance(self.plugins.plant, HasState) and "plant" in states:
            self.plugins.plant.load_state_dict(states["plant"])
        self.explorer_rng.bit_generator.state = extra["rng_explorer"]
        self.noise_rng.bit_generator.state = extra["rng_noise"]
        self.noise_scale = float(extra.get("noise_scale", 1.0))
        self._noisy_rows = set()
        self._target_rows = set()
        self.prediction_errors = [float(v) for v in extra.get("prediction_errors", [])]
        self.target_misses = [float(v) for v in extra.get("target_misses", [])]
        since = int(extra.get("refining_since", -1))
        self.refining_since = None if since < 0 else since
        in_data = rows["in_data"][:n]
        self.data_u = list(rows["u"][:n][in_data])
        self.data_x = list(rows["x"][:n][in_data])
        if self.k:
            stored = rows.get("parameters")
            params = (
                np.tile(self.default_parameters, (n, 1))
                if stored is None
                else np.asarray(stored[:n]).reshape(n, self.k)
            )
            self.data_p = list(params[in_data])
        self.unsettled_u = list(rows["u"][:n][~np.asarray(rows["settled"][:n], dtype=bool)])
        targets = rows["target"][:n]
        has_target = ~np.any(np.isnan(targets), axis=1)
        self.targets = list(targets[has_target])
        if self.k:
            self.target_p = list(params[has_target])
        self.n_rows = n
        self.last_reachable = np.zeros(len(self.integral_grid), dtype=bool)
        self.last_reachable[np.asarray(extra.get("last_reachable", []), dtype=int)] = True
        self.refresh_beta()
