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

An optional direct-inverse term (``method.direct_weight``, not in the thesis; :class:`DirectTerm`)
adds ``sum_i w_i ||pi(x_i) - u_i||^2`` over the data rows that the inverse misses although their
own command reaches them in the forward model. (5.81) teaches ``pi`` only through ``phi`` (a
distal teacher, Jordan & Rumelhart 1992) and can sit in a local minimum where ``pi(x_i)`` misses
``x_i`` by many ``c`` while the known ``u_i`` hits it; the term pulls ``pi`` towards ``u_i`` there
and lets go once the row is reached (the rows are chosen afresh each round).

A parameter-dependent inverse (thesis 5.6, :class:`aiml.capabilities.HasTaskParameters`) is trained on
rows ``(x, p)``: the first two terms compare ``phi(u)`` with ``x``, and the third becomes
``eta ||u - g(p)||^2`` with ``g`` the inverse's ``ground_command`` ((5.93), (5.100); co-contraction:
``eta ||u - p||^2``, (5.101)). With ``g(0) = 0`` the objective at ``p = 0`` is (5.81) exactly.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from aiml.method.estimate import BoundLike, ErrorBound, as_tensor
from aiml.protocols import ForwardModel, InverseModel


@dataclass(frozen=True)
class DirectTerm:
    """``sum_j w_j ||u[rows_j] - commands_j||^2``: the direct-inverse term over chosen training rows.

    Attributes:
        rows: indices ``(r,)`` of the chosen rows in the training points.
        commands: the rows' known commands ``u_i`` ``(r, m)``.
        weights: ``w_j`` ``(r,)`` (x units squared per command unit squared).
        n_points: how many training points the loss is evaluated on: the term compares rows by
            position, so the inverse must pass all of them at once (as :class:`~aiml.protocols.InverseModel`
            ``.train`` says).
    """

    rows: torch.Tensor
    commands: torch.Tensor
    weights: torch.Tensor
    n_points: int

    def __call__(self, u: torch.Tensor) -> torch.Tensor:
        if u.shape[0] != self.n_points:
            raise ValueError(
                f"method.direct_weight > 0 needs the loss on all {self.n_points} training points at once, "
                f"got {u.shape[0]} rows: an inverse that trains in mini-batches cannot use the direct term "
                "(set method.direct_weight = 0)"
            )
        return (self.weights * ((u[self.rows] - self.commands) ** 2).sum(dim=-1)).sum()


def direct_term(
    forward: ForwardModel,
    inverse: InverseModel,
    data_rows: np.ndarray,
    data_u: np.ndarray,
    offset: int,
    n_points: int,
    c: float,
    weight: float,
    d: int,
    device: str = "cpu",
) -> DirectTerm | None:
    """The direct-inverse term for this round, or ``None`` where no data row qualifies.

    A data row ``(x_i, u_i)`` (training point ``offset + i``) is chosen where the forward model
    says its command reaches it, ``||phi(u_i) - x_i|| < c``, but the inverse's does not,
    ``r_i = ||phi(pi(x_i)) - x_i|| >= c``. Its weight ``w r_i^2 / ||pi(x_i) - u_i||^2`` makes the
    term equal ``w`` times the row's reach term at the round's start, so ``w`` is dimensionless
    and the same on every plant (x and u units cancel).
    """
    if weight <= 0.0 or len(data_u) == 0:
        return None
    with torch.no_grad():
        rows_t, known = as_tensor(data_rows, device), as_tensor(data_u, device)
        x = rows_t[:, :d]
        own = inverse.predict(rows_t)
        missed = torch.linalg.vector_norm(forward.predict(own) - x, dim=-1)
        hit = torch.linalg.vector_norm(forward.predict(known) - x, dim=-1)
        gap = ((own - known) ** 2).sum(dim=-1)
        chosen = (missed >= c) & (hit < c) & (gap > 0)
        if not bool(chosen.any()):
            return None
        index = torch.nonzero(chosen).reshape(-1)
        weights = weight * missed[index] ** 2 / gap[index]
    return DirectTerm(index + offset, known[index], weights, n_points)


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
        direct: DirectTerm | None = None,
    ) -> None:
        """``ground``: the inverse's ``ground_command(p)`` (5.100) for rows ``(x, p)``; ``None``: rows are ``x``.
        ``direct``: the direct-inverse term (:func:`direct_term`), added to the loss; ``None``: (5.81) as is."""
        self.forward = forward
        self.d = d
        self.bound = ErrorBound.of(beta, d)
        self.eta = float(eta)
        self.use_bound = use_bound
        self.ground = ground
        self.direct = direct

    def __call__(self, u: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        if self.use_bound:
            phi, s = self.forward.predict_with_error_scale(u)
            bound = (self.bound.terms(s) ** 2).sum()
        else:
            phi, bound = self.forward.predict(u), u.new_zeros(())
        direct = self.direct(u) if self.direct is not None else u.new_zeros(())
        if self.ground is None:
            reach = ((phi - x) ** 2).sum()
            return reach + bound + direct + self.eta * (u**2).sum()
        reach = ((phi - x[:, : self.d]) ** 2).sum()  # (5.101): the parameter part of the residual is 0
        return reach + bound + direct + self.eta * ((u - self.ground(x[:, self.d :])) ** 2).sum()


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
