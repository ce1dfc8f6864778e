"""Task parameters in the core (thesis 5.6): at p = 0 the objective (5.93)/(5.101) is (5.81) exactly, and
the estimate of a row ``(x, p)`` compares ``phi`` with ``x`` alone."""

from __future__ import annotations

import numpy as np
import torch

from aiml.method.estimate import error_estimate
from aiml.method.objective import InverseObjective
from aiml.protocols import PluginContext, Problem
from aiml.testing.fakes import ClosedFormForward
from aiml.types import Box

PROBLEM = Problem(limits=Box.unit(2), bounding_box=Box((-1.0, -1.0), (1.0, 1.0)))


def _forward() -> ClosedFormForward:
    forward = ClosedFormForward(
        ClosedFormForward.Config(map="two-link"), PluginContext(rng=np.random.default_rng(0), problem=PROBLEM)
    )
    rng = np.random.default_rng(1)
    u = rng.random((6, 2))
    forward.fit(u, rng.random((6, 2)))
    return forward


def _ground(p: torch.Tensor) -> torch.Tensor:
    return p[:, :1] * torch.ones(2, dtype=torch.float64)


def test_objective_at_p_zero_is_the_plain_objective_bit_for_bit():
    forward = _forward()
    rng = np.random.default_rng(2)
    u = torch.as_tensor(rng.random((40, 2)))
    x = torch.as_tensor(rng.uniform(-1, 1, (40, 2)))
    rows = torch.cat([x, torch.zeros(40, 1, dtype=torch.float64)], dim=1)
    for use_bound in (True, False):
        plain = InverseObjective(forward, [0.7, 0.4], 1e-2, 2, use_bound)(u, x)
        with_p = InverseObjective(forward, [0.7, 0.4], 1e-2, 2, use_bound, ground=_ground)(u, rows)
        assert torch.equal(plain, with_p)


def test_objective_pulls_towards_the_ground_level_p():
    """(5.100): the regulariser is eta ||u - p||^2, so it is 0 for u = p 1 and grows away from it."""
    forward = _forward()
    x = torch.zeros(1, 2, dtype=torch.float64)
    rows = torch.tensor([[0.0, 0.0, 0.3]], dtype=torch.float64)
    at_ground = torch.full((1, 2), 0.3, dtype=torch.float64)
    eta = 10.0
    objective = InverseObjective(forward, [0.0, 0.0], eta, 2, use_bound=False, ground=_ground)
    reach = ((forward.predict(at_ground) - x) ** 2).sum()
    assert torch.allclose(objective(at_ground, rows), reach)
    plain = InverseObjective(forward, [0.0, 0.0], eta, 2, use_bound=False)
    assert torch.allclose(plain(at_ground, x) - reach, torch.tensor(eta * 2 * 0.09, dtype=torch.float64))


class _ParameterInverse:
    """pi(x, p) = p + sigmoid(x): a fixed parameter-dependent map for the estimate."""

    def predict(self, x: torch.Tensor) -> torch.Tensor:
        return 0.5 * torch.sigmoid(x[:, :2]) + x[:, 2:3]


def test_estimate_of_x_p_rows_compares_phi_with_x_alone():
    forward = _forward()
    rows = np.array([[0.2, -0.1, 0.0], [0.4, 0.3, 0.1]])
    est = error_estimate(rows, _ParameterInverse(), forward, [0.5, 0.5])
    u = _ParameterInverse().predict(torch.as_tensor(rows))
    phi = forward.predict(u).numpy()
    np.testing.assert_allclose(est.residual, np.linalg.norm(phi - rows[:, :2], axis=1))
    assert est.u.shape == (2, 2)
