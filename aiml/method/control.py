"""The command a run controls with: ``pi(x)`` refined in the forward model (beyond the thesis).

The thesis controls with the inverse model alone, ``u = pi(x)``, and bounds its error by (5.71),
``eps(x) = ||phi(pi(x)) - x|| + ||beta s(pi(x)) + f||``. The residual ``||phi(pi(x)) - x||`` is the
inverse's own fitting error: a network trained on (5.81) by a few Adam steps per point never drives
it to zero, while the forward model near the data is much more accurate than that (on sim-arm at
600 points, 5 seeds, the median grid137 error of ``pi`` is 1.6-3.3 mm, that of commands refined by one
step 0.16-0.35 mm; docs/results.md).

:class:`RefinedControl` therefore takes ``pi(x)`` as the start of a few projected Gauss-Newton
(Levenberg-Marquardt) steps on ``||phi(u) - x||`` inside the command limits and, per target,
applies the iterate with the smallest estimate (5.71). ``pi(x)`` itself is one of the iterates,
so the estimate of the applied command is never larger than ``pi``'s, and it stays an upper bound
of the true error for the same reason as (5.71) does: Thm 5.19 bounds ``||phi_hat(u) - phi(u)||``
by ``beta s(u)`` at *every* command ``u``, not only at ``u = pi(x)``. What the choice adds is a
selection effect: of several commands the one whose bound is smallest is taken, so where the
bound is heuristic (a calibrated ``beta``, docs/learned-settings.md) a command at which the model is
wrong is slightly more likely to be taken; the evaluation's "bound holds" figure measures it.

With ``branches = K > 0`` the ``K`` data commands whose outcomes lie nearest the target are refined
in the same way and compete too: a redundant plant reaches some configurations on another branch
of commands than the one ``pi`` follows, and the data hold that branch's commands (on sim-arm the
lower tail of the reachable set needs the elbow extensor at full activation, which ``pi`` leaves
at 0.01-0.06; docs/results.md).

An inverse with task parameters (thesis 5.6) is not refined: its command for ``(x, p)`` is meant to
realise the co-contraction ``p`` too, which ``||phi(u) - x||`` does not see.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import ClassVar, Literal

import numpy as np
import torch

from aiml.method.estimate import ErrorBound, as_tensor, outcome_part
from aiml.protocols import ForwardModel, InverseLoss, InverseModel, StateDict
from aiml.types import Box

#: Levenberg-Marquardt damping, relative to the mean eigenvalue ``trace(J J^T) / d`` of each point's
#: Gauss-Newton matrix: scale-free (the same in metres or radians), and small enough that a step is
#: the Gauss-Newton step where ``J`` has full rank.
RELATIVE_DAMPING = 1e-3


@dataclass
class RefinedControl:
    """``pi(x)`` (and with ``branches`` the nearest data commands) refined by ``steps`` Gauss-Newton steps in the
    forward model; per target the iterate with the smallest estimate (5.71) is the command.

    An :class:`aiml.protocols.InverseModel` for whatever applies commands or estimates their error
    (evaluation, maps, experiments); training stays with ``inverse``.
    """

    inverse: InverseModel
    forward: ForwardModel
    bound: ErrorBound
    limits: Box
    steps: int
    branches: int = 0
    data_u: np.ndarray | None = None  # (n, m): the commands of the data (for ``branches``)
    data_x: np.ndarray | None = None  # (n, d): their outcomes
    select: Literal["estimate", "residual"] = "estimate"  # what picks the iterate: (5.71), or its first term alone

    Config: ClassVar[type] = type(None)

    @torch.no_grad()
    def predict(self, x: torch.Tensor) -> torch.Tensor:
        """The refined commands ``(N, m)`` for targets ``x`` ``(N, d)``."""
        starts = [self.inverse.predict(x)]
        starts += self._branch_starts(x)
        best_u, best_eps = starts[0], self._estimate(starts[0], x)
        low = torch.as_tensor(self.limits.low_array, dtype=x.dtype, device=x.device)
        high = torch.as_tensor(self.limits.high_array, dtype=x.dtype, device=x.device)
        for index, u in enumerate(starts):
            if index > 0:  # a data command itself competes too (pi(x) already does)
                best_u, best_eps = self._keep_better(best_u, best_eps, u, x)
            for _ in range(self.steps):
                u = self._gauss_newton_step(u, x, low, high)
                best_u, best_eps = self._keep_better(best_u, best_eps, u, x)
        return best_u

    def _branch_starts(self, x: torch.Tensor) -> list[torch.Tensor]:
        """The commands of the ``branches`` data rows nearest each target, one ``(N, m)`` tensor per rank."""
        if self.branches <= 0 or self.data_x is None or self.data_u is None or len(self.data_x) == 0:
            return []
        from scipy.spatial import cKDTree

        k = min(self.branches, len(self.data_x))
        _, nearest = cKDTree(self.data_x).query(x.cpu().numpy()[:, : self.data_x.shape[1]], k=k)
        nearest = np.asarray(nearest).reshape(len(x), k)
        return [as_tensor(self.data_u[nearest[:, rank]], x.device) for rank in range(k)]

    def _estimate(self, u: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """(5.71) at command ``u`` for target ``x``: ``||phi(u) - x|| + ||beta s(u) + f||`` ``(N,)``; with
        ``select = "residual"`` only ``||phi(u) - x||`` (no error scale: the cheap choice an explorer's map uses)."""
        if self.select == "residual":
            phi = self.forward.predict(u)
            miss: torch.Tensor = torch.linalg.vector_norm(phi - outcome_part(x, phi), dim=-1)
            return miss
        phi, s = self.forward.predict_with_error_scale(u)
        residual: torch.Tensor = torch.linalg.vector_norm(phi - outcome_part(x, phi), dim=-1)
        return residual + self.bound.norm(s)

    def _keep_better(
        self, best_u: torch.Tensor, best_eps: torch.Tensor, u: torch.Tensor, x: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        eps = self._estimate(u, x)
        better = eps < best_eps
        return torch.where(better[:, None], u, best_u), torch.where(better, eps, best_eps)

    def _gauss_newton_step(
        self, u: torch.Tensor, x: torch.Tensor, low: torch.Tensor, high: torch.Tensor
    ) -> torch.Tensor:
        """One damped Gauss-Newton step on ``||phi(u) - x||^2`` per row, projected onto the limits.

        ``u + J^T (J J^T + lambda I)^-1 (x - phi(u))`` with ``J = d phi / d u`` ``(d, m)`` per row (``d <= m``
        for a redundant plant: the minimum-norm step), ``lambda`` = :data:`RELATIVE_DAMPING` x ``trace(J J^T) / d``.
        """
        with torch.enable_grad():
            point = u.detach().clone().requires_grad_(True)
            phi = self.forward.predict(point)
            d = phi.shape[1]
            rows = [torch.autograd.grad(phi[:, j].sum(), point, retain_graph=j < d - 1)[0] for j in range(d)]
        jacobian = torch.stack(rows, dim=1)  # (N, d, m)
        gram = jacobian @ jacobian.transpose(1, 2)
        scale = torch.diagonal(gram, dim1=1, dim2=2).mean(dim=1).clamp_min(torch.finfo(u.dtype).tiny)
        eye = torch.eye(d, dtype=u.dtype, device=u.device)
        damped = gram + RELATIVE_DAMPING * scale[:, None, None] * eye
        residual = (outcome_part(x, phi) - phi).detach()
        step = (jacobian.transpose(1, 2) @ torch.linalg.solve(damped, residual[..., None]))[..., 0]
        return torch.clamp(u + step, low, high)

    # the InverseModel members a controller does not have: it is not trained or stored itself
    def train(self, loss: InverseLoss, points: torch.Tensor, epochs: int) -> float:
        raise TypeError("a RefinedControl is not trained: train its inverse")

    def state_dict(self) -> StateDict:
        return {}

    def load_state_dict(self, state: Mapping[str, np.ndarray]) -> None:
        if state:
            raise TypeError("a RefinedControl has no state of its own")
