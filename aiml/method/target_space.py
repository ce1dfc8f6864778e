"""The target space of a parameter-dependent inverse (thesis 5.6): rows ``(x, p)``, what the explorers see.

With an inverse that has task parameters (:class:`aiml.capabilities.HasTaskParameters`, ``k`` of them)
the method explores and learns over ``X x P`` (5.92-5.97): every grid, datum and target is a row
``(x, p)`` of ``d + k`` numbers. Distances in that space (the fill distance (5.97), the trust region
``d_X``, the target separation ``d_T``) mix x units and p units, so the explorers see ``p`` scaled by
``method.parameter_scale`` (x units per unit of p): with the default ``"auto"`` one step between the
``method.parameter_levels`` levels of ``p`` is half a trust radius ``d_X``, so the grid points at the
next ``p`` level within ``0.87 d_X`` (in x) of a datum are inside its trust region, and a step in
``p`` weighs like a step of ``d_X / 2`` in ``x``. The
inverse itself always gets the real ``p``: :class:`ScaledParameterInverse` undoes the scaling for the
explorers' calls, and the learner converts the explorer's proposal back.

With ``k = 0`` none of this is used (the learner's rows are ``x`` and nothing is scaled).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import torch

from aiml.types import Box


def target_box(bounding_box: Box, parameter_box: Box | None) -> Box:
    """``bounding box x parameter box`` (5.92), or the bounding box."""
    if parameter_box is None:
        return bounding_box
    return Box(bounding_box.low + parameter_box.low, bounding_box.high + parameter_box.high)


def parameter_scale(setting: float | str, parameter_box: Box, levels: int, trust_radius: float) -> np.ndarray:
    """x units per unit of each parameter ``(k,)``: a number as set, or ``"auto"`` = ``(d_X / 2) / (level step)``."""
    if setting == "auto":
        step = parameter_box.width / (levels - 1)
        return np.asarray(0.5 * trust_radius / step, dtype=np.float64)
    return np.full(parameter_box.dim, float(setting))


class ScaledParameterInverse:
    """The inverse as the explorers see it: it takes ``(x, p * scale)`` rows and calls ``pi(x, p)``.

    Only :meth:`predict` is meant for explorers; training goes to the wrapped inverse directly.
    """

    def __init__(self, inverse: Any, d: int, scale: np.ndarray) -> None:
        self.inner = inverse
        self.Config = type(inverse).Config
        self.d = d
        self.scale = np.asarray(scale, dtype=np.float64)

    def predict(self, x: torch.Tensor) -> torch.Tensor:
        if x.shape[-1] == self.d:
            prediction: torch.Tensor = self.inner.predict(x)
            return prediction
        scale = torch.as_tensor(self.scale, dtype=x.dtype, device=x.device)
        scaled: torch.Tensor = self.inner.predict(torch.cat([x[..., : self.d], x[..., self.d :] / scale], dim=-1))
        return scaled

    def train(self, loss: Any, points: torch.Tensor, epochs: int) -> float:
        raise TypeError("explorers must not train the inverse")

    def state_dict(self) -> dict[str, np.ndarray]:
        state: dict[str, np.ndarray] = self.inner.state_dict()
        return state

    def load_state_dict(self, state: Mapping[str, np.ndarray]) -> None:
        raise TypeError("explorers must not load the inverse's state")


class TargetSpace:
    """Conversions between the learner's rows ``(x, p)`` and the explorers' ``(x, p * scale)``."""

    def __init__(self, d: int, bounding_box: Box, parameter_box: Box, scale: np.ndarray) -> None:
        self.d, self.k = d, parameter_box.dim
        self.box = target_box(bounding_box, parameter_box)
        self.factor = np.concatenate([np.ones(d), np.asarray(scale, dtype=np.float64).reshape(self.k)])
        self.explorer_box = Box(tuple(self.box.low_array * self.factor), tuple(self.box.high_array * self.factor))

    def to_explorer(self, rows: np.ndarray) -> np.ndarray:
        """``(N, d + k)`` rows with ``p`` scaled (a copy)."""
        scaled: np.ndarray = np.asarray(rows, dtype=np.float64).reshape(-1, self.d + self.k) * self.factor
        return scaled

    def from_explorer(self, row: np.ndarray) -> np.ndarray:
        """An explorer's ``(d + k,)`` row back in real units; a ``(d,)`` row is returned as it is."""
        row = np.asarray(row, dtype=np.float64).reshape(-1)
        if row.size != self.d + self.k:
            return row
        real: np.ndarray = row / self.factor
        return real
