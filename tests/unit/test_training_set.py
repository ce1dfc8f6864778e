"""``method.training_set``: the inverse is trained over ``X~_c`` or over the explorer's own reachable set (5.107)."""

from __future__ import annotations

import numpy as np
import pytest

from aiml.errors import UsageError
from aiml.method.learner import ActiveLearner
from aiml.protocols import EstimatesReachableSet, PluginContext, Problem
from aiml.running.assemble import Plugins, seed_streams
from aiml.running.config import MethodConfig
from aiml.testing.fakes import ClosedFormForward, RandomGridExplorer, SquashedLinearInverse, TwoLinkFakePlant


class HalfPlaneExplorer(RandomGridExplorer):
    """A fake with the capability: its reachable set is the half plane ``x_0 > median of the grid``."""

    def __init__(self, config, ctx):
        super().__init__(config, ctx)
        self.seen_n: list[int] = []

    def reachable_set(self, ctx, points):
        self.seen_n.append(len(ctx.data_x))
        return points[:, 0] > np.median(points[:, 0])


class RecordingInverse(SquashedLinearInverse):
    """The fake inverse, remembering the points of its last training call."""

    def train(self, loss, points, epochs):
        self.points = points.detach().cpu().numpy().copy()
        return super().train(loss, points, epochs)


def _learner(explorer_class, **method):
    ctx = PluginContext(rng=np.random.default_rng(0))
    plant = TwoLinkFakePlant(TwoLinkFakePlant.Config(), ctx)
    problem = Problem(limits=plant.limits, bounding_box=plant.bounding_box, u0=tuple(plant.u0))
    ctx = PluginContext(rng=np.random.default_rng(0), problem=problem)
    forward = ClosedFormForward(ClosedFormForward.Config(), ctx)
    inverse = RecordingInverse(RecordingInverse.Config(), ctx)
    explorer = explorer_class(explorer_class.Config(), ctx)
    plugins = Plugins(plant, forward, inverse, explorer, problem, seed_streams(0))
    config = MethodConfig(beta=1.0, c=0.05, integral_grid=12, explore_grid=20, epochs=2, n_noisy=2, **method)
    return ActiveLearner(plugins, config)


def _tell_three(learner):
    for _ in range(3):
        proposal = learner.propose()
        learner.tell(proposal.u, proposal.target, learner.plugins.plant.apply(proposal.u))


def test_training_over_the_explorers_set_keeps_xc_as_the_recorded_set():
    learner = _learner(HalfPlaneExplorer, training_set="explorer")
    assert isinstance(learner.plugins.explorer, EstimatesReachableSet)
    estimates: list[np.ndarray] = []  # X~_c as tell computed it, before training changed pi
    estimate = learner.estimate_reachable

    def recorded(grid):
        estimates.append(estimate(grid))
        return estimates[-1]

    learner.estimate_reachable = recorded
    _tell_three(learner)
    grid = learner.integral_grid
    half = grid[:, 0] > np.median(grid[:, 0])
    assert np.array_equal(learner.plugins.inverse.points, np.concatenate([grid[half], np.asarray(learner.data_x)]))
    assert learner.plugins.explorer.seen_n == [1, 2, 3]  # asked after each point, with that point in the data
    assert np.array_equal(learner.last_reachable, estimates[-1]), "last_reachable (the run file's X~_c) stays X~_c"
    assert not np.array_equal(learner.last_reachable, half)


def test_the_default_trains_over_xc_and_does_not_ask_the_explorer():
    learner = _learner(HalfPlaneExplorer)
    _tell_three(learner)
    grid = learner.integral_grid
    expected = np.concatenate([grid[learner.last_reachable], np.asarray(learner.data_x)])
    assert np.array_equal(learner.plugins.inverse.points, expected)
    assert learner.plugins.explorer.seen_n == []


def test_an_explorer_without_a_reachable_set_is_refused_at_start():
    with pytest.raises(UsageError, match=r"method.training_set = 'explorer' needs an explorer that estimates"):
        _learner(RandomGridExplorer, training_set="explorer")
    _learner(RandomGridExplorer)  # the default needs nothing of the explorer


def test_unknown_training_set_is_a_config_error():
    with pytest.raises(ValueError, match="training_set"):
        MethodConfig(training_set="xg")
