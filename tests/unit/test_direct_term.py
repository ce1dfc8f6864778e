"""The direct-inverse term (``method.direct_weight``): which data rows it takes, its weight, and that it
pulls the inverse out of a local minimum of (5.81) that the distal-teacher objective alone cannot leave."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from aiml.method.estimate import as_tensor, residual
from aiml.method.objective import InverseObjective, direct_term
from aiml.protocols import PluginContext, Problem
from aiml.testing.fakes import ClosedFormForward, SquashedLinearInverse
from aiml.types import Box


class TwoBumpForward:
    """``phi(u) = 0.6 g(u - 0.2) + g(u - 0.8)``, ``g(t) = exp(-t^2 / 0.05)`` (``m = d = 1``).

    ``x = 1`` is reached only near ``u = 0.8``; at ``u = 0.2`` the prediction ``0.6`` is a local
    maximum, so ``(phi(u) - 1)^2`` has a local minimum there that plain gradient descent keeps.
    """

    def predict(self, u: torch.Tensor) -> torch.Tensor:
        u = u.reshape(-1, 1)
        return 0.6 * torch.exp(-((u - 0.2) ** 2) / 0.05) + torch.exp(-((u - 0.8) ** 2) / 0.05)


def _stuck_inverse() -> SquashedLinearInverse:
    """``pi(x) = 0.2`` everywhere (``W = 0``), trained by gradient steps of size 1."""
    problem = Problem(limits=Box.unit(1), bounding_box=Box((0.0,), (1.2,)))
    inverse = SquashedLinearInverse(
        SquashedLinearInverse.Config(lr=1.0), PluginContext(rng=np.random.default_rng(0), problem=problem)
    )
    inverse.load_state_dict({"weight": np.zeros((1, 1)), "bias": np.array([np.log(0.2 / 0.8)])})
    return inverse


def _rounds(weight: float, rounds: int = 60, c: float = 0.05) -> tuple[float, int]:
    """Train the stuck inverse on the one datum ``(u, x) = (0.8, 1)`` for ``rounds`` rounds of 30 steps,
    choosing the direct term afresh each round as the learner does; ``pi(1)`` and the rows chosen last."""
    forward, inverse = TwoBumpForward(), _stuck_inverse()
    x, u = np.array([[1.0]]), np.array([[0.8]])
    chosen = 0
    for _ in range(rounds):
        direct = direct_term(forward, inverse, x, u, 0, 1, c, weight, d=1)  # type: ignore[arg-type]
        chosen = 0 if direct is None else len(direct.rows)
        objective = InverseObjective(forward, [0.0], 0.0, 1, use_bound=False, direct=direct)  # type: ignore[arg-type]
        inverse.train(objective, as_tensor(x), 30)
    with torch.no_grad():
        return float(inverse.predict(as_tensor(x))[0, 0]), chosen


def test_without_the_term_the_inverse_stays_in_the_local_minimum():
    u, _ = _rounds(0.0)
    assert abs(u - 0.2) < 0.01


def test_the_term_pulls_the_inverse_to_the_known_command_and_then_lets_go():
    u, chosen = _rounds(10.0)
    assert abs(u - 0.8) < 0.01
    assert chosen == 0  # reached: the row is no longer under the term


@pytest.fixture(scope="module")
def models():
    problem = Problem(limits=Box.unit(3), bounding_box=Box((-1.0, -1.0), (1.0, 1.0)))
    rng = np.random.default_rng(0)
    ctx = PluginContext(rng=rng, problem=problem)
    forward = ClosedFormForward(ClosedFormForward.Config(), ctx)
    U = rng.random((40, 3))
    X = forward.predict(torch.as_tensor(U)).numpy()
    X[::4] += 0.3  # a quarter of the rows: their own command misses them too
    forward.fit(U, X)
    return forward, SquashedLinearInverse(SquashedLinearInverse.Config(), ctx), U, X


def test_it_takes_the_rows_the_inverse_misses_that_their_own_command_reaches(models):
    forward, inverse, U, X = models
    c = 0.5
    missed = residual(X, inverse, forward)
    with torch.no_grad():
        hit = np.linalg.norm(forward.predict(torch.as_tensor(U)).numpy() - X, axis=1)
    expected = np.flatnonzero((missed >= c) & (hit < c))
    assert 0 < len(expected) < len(X)
    direct = direct_term(forward, inverse, X, U, offset=7, n_points=7 + len(X), c=c, weight=2.0, d=2)
    assert direct is not None
    assert np.array_equal(direct.rows.numpy(), expected + 7)
    np.testing.assert_array_equal(direct.commands.numpy(), U[expected])
    # at the round's start the term is w times the chosen rows' reach term
    u = torch.zeros((7 + len(X), 3), dtype=torch.float64)
    with torch.no_grad():
        u[7:] = inverse.predict(torch.as_tensor(X))
    assert float(direct(u)) == pytest.approx(2.0 * float((missed[expected] ** 2).sum()), rel=1e-12)


def test_it_is_off_at_weight_zero_and_refuses_a_mini_batch(models):
    forward, inverse, U, X = models
    assert direct_term(forward, inverse, X, U, 0, len(X), 0.5, 0.0, d=2) is None
    assert direct_term(forward, inverse, X, U, 0, len(X), 1e6, 1.0, d=2) is None  # every row reached
    direct = direct_term(forward, inverse, X, U, 0, len(X), 0.5, 1.0, d=2)
    assert direct is not None
    with pytest.raises(ValueError, match="all 40 training points"):
        direct(torch.zeros((10, 3), dtype=torch.float64))


class RecordingInverse(SquashedLinearInverse):
    """The fake inverse, remembering what each training call saw before its first step."""

    def train(self, loss, points, epochs):
        self.points = points.detach().cpu().numpy().copy()
        self.direct = loss.direct
        return super().train(loss, points, epochs)


def test_the_learner_puts_the_data_rows_it_misses_under_the_term():
    """Wiring: the chosen rows are the data rows (last in the training points) that pi misses by ``c`` or
    more, their commands the recorded ones; with ``direct_weight = 0`` the objective is (5.81) as is."""
    from aiml.method.learner import ActiveLearner
    from aiml.running.assemble import Plugins, seed_streams
    from aiml.running.config import MethodConfig
    from aiml.testing.fakes import RandomGridExplorer, TwoLinkFakePlant

    def learner(weight):
        ctx = PluginContext(rng=np.random.default_rng(0))
        plant = TwoLinkFakePlant(TwoLinkFakePlant.Config(), ctx)
        problem = Problem(limits=plant.limits, bounding_box=plant.bounding_box, u0=tuple(plant.u0))
        ctx = PluginContext(rng=np.random.default_rng(0), problem=problem)
        forward = ClosedFormForward(ClosedFormForward.Config(map="two-link"), ctx)  # the plant's exact truth
        inverse = RecordingInverse(RecordingInverse.Config(), ctx)
        explorer = RandomGridExplorer(RandomGridExplorer.Config(), ctx)
        plugins = Plugins(plant, forward, inverse, explorer, problem, seed_streams(0))
        method = MethodConfig(beta=1.0, c=0.05, integral_grid=12, explore_grid=20, epochs=2, n_noisy=2)
        return ActiveLearner(plugins, method.model_copy(update={"direct_weight": weight}))

    for weight in (0.0, 1.0):
        active = learner(weight)
        before = None
        for _ in range(6):
            proposal = active.propose()
            before = active.plugins.inverse.state_dict()
            active.tell(proposal.u, proposal.target, active.plugins.plant.apply(proposal.u))
        inverse = active.plugins.inverse
        if weight == 0.0:
            assert inverse.direct is None and active.last_direct_rows == 0
            continue
        data_x, data_u = np.asarray(active.data_x), np.asarray(active.data_u)
        probe = RecordingInverse(
            RecordingInverse.Config(), PluginContext(rng=np.random.default_rng(0), problem=active.plugins.problem)
        )
        probe.load_state_dict(before)  # pi as it was when the last round chose its rows
        missed = np.flatnonzero(residual(data_x, probe, active.plugins.forward) >= 0.05)
        assert len(missed) > 0 and active.last_direct_rows == len(missed)
        offset = len(inverse.points) - len(data_x)
        assert np.array_equal(inverse.direct.rows.numpy(), missed + offset)
        np.testing.assert_array_equal(inverse.points[offset:], data_x)
        np.testing.assert_array_equal(inverse.direct.commands.numpy(), data_u[missed])
