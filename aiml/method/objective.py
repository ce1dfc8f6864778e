"""The inverse-model learning objective (5.81) and its ablations (6.1), (6.3).

For training points ``x in X~_c ∪ D_X`` and ``u = pi(x)``::

    L = sum_x ||phi(u) - x||^2 + sum_i beta_i^2 s_i(u)^2 + eta ||u||^2        (5.81)

(with a jitter floor ``f``, :class:`~aiml.method.estimate.ErrorBound`, the middle term is
``sum_i (beta_i s_i(u) + f_i)^2``, the square of the bound the estimate uses.)

The first term makes ``pi`` a right inverse of the learned forward model, the second keeps
it where the forward model is certain (an upper bound of the true reaching error, Thm
5.21), the third picks low commands among the infinitely many inverses (Ex. 5.23).
Ablations: ``use_bound=False`` drops the second term (thesis 6.8.1), and the "no integral"
ablation (6.8.2) is a choice of training points (:func:`training_points`).

A parameter-dependent inverse (thesis 5.6, :class:`aiml.capabilities.HasTaskParameters`) is trained on
rows ``(x, p)``: the first two terms compare ``phi(u)`` with ``x``, and the third becomes
``eta ||u - g(p)||^2`` with ``g`` the inverse's ``ground_command`` ((5.93), (5.100); co-contraction:
``eta ||u - p||^2``, (5.101)). With ``g(0) = 0`` the objective at ``p = 0`` is (5.81) exactly.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from aiml.method.estimate import BoundLike, ErrorBound
from aiml.protocols import ForwardModel


class InverseObjective:
    """Callable ``loss(u, x) -> scalar`` of (5.81) through a fixed forward model."""

    def __init__(
        self,
        forward: ForwardModel,
        beta: BoundLike,
        eta: float,
        d: int,
        use_bound: bool = True,
        device: str = "cpu",
        ground: Callable[[torch.Tensor], torch.Tensor] | None = None,
    ) -> None:
        """``ground``: the inverse's ``ground_command(p)`` (5.100) for rows ``(x, p)``; ``None``: rows are ``x``."""
        self.forward = forward
        self.d = d
        self.bound = ErrorBound.of(beta, d)
        self.eta = float(eta)
        self.use_bound = use_bound
        self.ground = ground

    def __call__(self, u: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        if self.use_bound:
            phi, s = self.forward.predict_with_error_scale(u)
            bound = (self.bound.terms(s) ** 2).sum()
        else:
            phi, bound = self.forward.predict(u), u.new_zeros(())
        if self.ground is None:
            reach = ((phi - x) ** 2).sum()
            return reach + bound + self.eta * (u**2).sum()
        reach = ((phi - x[:, : self.d]) ** 2).sum()  # (5.101): the parameter part of the residual is 0
        return reach + bound + self.eta * ((u - self.ground(x[:, self.d :])) ** 2).sum()


def training_points(
    integral_grid: np.ndarray, reachable: np.ndarray, data_x: np.ndarray, use_integral: bool
) -> np.ndarray:
    """The points the sum of (5.81) runs over: ``X~_c ∪ D_X`` (or ``D_X`` alone, ablation 6.3).

    The data points are always included: they are surely reachable, and early on
    ``X~_c`` is empty (thesis 5.5.1).
    """
    if not use_integral:
        return np.asarray(data_x, dtype=np.float64)
    return np.concatenate([integral_grid[reachable], data_x], axis=0)
