"""``mlp-cocontraction``: an inverse with a co-contraction parameter, ``pi~(x, p) = pi(x, p) + p`` (thesis 5.6.1).

``p in [0, p_max]`` is a ground level of every stimulation; the network ``pi(x, p)`` (the ``mlp``
architecture with ``(x, p)`` as its input) predicts the command above it. The command is

    u = g + (high - g) * sigmoid(z(x, p)),   g = low + p          (so pi(x, p) = u - p >= 0)

which keeps ``u`` inside ``[low + p, high]`` (inside the limits for every ``p``), and at ``p = 0`` is
exactly ``mlp``'s ``low + (high - low) * sigmoid(z)``. Trained by the core on (5.101):
``||phi(u) - x||^2 + sum beta_i^2 s_i(u)^2 + eta ||u - p||^2`` over ``X~_c x P~`` and the data
(:meth:`ground_command` is the ``p`` the regulariser pulls towards, (5.100)).
"""

from __future__ import annotations

import dataclasses

import torch
from pydantic import Field

from aiml.errors import UsageError
from aiml.protocols import PluginContext
from aiml.types import Box
from aiml_std.inverse.mlp import MLPInverse


class MLPCocontraction(MLPInverse):
    """Parameter-dependent inverse ``pi~: R^d x [0, p_max] -> U`` (:class:`aiml.protocols.HasTaskParameters`)."""

    class Config(MLPInverse.Config):
        p_max: float = Field(
            0.2,
            gt=0.0,
            lt=1.0,
            description="largest co-contraction ground level p (U units, a fraction of the limits' width): "
            "P = [0, p_max] (5.98). 0.2 leaves 80 % of every input's range above the ground level, so every "
            "posture the plain inverse reaches with stimulations up to 0.8 stays reachable at p_max",
        )

    def __init__(self, config: Config, ctx: PluginContext) -> None:
        problem = ctx.problem
        if problem is None:
            raise UsageError("mlp-cocontraction inverse model needs the plant's limits and bounding box")
        self.d = problem.d
        width = problem.limits.width
        self.parameter_box = Box((0.0,), (float(config.p_max),))
        box = problem.bounding_box
        wide = Box(box.low + self.parameter_box.low, box.high + self.parameter_box.high)
        super().__init__(config, dataclasses.replace(ctx, problem=dataclasses.replace(problem, bounding_box=wide)))
        self._ground_scale = torch.as_tensor(width, dtype=torch.float64, device=self.device)

    def _rows(self, x: torch.Tensor) -> torch.Tensor:
        """``(x, p)`` rows; plain ``x`` rows ``(N, d)`` are read as ``p = 0`` (the plain inverse's use)."""
        if x.shape[-1] == self.d:
            return torch.cat([x, x.new_zeros((*x.shape[:-1], 1))], dim=-1)
        return x

    def ground_command(self, parameters: torch.Tensor) -> torch.Tensor:
        """``g(p) = p`` in every input ``(N, m)`` (in U units: ``p`` times each input's range), 0 at ``p = 0``."""
        return parameters[:, :1] * self._ground_scale

    def _logits(self, x: torch.Tensor, net: torch.nn.Module | None = None) -> torch.Tensor:
        return super()._logits(self._rows(x), net)

    def _command(self, logits: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """``u = g + (high - g) sigmoid(z)``, ``g = low + p * range``: (5.98) kept inside the limits."""
        ground = self._low + self.ground_command(self._rows(x)[:, self.d :])
        return ground + (self._low + self._span - ground) * torch.sigmoid(logits)
