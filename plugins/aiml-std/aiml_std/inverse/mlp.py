"""``mlp``: the thesis's inverse model, a feed-forward network trained with Adam (4.2, Def. 5.18).

``pi(x) = low + (high - low) * sigmoid(W3 relu(W2 relu(W1 x~ + b1) + b2) + b3)`` with the
input ``x~`` scaled from the bounding box to ``[-1, 1]^d``: the sigmoid output keeps every
command inside the plant's limits, and ``pi`` is defined on all of ``R^d`` (so the error
estimate can be evaluated anywhere, Thm 5.19). Training is full-batch: each "epoch" is
one Adam step on the whole objective (5.81), run after every new data point; the
optimiser's moments persist across points and are part of the checkpoint.

With ``widen_to`` the hidden layers grow from ``width`` to ``widen_to`` units after ``widen_after``
training rounds (one round per learner update). The new units start with zero outgoing weights
(and the old units receive nothing from them), so ``pi`` is exactly the same function at that
moment and the run's first rows are those of the narrow network; only the capacity to fit grows.
This is the zero-initialised variant of function-preserving widening (cf. Net2WiderNet, Chen,
Goodfellow and Shlens 2016, "Net2Net: accelerating learning via knowledge transfer", ICLR; their
copies of existing units would stay identical under Adam, whose step is invariant to the scale of
a gradient). Why (docs/results.md, 2026-12-21): inside X_c on sim-arm the 64-unit network misses by
2.5-3.6 mm in the forward model itself, where (5.81) allows a few hundredths of a millimetre.

The model also keeps an average of the network's parameters over the recent Adam steps (Polyak
averaging) while Adam trains the raw ones: with a constant learning rate the raw network's fit fluctuates
from one point to the next, and a run's result would depend on where it stops. The time constant is
``average_share`` x rounds x epochs steps (default 2 % of the run's history; ``average_steps`` fixes it),
and the average restarts from the network when it is widened. With ``average_use = "control"`` (the
default) the run itself (exploration, the training set ``X~_c``) uses the trained network and only what
reports the result uses the average (:class:`aiml.capabilities.HasControlInverse`), so the run's data are
exactly those of an unaveraged run; ``"everywhere"`` makes ``pi`` the average throughout.
"""

from __future__ import annotations

from collections.abc import Mapping
from itertools import pairwise
from typing import Any, Literal

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, Field, model_validator

from aiml.errors import UsageError
from aiml.protocols import InverseLoss, PluginContext, Problem, StateDict
from aiml.running.config import older_runs


class MLPInverse:
    """Neural inverse model ``pi: R^d -> U``."""

    class Config(BaseModel):
        model_config = ConfigDict(extra="forbid")

        width: int = Field(64, ge=1, le=4096, description="units per hidden layer (count)")
        hidden_layers: int = Field(2, ge=1, le=8, description="number of hidden ReLU layers (thesis: 2)")
        lr: float = Field(5e-4, gt=0, le=1.0, description="Adam learning rate alpha_pi (thesis 6.1: 5e-4)")
        scale_inputs: bool = Field(True, description="map the bounding box to [-1, 1]^d before the first layer")
        logit_limit: float = Field(
            7.0,
            gt=0.0,
            le=50.0,
            description="output pre-activations beyond +-limit are penalised (-): sigmoid(-7) ~ 1e-3 of the range; "
            "deeper in the sigmoid's tails the gradient vanishes (1e-13 at -30) and a command stuck at a "
            "limit could never come back (seen on sim-arm)",
        )
        logit_penalty: float = Field(
            1e-3,
            ge=0.0,
            description="weight of sum_points sum_inputs relu(|z| - logit_limit)^2 added to the objective (5.81) "
            "while training (x units squared per unit z^2); 0 = off",
        )
        widen_to: int | None = Field(
            256,
            ge=1,
            le=4096,
            description="units per hidden layer after `widen_after` training rounds (count); None (or = width) "
            "keeps the width. The widening keeps pi unchanged (new units start with zero outgoing weights). "
            "Default since 2026-12-21 (runs made before resume without it)",
            json_schema_extra=older_runs(None),
        )
        widen_after: int = Field(
            300,
            ge=0,
            description="training rounds (count; one per learner update, i.e. per data point at batch 1, "
            "bootstrap included) before the hidden layers grow to `widen_to`",
        )
        average_steps: int = Field(
            0,
            ge=0,
            le=1_000_000,
            description="time constant (Adam steps) of an exponential moving average of the network's "
            "parameters (Polyak averaging; Adam trains the raw ones), used where average_use says; 0 = the "
            "time constant comes from average_share instead; > 0 overrides average_share. Why: with a "
            "constant learning rate the raw network's miss in its own forward model moves by up to 2-3x "
            "between checkpoints 50 points apart (docs/learned-settings.md 6)",
        )
        average_share: float = Field(
            0.02,
            ge=0.0,
            le=1.0,
            description="the average's time constant as a share of the run's history: average_share x the "
            "training rounds so far (one per data point at batch 1) x epochs Adam steps (-; 0 and "
            "average_steps = 0: no average). Default since 2026-12-21 with average_use = 'control'",
            json_schema_extra=older_runs(0.0),
        )
        average_use: Literal["everywhere", "control"] = Field(
            "control",
            description="where pi is the average (average_steps / average_share): 'everywhere' = exploration, "
            "training set and control; 'control' = only what reports the run's result (evaluation, maps, "
            "coverage, experiments: aiml.capabilities.HasControlInverse), so the run collects exactly the "
            "data of an unaveraged run. Default 'control' since 2026-12-21: from the first row 'everywhere' "
            "made sim-arm's exploration worse (docs/learned-settings.md 6)",
            json_schema_extra=older_runs("everywhere"),
        )
        initial_output: Literal["u0", "centre"] = Field(
            "u0",
            description="what pi outputs before any training: the plant's u0 everywhere (output bias at "
            "logit(u0); the bootstrap then explores around u0, where the first data "
            "are) or the centre of the limits (PyTorch's default initialisation, sigmoid(~0))",
        )

        @model_validator(mode="after")
        def _no_widening_is_none(self) -> MLPInverse.Config:
            """``widen_to = width`` (how a TOML file, which has no null, says "no widening") is stored as None."""
            if self.widen_to == self.width:
                self.widen_to = None
            return self

        @property
        def averaging(self) -> bool:
            """Whether pi is a parameter average (``average_steps`` or ``average_share`` set)."""
            return self.average_steps > 0 or self.average_share > 0.0

    def __init__(self, config: Config, ctx: PluginContext) -> None:
        if ctx.problem is None:
            raise UsageError("mlp inverse model needs the plant's limits and bounding box")
        self.config = config
        self.device = torch.device(ctx.device)
        problem = ctx.problem
        dd = dict(dtype=torch.float64, device=self.device)
        self._low = torch.as_tensor(problem.limits.low_array, **dd)
        self._span = torch.as_tensor(problem.limits.width, **dd)
        box = problem.bounding_box
        self._x_centre = torch.as_tensor((box.low_array + box.high_array) / 2, **dd)
        self._x_half = torch.as_tensor(box.width / 2, **dd)
        if config.widen_to is not None and config.widen_to < config.width:
            raise UsageError(f"inverse.widen_to = {config.widen_to} is narrower than inverse.width = {config.width}")
        self._d_in, self._m, self._seed = problem.d, problem.m, int(ctx.torch_seed)
        self._rounds: int | None = 0  # training rounds so far (None: unknown, from an older checkpoint)
        self.net = self._build(config.width)
        generator = torch.Generator().manual_seed(self._seed)
        with torch.no_grad():  # PyTorch's default init, but from the run's own generator
            for layer in self.net:
                if isinstance(layer, torch.nn.Linear):
                    bound = 1.0 / np.sqrt(layer.in_features)
                    for tensor in (layer.weight, layer.bias):
                        draw = torch.empty(tensor.shape, dtype=torch.float64)
                        tensor.copy_(draw.uniform_(-bound, bound, generator=generator))
            if config.initial_output == "u0" and problem.u0 is not None:
                self._start_at(np.asarray(problem.u0, dtype=np.float64), problem)
        self.optimizer = torch.optim.Adam(self.net.parameters(), lr=config.lr)
        self._average: torch.nn.Sequential | None = None  # the averaged network (``average_steps``)
        self._average_updates = 0  # Adam steps averaged since the average (re)started

    def _build(self, width: int) -> torch.nn.Sequential:
        """``hidden_layers`` ReLU layers of ``width`` units and a linear output layer, float64 on the device."""
        layers: list[torch.nn.Module] = []
        sizes = [self._d_in] + [width] * self.config.hidden_layers
        for fan_in, fan_out in pairwise(sizes):
            layers += [torch.nn.Linear(fan_in, fan_out), torch.nn.ReLU()]
        layers.append(torch.nn.Linear(sizes[-1], self._m))
        return torch.nn.Sequential(*layers).to(dtype=torch.float64, device=self.device)

    @property
    def hidden_width(self) -> int:
        """Units per hidden layer now (``width``, or ``widen_to`` once widened)."""
        first = self.net[0]
        assert isinstance(first, torch.nn.Linear)
        return int(first.out_features)

    def widen(self, width: int) -> None:
        """Grow every hidden layer to ``width`` units without changing ``pi`` (see the module docstring).

        New units get PyTorch's default uniform incoming weights and biases from a generator seeded by
        the run (so a resumed run widens identically); their outgoing weights, and the old units'
        weights from them, are zero. Adam's moments of the old entries are kept, the new ones start at 0.
        """
        old_width = self.hidden_width
        if width <= old_width:
            return
        with torch.random.fork_rng(devices=[]):  # the layers' own default init must not move the global RNG
            old, new = self.net, self._build(width)
        generator = torch.Generator().manual_seed(self._seed + 7919 * width)
        linears = [layer for layer in new if isinstance(layer, torch.nn.Linear)]
        old_linears = [layer for layer in old if isinstance(layer, torch.nn.Linear)]
        with torch.no_grad():
            for layer, before in zip(linears, old_linears, strict=True):
                rows, cols = before.weight.shape
                bound = 1.0 / np.sqrt(layer.in_features)
                weight, bias = (
                    torch.empty(t.shape, dtype=torch.float64)
                    .uniform_(-bound, bound, generator=generator)
                    .to(self.device)
                    for t in (layer.weight, layer.bias)
                )
                weight[:rows, cols:] = 0.0  # the old units (and the outputs) receive nothing from new units
                weight[:rows, :cols] = before.weight
                bias[:rows] = before.bias
                layer.weight.copy_(weight)
                layer.bias.copy_(bias)
        self.net = new
        if self._average is not None:  # the average restarts from the widened network (documented above)
            self._average, self._average_updates = None, 0
        previous = self.optimizer
        self.optimizer = torch.optim.Adam(self.net.parameters(), lr=self.config.lr)
        for param, target in zip(old.parameters(), self.net.parameters(), strict=True):  # the same order
            slot = previous.state.get(param)
            if not slot:
                continue
            grown = {}
            for key in ("exp_avg", "exp_avg_sq"):
                value = torch.zeros_like(target)
                value[tuple(slice(0, n) for n in slot[key].shape)] = slot[key]
                grown[key] = value
            self.optimizer.state[target] = {"step": slot["step"].clone(), **grown}

    def _start_at(self, u0: np.ndarray, problem: Problem) -> None:
        """Make ``pi(x) ~ u0`` for every ``x`` in the box: the output bias at ``logit(u0)``.

        Why: with PyTorch's default initialisation ``pi(x) ~ (low + high) / 2``, which on sim-arm lies
        ~5 kernel length-scales from ``u0``; there the error-bound term of (5.81) is flat (``s ~ 1``,
        zero gradient), and the bootstrap's commands land in a co-contracted corner far from the data.
        """
        last = self.net[-1]
        unit = np.clip((u0 - problem.limits.low_array) / problem.limits.width, 1e-3, 1 - 1e-3)
        last.bias.copy_(torch.as_tensor(np.log(unit / (1 - unit)), dtype=torch.float64))

    def _logits(self, x: torch.Tensor, net: torch.nn.Module | None = None) -> torch.Tensor:
        if self.config.scale_inputs:
            x = (x - self._x_centre) / self._x_half
        return (self.net if net is None else net)(x)

    def _command(self, logits: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """The command ``(N, m)`` for output pre-activations ``logits`` at inputs ``x``: inside the limits."""
        return self._low + self._span * torch.sigmoid(logits)

    def predict(self, x: torch.Tensor) -> torch.Tensor:
        """``pi(x)``: ``(N, d)`` -> ``(N, m)``, strictly inside the limits (the averaged network, if any,
        unless ``average_use = "control"``)."""
        if self._average is not None and self.config.average_use == "everywhere":
            return self.predict_averaged(x)
        return self._command(self._logits(x), x)

    def predict_averaged(self, x: torch.Tensor) -> torch.Tensor:
        """``pi(x)`` of the parameter average (the trained network while there is none)."""
        if self._average is None:
            return self._command(self._logits(x), x)
        return self._command(self._logits(x, self._average), x)

    def control_inverse(self) -> MLPInverse | AveragedInverse:
        """The inverse to control with (:class:`aiml.capabilities.HasControlInverse`): the model itself, or with
        ``average_use = "control"`` a view whose ``predict`` is the parameter average's."""
        if self.config.average_use == "control" and self.config.averaging:
            return AveragedInverse(self)
        return self

    def _average_time_constant(self, epochs: int) -> float:
        """The average's time constant ``K`` in Adam steps: ``average_steps`` if set, else ``average_share`` x
        rounds x ``epochs`` (at least one step); 0 when pi is not averaged."""
        if self.config.average_steps > 0:
            return float(self.config.average_steps)
        if self.config.average_share > 0.0:
            return max(1.0, self.config.average_share * ((self._rounds or 0) + 1) * epochs)
        return 0.0

    def _update_average(self, steps: float) -> None:
        """One step of the parameter average: ``a <- a + w (theta - a)``, ``w = max(1 / K, 1 / k)``.

        ``K`` is the time constant (:meth:`_average_time_constant`); ``k`` counts the steps since the
        average started, so the first ``K`` steps are a plain mean (no bias towards the starting weights),
        later ones an exponential moving average (Polyak & Juditsky 1992, *SIAM J. Control Optim.* 30(4);
        the moving-average form as in Izmailov et al. 2018).
        """
        if steps <= 0:
            return
        if self._average is None or self._average_updates == 0:
            with torch.random.fork_rng(devices=[]):
                self._average = self._build(self.hidden_width)
            self._average.load_state_dict(self.net.state_dict())
            self._average_updates = 1
            return
        self._average_updates += 1
        weight = max(1.0 / steps, 1.0 / self._average_updates)
        with torch.no_grad():
            for mean, param in zip(self._average.parameters(), self.net.parameters(), strict=True):
                mean.add_(param - mean, alpha=weight)

    def train(self, loss: InverseLoss, points: torch.Tensor, epochs: int) -> float:
        """``epochs`` full-batch Adam steps on ``loss(pi(points), points)`` plus the logit penalty;
        the last value of ``loss`` (without the penalty)."""
        value = float("nan")
        self._widen_when_due(epochs)
        limit, weight = self.config.logit_limit, self.config.logit_penalty
        average_steps = self._average_time_constant(epochs)
        for _ in range(epochs):
            self.optimizer.zero_grad(set_to_none=True)
            logits = self._logits(points)
            objective = loss(self._command(logits, points), points)
            total = objective
            if weight > 0.0:
                total = total + weight * (torch.relu(logits.abs() - limit) ** 2).sum()
            total.backward()
            self.optimizer.step()
            self._update_average(average_steps)
            value = float(objective.detach())
        self._rounds = (self._rounds or 0) + 1
        return value

    def _widen_when_due(self, epochs: int) -> None:
        """Widen to ``widen_to`` once ``widen_after`` rounds are done (also in a run branched or resumed later)."""
        if self._rounds is None:  # a checkpoint from before the counter: Adam counts epochs x rounds
            slot = self.optimizer.state.get(next(iter(self.net.parameters())))
            self._rounds = int(float(slot["step"])) // max(1, epochs) if slot else 0
        target = self.config.widen_to
        if target is not None and self._rounds >= self.config.widen_after and self.hidden_width < target:
            self.widen(target)

    # ------------------------------------------------------------------ state
    def state_dict(self) -> StateDict:
        state: StateDict = {f"net.{k}": v.detach().cpu().numpy().copy() for k, v in self.net.state_dict().items()}
        if self._rounds is not None:
            state["rounds"] = np.asarray(self._rounds, dtype=np.int64)
        if self._average is not None:
            averaged = self._average.state_dict().items()
            state.update({f"average.{k}": v.detach().cpu().numpy().copy() for k, v in averaged})
            state["average_updates"] = np.asarray(self._average_updates, dtype=np.int64)
        for i, param in enumerate(self.net.parameters()):
            slot = self.optimizer.state.get(param)
            if slot:
                state[f"adam.{i}.step"] = np.asarray(float(slot["step"]))
                state[f"adam.{i}.exp_avg"] = slot["exp_avg"].detach().cpu().numpy().copy()
                state[f"adam.{i}.exp_avg_sq"] = slot["exp_avg_sq"].detach().cpu().numpy().copy()
        return state

    def _tensors(self, state: Mapping[str, np.ndarray], prefix: str) -> dict[str, torch.Tensor]:
        """The entries of ``state`` whose key starts with ``prefix``, without it, as float64 tensors."""
        return {
            k[len(prefix) :]: torch.as_tensor(np.asarray(v), dtype=torch.float64, device=self.device)
            for k, v in state.items()
            if k.startswith(prefix)
        }

    def load_state_dict(self, state: Mapping[str, np.ndarray]) -> None:
        weights = self._tensors(state, "net.")
        stored_width = int(weights["0.weight"].shape[0]) if "0.weight" in weights else self.hidden_width
        if stored_width != self.hidden_width:  # a checkpoint from before or after a widening
            with torch.random.fork_rng(devices=[]):
                self.net = self._build(stored_width)
        self.net.load_state_dict(weights)
        self._rounds = int(np.asarray(state["rounds"])) if "rounds" in state else None
        average = self._tensors(state, "average.")
        self._average, self._average_updates = None, 0
        if average and self.config.averaging:  # else none is kept, or it starts at the next step
            with torch.random.fork_rng(devices=[]):
                self._average = self._build(stored_width)
            self._average.load_state_dict(average)
            self._average_updates = int(np.asarray(state["average_updates"]))
        self.optimizer = torch.optim.Adam(self.net.parameters(), lr=self.config.lr)
        for i, param in enumerate(self.net.parameters()):
            if f"adam.{i}.step" in state:
                moments = {
                    key: torch.as_tensor(
                        np.asarray(state[f"adam.{i}.{key}"]), dtype=torch.float64, device=self.device
                    ).clone()
                    for key in ("exp_avg", "exp_avg_sq")
                }
                self.optimizer.state[param] = {
                    "step": torch.tensor(float(np.asarray(state[f"adam.{i}.step"]))),
                    **moments,
                }


class AveragedInverse:
    """An :class:`MLPInverse` seen through its parameter average: ``predict`` is the average's, every other
    attribute (limits, task parameters, state) the model's own. What ``control_inverse()`` returns with
    ``average_use = "control"``."""

    def __init__(self, model: MLPInverse) -> None:
        self.model = model

    def predict(self, x: torch.Tensor) -> torch.Tensor:
        return self.model.predict_averaged(x)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.model, name)
