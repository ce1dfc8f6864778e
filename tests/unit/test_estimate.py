"""The shared maths: exact branch-and-bound argmax, reachable grid, distances, start noise."""

from __future__ import annotations

import numpy as np
import pytest

from aiml.method.estimate import GridExplorationContext, error_estimate, min_distance, residual
from aiml.method.learner import antagonistic_noise
from aiml.protocols import PluginContext, Problem
from aiml.testing.fakes import ClosedFormForward, SquashedLinearInverse
from aiml.types import Box

PROBLEM = Problem(limits=Box.unit(3), bounding_box=Box((-1.0, -1.0), (1.0, 1.0)))


@pytest.fixture(scope="module")
def models():
    """Stand-alone fakes (:mod:`aiml.testing.fakes`): the maths under test holds for any forward and inverse model.

    ``ClosedFormForward`` predicts a fixed smooth map and its error scale is the capped distance to the
    data commands, so ``eps_beta`` varies over the grid (about 60 % of it below ``c = 1``) as it did with
    krr and an untrained mlp (about 40 %).
    """
    rng = np.random.default_rng(0)
    ctx = PluginContext(rng=rng, problem=PROBLEM)
    forward = ClosedFormForward(ClosedFormForward.Config(length_scale=1.0), ctx)
    U = rng.random((25, 3))
    X = np.stack([U[:, 0] - U[:, 1], U[:, 2] - 0.5 + 0.3 * U[:, 0] * U[:, 1]], axis=1)
    forward.fit(U, X)
    inverse = SquashedLinearInverse(SquashedLinearInverse.Config(), ctx)
    return forward, inverse, U, X


def _ctx(models, grid_n=30, **kw):
    forward, inverse, U, X = models
    args = dict(
        grid=PROBLEM.bounding_box.grid(grid_n),
        data_x=X,
        data_u=U,
        limits=PROBLEM.limits,
        past_targets=X[:5],
        inverse=inverse,
        forward=forward,
        beta=np.array([2.0, 1.0]),
        c=0.5,
        trust_radius=0.3,
        target_separation=0.1,
        target_memory=3,
        rng=np.random.default_rng(0),
        bounding_box=PROBLEM.bounding_box,
    )
    args.update(kw)
    return GridExplorationContext(**args)


def test_branch_and_bound_argmax_equals_brute_force(models):
    ctx = _ctx(models)
    eps = error_estimate(ctx.grid, ctx.inverse, ctx.forward, ctx.beta).eps
    value = min_distance(ctx.grid, ctx.data_x) - eps
    for mask in (np.ones(len(ctx.grid), bool), ctx.in_trust_region() & ctx.history_allows()):
        best = ctx.argmax_fill_distance(mask)
        assert value[best] == pytest.approx(np.max(np.where(mask, value, -np.inf)), abs=1e-12)


def test_argmax_restricted_to_xc(models):
    ctx = _ctx(models, c=1.0)
    eps = error_estimate(ctx.grid, ctx.inverse, ctx.forward, ctx.beta).eps
    inside = eps < ctx.c
    assert inside.any() and not inside.all()
    value = np.where(inside, min_distance(ctx.grid, ctx.data_x) - eps, -np.inf)
    best = ctx.argmax_fill_distance(np.ones(len(ctx.grid), bool), require_reachable=True)
    assert inside[best] and value[best] == pytest.approx(value.max(), abs=1e-12)
    assert np.array_equal(ctx.reachable_grid(), inside)


def test_error_estimate_parts(models):
    forward, inverse, _, _ = models
    x = PROBLEM.bounding_box.grid(7)
    est = error_estimate(x, inverse, forward, [2.0, 1.0])
    assert np.allclose(est.residual, residual(x, inverse, forward))
    import torch

    with torch.no_grad():
        s = forward.error_scale(torch.as_tensor(est.u)).numpy()
    assert np.allclose(est.bound, np.sqrt(4 * s[:, 0] ** 2 + s[:, 1] ** 2))
    assert np.allclose(est.eps, est.residual + est.bound)


def test_history_constraint_uses_only_the_last_n_targets(models):
    ctx = _ctx(models, target_memory=2)
    allowed = ctx.history_allows(ctx.past_targets)
    assert list(allowed) == [True, True, True, False, False]


def test_min_distance_matches_brute_force():
    rng = np.random.default_rng(1)
    p, r = rng.random((200, 2)), rng.random((50, 2))
    brute = np.min(np.linalg.norm(p[:, None] - r[None], axis=-1), axis=1)
    assert np.allclose(min_distance(p, r), brute)
    assert np.all(np.isinf(min_distance(p, r[:0])))


def test_antagonistic_noise_is_common_plus_opposite():
    rng = np.random.default_rng(2)
    samples = np.stack([antagonistic_noise(rng, 5, [(0, 1), (2, 3)], 1 / 15, 1 / 30) for _ in range(20000)])
    common, opposite = (samples[:, 0] + samples[:, 1]) / 2, (samples[:, 0] - samples[:, 1]) / 2
    assert np.std(common) == pytest.approx(1 / 15, rel=0.03)
    assert np.std(opposite) == pytest.approx(1 / 30, rel=0.03)
    assert abs(np.corrcoef(common, opposite)[0, 1]) < 0.03
    assert np.std(samples[:, 4]) == pytest.approx(1 / 15, rel=0.03)  # unpaired input


def test_reachable_mask_skips_the_bound_only_where_it_cannot_change_the_answer(models):
    from aiml.method.estimate import reachable_mask

    forward, inverse, _, _ = models
    x = PROBLEM.bounding_box.grid(25)
    beta = np.array([2.0, 1.0])
    for c in (0.05, 0.2, 1.0):
        full = error_estimate(x, inverse, forward, beta).eps < c
        assert np.array_equal(reachable_mask(x, inverse, forward, beta, c), full)


def test_a_zero_floor_is_the_thesis_bound_and_a_floor_adds_at_most_its_norm(models):
    """``ErrorBound``: ``floor = 0`` gives ``sqrt(sum beta_j^2 s_j^2)`` (5.71) exactly; a floor ``f`` adds
    between 0 and ``||f||`` (triangle inequality), and the reachable set can only shrink."""
    from aiml.method.estimate import ErrorBound, reachable_mask

    forward, inverse, _, _ = models
    x = PROBLEM.bounding_box.grid(9)
    plain = error_estimate(x, inverse, forward, [2.0, 1.0])
    zero = error_estimate(x, inverse, forward, ErrorBound.of([2.0, 1.0], 2, np.zeros(2)))
    assert np.array_equal(plain.bound, zero.bound)
    floor = np.array([0.05, 0.2])
    floored = error_estimate(x, inverse, forward, ErrorBound.of([2.0, 1.0], 2, floor))
    assert np.all(floored.bound >= plain.bound - 1e-15)
    assert np.all(floored.bound <= plain.bound + np.linalg.norm(floor) + 1e-15)
    assert np.any(floored.bound > plain.bound + 0.01)
    wide = reachable_mask(x, inverse, forward, np.array([2.0, 1.0]), 1.0)
    narrow = reachable_mask(x, inverse, forward, ErrorBound.of([2.0, 1.0], 2, floor), 1.0)
    assert not np.any(narrow & ~wide) and narrow.sum() < wide.sum()
    with pytest.raises(ValueError, match="floor"):
        ErrorBound.of([2.0, 1.0], 2, np.array([-0.1, 0.0]))


def test_the_objective_uses_the_square_of_the_floored_bound(models):
    """(5.81) with a floor: the bound term is ``sum (beta_j s_j + f_j)^2``, the square of what the estimate uses."""
    import torch

    from aiml.method.estimate import ErrorBound
    from aiml.method.objective import InverseObjective

    forward, _, U, X = models
    u, x = torch.as_tensor(U[:7] + 0.05), torch.as_tensor(X[:7])
    beta, floor = np.array([2.0, 1.0]), np.array([0.05, 0.2])
    with torch.no_grad():
        phi, s = (t.numpy() for t in forward.predict_with_error_scale(u))
        got = float(InverseObjective(forward, ErrorBound.of(beta, 2, floor), eta=0.0, d=2)(u, x))
        plain = float(InverseObjective(forward, beta, eta=0.0, d=2)(u, x))
    reach = ((phi - X[:7]) ** 2).sum()
    assert got == pytest.approx(reach + ((beta * s + floor) ** 2).sum(), rel=1e-12)
    assert plain == pytest.approx(reach + ((beta * s) ** 2).sum(), rel=1e-12)


def test_a_floor_needs_a_forward_model_that_calibrates_one(models):
    """``method.bound_floor > 0`` with a forward model that calibrates ``beta`` but no floor is a clear
    usage error at start, not a silent bound without a floor."""
    from aiml.errors import UsageError
    from aiml.method.learner import ActiveLearner
    from aiml.running.assemble import Plugins
    from aiml.running.config import MethodConfig
    from aiml.testing.fakes import RandomGridExplorer, TwoLinkFakePlant

    forward, inverse, _, _ = models

    class BetaOnly:  # calibrates beta (CalibratesBound) but has no calibrated_bound
        def __getattr__(self, name):
            return getattr(forward, name)

        def calibrated_beta(self, coverage):
            return np.array([1.0, 1.0])

    ctx = PluginContext(rng=np.random.default_rng(0), problem=PROBLEM)
    plant = TwoLinkFakePlant(TwoLinkFakePlant.Config(), ctx)
    problem = Problem(limits=plant.limits, bounding_box=plant.bounding_box)
    explorer = RandomGridExplorer(RandomGridExplorer.Config(), ctx)
    from aiml.running.assemble import seed_streams

    plugins = Plugins(plant, BetaOnly(), inverse, explorer, problem, seed_streams(0))
    ActiveLearner(plugins, MethodConfig(beta="auto", bound_floor=0.0))  # the plain calibration is fine
    with pytest.raises(UsageError, match=r"method.bound_floor > 0 needs a forward model that calibrates a floor"):
        ActiveLearner(plugins, MethodConfig(beta="auto", bound_floor=0.05))
    ActiveLearner(plugins, MethodConfig(beta=2.0, bound_floor=0.05))  # a fixed beta has no floor to calibrate
