"""The refined controller (``method.control_steps``, ``method.control_branches``): it reaches what the forward
model says is reachable, never raises the estimate above ``pi``'s, keeps to the limits, and takes a data command
on another branch where ``pi``'s own branch cannot get there."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from aiml.method.control import RefinedControl
from aiml.method.estimate import ErrorBound, as_tensor, error_estimate
from aiml.method.learner import ActiveLearner
from aiml.protocols import PluginContext, Problem
from aiml.running.assemble import Plugins, seed_streams
from aiml.running.config import MethodConfig
from aiml.testing.fakes import ClosedFormForward, RandomGridExplorer, SquashedLinearInverse, TwoLinkFakePlant
from aiml.types import Box


def _two_link(seed: int = 0):
    """The fake plant's exact kinematics as the forward model (``m = d = 2``), data at 40 random commands."""
    ctx = PluginContext(rng=np.random.default_rng(seed))
    plant = TwoLinkFakePlant(TwoLinkFakePlant.Config(), ctx)
    problem = Problem(limits=plant.limits, bounding_box=plant.bounding_box, u0=tuple(plant.u0))
    ctx = PluginContext(rng=np.random.default_rng(seed), problem=problem)
    forward = ClosedFormForward(ClosedFormForward.Config(map="two-link", length_scale=0.5), ctx)
    rng = np.random.default_rng(seed)
    data_u = rng.uniform(0.1, 0.9, (40, 2))
    data_x = forward.predict(as_tensor(data_u)).numpy()
    forward.fit(data_u, data_x)
    inverse = SquashedLinearInverse(SquashedLinearInverse.Config(), ctx)  # untrained: a poor inverse
    return plant, problem, forward, inverse, data_u, data_x


def test_refinement_reaches_the_model_targets_and_never_raises_the_estimate():
    plant, problem, forward, inverse, _, _ = _two_link()
    bound = ErrorBound.of(0.01, 2)
    control = RefinedControl(inverse, forward, bound, problem.limits, steps=5)
    targets = forward.predict(as_tensor(np.random.default_rng(1).uniform(0.2, 0.8, (50, 2)))).numpy()
    plain = error_estimate(targets, inverse, forward, bound)
    refined = error_estimate(targets, control, forward, bound)
    assert np.all(refined.eps <= plain.eps + 1e-15)  # pi(x) is one of the candidates
    assert np.all((refined.u >= problem.limits.low_array) & (refined.u <= problem.limits.high_array))
    assert np.median(plain.residual) > 0.1  # the untrained inverse misses by a lot ...
    assert np.median(refined.residual) < 1e-6  # ... five Gauss-Newton steps on the exact kinematics do not
    # the commands are the plant's: applied to the true arm they land where the model says
    reached = np.stack([o.x for o in plant.apply_batch(refined.u)])
    np.testing.assert_allclose(np.linalg.norm(reached - targets, axis=1), refined.residual, atol=1e-9)


def test_refinement_is_deterministic_and_zero_steps_is_pi():
    _, problem, forward, inverse, _, _ = _two_link()
    bound = ErrorBound.of(0.01, 2)
    x = as_tensor(np.random.default_rng(2).uniform(-0.5, 0.5, (30, 2)))
    control = RefinedControl(inverse, forward, bound, problem.limits, steps=3)
    assert torch.equal(control.predict(x), control.predict(x))
    with torch.no_grad():
        assert torch.equal(
            RefinedControl(inverse, forward, bound, problem.limits, steps=0).predict(x), inverse.predict(x)
        )


class TwoBumpForward:
    """``phi(u) = 0.6 g(u - 0.2) + b(u - 0.8)``, ``g(t) = exp(-t^2 / 0.05)``, ``b(t) = max(0, 1 - (t / 0.3)^2)^2``
    (``m = d = 1``): ``x = 1`` is reached near ``u = 0.8`` only; at ``u = 0.2`` the map has a local maximum (0.6)
    where the Jacobian is exactly 0 (``b`` vanishes below 0.5), so Gauss-Newton from there cannot move. ``s(u)``
    grows with the distance to ``u = 0.8``, the one datum."""

    def predict(self, u: torch.Tensor) -> torch.Tensor:
        u = u.reshape(-1, 1)
        bump = torch.clamp(1 - ((u - 0.8) / 0.3) ** 2, min=0.0) ** 2
        return 0.6 * torch.exp(-((u - 0.2) ** 2) / 0.05) + bump

    def predict_with_error_scale(self, u: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        s = torch.clamp(torch.abs(u.reshape(-1, 1) - 0.8) / 0.5, max=1.0)
        return self.predict(u), s


class ConstantInverse:
    def predict(self, x: torch.Tensor) -> torch.Tensor:
        return torch.full((len(x), 1), 0.2, dtype=torch.float64)


@pytest.mark.parametrize("branches, reaches", [(0, False), (1, True)])
def test_a_data_command_on_another_branch_wins_where_pi_cannot_get_there(branches, reaches):
    forward, bound = TwoBumpForward(), ErrorBound.of(0.01, 1)
    data_u, data_x = np.array([[0.8]]), np.array([[1.0]])
    control = RefinedControl(
        ConstantInverse(), forward, bound, Box.unit(1), steps=5, branches=branches, data_u=data_u, data_x=data_x
    )
    targets = np.array([[0.7], [0.9]])
    est = error_estimate(targets, control, forward, bound)
    if reaches:
        assert np.all(est.residual < 1e-6) and np.all(est.u > 0.5)  # on the datum's branch
    else:  # stuck at pi's local maximum, 0.6
        assert np.all(est.residual > 0.09) and np.allclose(est.u, 0.2, atol=1e-3)


def _learner(**method):
    ctx = PluginContext(rng=np.random.default_rng(0))
    plant = TwoLinkFakePlant(TwoLinkFakePlant.Config(), ctx)
    problem = Problem(limits=plant.limits, bounding_box=plant.bounding_box, u0=tuple(plant.u0))
    ctx = PluginContext(rng=np.random.default_rng(0), problem=problem)
    forward = ClosedFormForward(ClosedFormForward.Config(map="two-link"), ctx)
    inverse = SquashedLinearInverse(SquashedLinearInverse.Config(), ctx)
    explorer = RandomGridExplorer(RandomGridExplorer.Config(), ctx)
    plugins = Plugins(plant, forward, inverse, explorer, problem, seed_streams(0))
    config = MethodConfig(beta=1.0, c=0.05, integral_grid=12, explore_grid=20, epochs=2, n_noisy=2, **method)
    return ActiveLearner(plugins, config), plant


def test_the_learner_controls_with_the_refined_inverse_and_the_data_it_has():
    learner, plant = _learner(control_steps=2, control_branches=3)
    for _ in range(5):
        proposal = learner.propose()
        learner.tell(proposal.u, proposal.target, plant.apply(proposal.u))
    controller = learner.controller()
    assert isinstance(controller, RefinedControl)
    assert (controller.steps, controller.branches) == (2, 3)
    np.testing.assert_array_equal(controller.data_u, np.asarray(learner.data_u))
    assert controller.bound == learner.bound
    plain, _ = _learner(control_steps=0, control_branches=0)
    assert plain.controller() is plain.plugins.inverse


def test_older_runs_control_with_pi_alone():
    from aiml.running.config import with_older_runs_values

    resolved = MethodConfig(**with_older_runs_values(MethodConfig, {"beta": 1.0}))
    assert (resolved.control_steps, resolved.control_branches) == (0, 0)
    assert (MethodConfig().control_steps, MethodConfig().control_branches) == (1, 4)


@pytest.mark.parametrize("refine", [False, True])
def test_exploration_applies_the_refined_command_only_when_asked(refine):
    learner, plant = _learner(
        exploration_control_steps=2, exploration_control_branches=2, control_in_exploration=refine
    )
    while learner.n_rows < 6:  # past the bootstrap (n_noisy = 2)
        proposal = learner.propose()
        learner.tell(proposal.u, proposal.target, plant.apply(proposal.u))
    proposal = learner.propose()
    inverse = learner.plugins.inverse
    refined = learner._refined(inverse, exploring=True).predict(as_tensor(proposal.target[None])).numpy()[0]
    with torch.no_grad():
        plain = inverse.predict(as_tensor(proposal.target[None])).numpy()[0]
    assert not np.allclose(refined, plain)  # the refinement changes the command here ...
    np.testing.assert_array_equal(proposal.u, refined if refine else plain)  # ... and is applied only when asked


def test_the_explorers_see_estimates_of_the_refined_commands_and_pi_as_the_inverse():
    learner, plant = _learner(control_in_exploration=True)
    while learner.n_rows < 6:
        proposal = learner.propose()
        learner.tell(proposal.u, proposal.target, plant.apply(proposal.u))
    ctx = learner.exploration_context()
    assert ctx.inverse is learner.plugins.inverse  # explorers stepping from pi(x_i) still get the network
    assert isinstance(ctx.controller, RefinedControl) and ctx.controller.select == "residual"
    points = ctx.grid[:50]
    refined = error_estimate(points, ctx.controller, ctx.forward, ctx.bound)
    plain = error_estimate(points, ctx.inverse, ctx.forward, ctx.bound)
    np.testing.assert_array_equal(ctx.estimate(points).u, refined.u)
    np.testing.assert_array_equal(ctx.grid_residual()[:50], refined.residual)
    assert np.all(refined.residual <= plain.residual + 1e-15) and np.any(refined.residual < plain.residual)
    assert learner.exploration_context().controller is not None
    off, _ = _learner()
    assert off.exploration_context().controller is None


def test_model_predicts_better_compares_medians_over_the_window():
    from aiml.method.learner import model_predicts_better

    assert not model_predicts_better([0.001] * 4, [0.01] * 4, window=5)  # too few rows to judge
    assert model_predicts_better([0.5, 0.001, 0.001, 0.001, 0.001], [0.01] * 5, window=5)  # one outlier: median
    assert not model_predicts_better([0.02] * 5, [0.01] * 5, window=5)  # the model is the worse guide
    assert not model_predicts_better([0.001] * 5 + [0.02] * 5, [0.01] * 10, window=5)  # only the last rows count


def _run_until(learner, plant, rows):
    while learner.n_rows < rows:
        proposal = learner.propose()
        learner.tell(proposal.u, proposal.target, plant.apply(proposal.u))


def test_when_model_predicts_switches_to_refined_commands_after_the_window_and_keeps_it_over_a_restore():
    from aiml.method.learner import MODEL_TRUST_WINDOW

    learner, plant = _learner(control_in_exploration="when-model-predicts", exploration_control_branches=2)
    _run_until(learner, plant, 2 + MODEL_TRUST_WINDOW - 1)  # u0, one bootstrap row (n_noisy = 2), then targets
    assert learner.refining_since is None and learner.exploration_context().controller is None
    assert len(learner.prediction_errors) == MODEL_TRUST_WINDOW - 1
    _run_until(learner, plant, 2 + MODEL_TRUST_WINDOW)
    # the closed-form model predicts exactly, and pi (a squashed linear map) misses: the model is the better guide
    assert learner.refining_since == 2 + MODEL_TRUST_WINDOW - 1  # the row on which the window filled
    assert max(learner.prediction_errors) < 1e-9 < min(learner.target_misses)
    assert isinstance(learner.exploration_context().controller, RefinedControl)
    proposal = learner.propose()
    refined = learner._refined(learner.plugins.inverse, exploring=True)
    np.testing.assert_array_equal(proposal.u, refined.predict(as_tensor(proposal.target[None])).numpy()[0])

    states, extra = learner.state()
    again, _ = _learner(control_in_exploration="when-model-predicts", exploration_control_branches=2)
    rows = {
        "in_data": np.ones(learner.n_rows, dtype=bool),
        "u": np.asarray(learner.data_u),
        "x": np.asarray(learner.data_x),
        "settled": np.ones(learner.n_rows, dtype=bool),
        "target": np.vstack([np.full((1, 2), np.nan), np.asarray(learner.targets)]),
    }
    again.restore(states, extra, rows)
    assert again.refining_since == learner.refining_since
    assert again.prediction_errors == learner.prediction_errors


def test_when_model_predicts_does_not_switch_while_the_model_is_the_worse_guide(monkeypatch):
    import aiml.method.learner as learner_module

    learner, plant = _learner(control_in_exploration="when-model-predicts")
    monkeypatch.setattr(learner_module, "model_predicts_better", lambda *args: False)
    _run_until(learner, plant, 2 + 2 * learner_module.MODEL_TRUST_WINDOW)
    assert learner.refining_since is None and learner.exploration_context().controller is None
