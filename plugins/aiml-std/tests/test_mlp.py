"""The ``mlp`` inverse: limits respected, and its start at the plant's u0 (so the bootstrap explores there)."""

from __future__ import annotations

import numpy as np
import torch

from aiml.protocols import PluginContext, Problem
from aiml.types import Box
from aiml_std.inverse.mlp import MLPInverse

U0 = (0.22, 0.05, 0.12, 0.05, 0.15, 0.12)  # sim-arm's, thesis 6.1
PROBLEM = Problem(limits=Box.unit(6), bounding_box=Box((-0.2, -0.75), (0.75, 0.35)), u0=U0)


def _outputs(initial_output: str, seed: int = 0) -> np.ndarray:
    net = MLPInverse(
        MLPInverse.Config(initial_output=initial_output),
        PluginContext(rng=np.random.default_rng(seed), torch_seed=seed, problem=PROBLEM),
    )
    x = torch.as_tensor(PROBLEM.bounding_box.grid(20))
    with torch.no_grad():
        return net.predict(x).numpy()


def test_untrained_inverse_outputs_u0_everywhere_in_the_box():
    for seed in range(3):
        u = _outputs("u0", seed)
        assert np.max(np.abs(u - np.asarray(U0))) < 0.06  # within a third of sim-arm's length-scale 0.2
        assert np.all((u > 0) & (u < 1))


def test_default_initialisation_outputs_the_centre_of_the_limits_instead():
    u = _outputs("centre")
    assert np.max(np.abs(u - 0.5)) < 0.2
    assert np.min(np.linalg.norm(u - np.asarray(U0), axis=1)) > 0.5  # ~2.5 length-scales from u0 on sim-arm


def _stuck_at_zero(logit_penalty: float) -> MLPInverse:
    """An inverse whose first command sits deep in the sigmoid's lower tail (logit -40)."""
    net = MLPInverse(
        MLPInverse.Config(logit_penalty=logit_penalty, lr=1e-2),
        PluginContext(rng=np.random.default_rng(0), torch_seed=0, problem=PROBLEM),
    )
    with torch.no_grad():
        net.net[-1].bias[0] = -40.0
    return net


def test_logit_penalty_frees_a_command_stuck_at_a_limit():
    """A loss that wants u_1 = 0.5 cannot move a command stuck at logit -40 (gradient ~1e-18) without the
    penalty; with it the pre-activation comes back into the sigmoid's live range and u_1 recovers."""
    x = torch.as_tensor(PROBLEM.bounding_box.grid(5))

    def loss(u: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
        return ((u[:, 0] - 0.5) ** 2).sum()

    results = {}
    for weight in (0.0, 1e-3):
        net = _stuck_at_zero(weight)
        net.train(loss, x, 400)
        with torch.no_grad():
            results[weight] = float(net.predict(x)[:, 0].mean())
    assert results[0.0] < 1e-6
    assert results[1e-3] > 0.3


def _fit_target(u: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """A wiggly map the box to U that a 4-unit network cannot fit."""
    target = 0.5 + 0.3 * torch.sin(6 * points[:, :1]) * torch.cos(5 * points[:, 1:2])
    return ((u - target) ** 2).sum()


def _narrow(widen_to: int | None, widen_after: int = 3) -> MLPInverse:
    config = MLPInverse.Config(width=4, widen_to=widen_to, widen_after=widen_after, lr=1e-2)
    return MLPInverse(config, PluginContext(rng=np.random.default_rng(0), torch_seed=5, problem=PROBLEM))


def test_widening_keeps_pi_then_fits_what_the_narrow_network_cannot():
    """Before ``widen_after`` rounds the widened run is the narrow one bit for bit; at the widening pi is
    the same function (zero outgoing weights of the new units); afterwards the new units learn."""
    x = torch.as_tensor(PROBLEM.bounding_box.grid(12))
    narrow, wide = _narrow(None), _narrow(32)
    for _ in range(3):
        narrow.train(_fit_target, x, 20), wide.train(_fit_target, x, 20)
    with torch.no_grad():
        before = wide.predict(x).clone()
    assert wide.hidden_width == 4 and torch.equal(before, narrow.predict(x).detach())
    wide._widen_when_due(20)  # the 4th round starts by widening
    assert wide.hidden_width == 32
    with torch.no_grad():
        assert torch.allclose(wide.predict(x), before, rtol=0, atol=1e-15)
    for _ in range(40):
        loss_narrow, loss_wide = narrow.train(_fit_target, x, 20), wide.train(_fit_target, x, 20)
    assert loss_wide < 0.5 * loss_narrow


def test_a_widened_state_loads_into_a_fresh_inverse_and_continues_identically():
    """A checkpoint after the widening restores the wide network and its Adam moments (a resumed run);
    one from before it restores the narrow one, which widens at the same round as the original."""
    x = torch.as_tensor(PROBLEM.bounding_box.grid(8))
    original = _narrow(16)
    original.train(_fit_target, x, 10)
    early = original.state_dict()
    for _ in range(4):
        original.train(_fit_target, x, 10)
    late = original.state_dict()
    assert late["net.0.weight"].shape == (16, 2) and int(late["rounds"]) == 5
    for state, rounds_left in ((late, 0), (early, 4)):
        resumed = _narrow(16)
        resumed.load_state_dict(state)
        for _ in range(rounds_left):
            resumed.train(_fit_target, x, 10)
        assert resumed.state_dict().keys() == late.keys()
        assert all(np.array_equal(resumed.state_dict()[k], late[k]) for k in late)
        with torch.no_grad():
            assert torch.equal(resumed.predict(x), original.predict(x))
    older = {k: v for k, v in early.items() if k != "rounds"}  # a checkpoint from before the counter
    resumed = _narrow(16)
    resumed.load_state_dict(older)
    resumed.train(_fit_target, x, 10)
    assert int(resumed.state_dict()["rounds"]) == 2  # 10 Adam steps = 1 round, then this one


def _averaged(average_steps: int, widen_to: int | None = None) -> MLPInverse:
    config = MLPInverse.Config(
        width=8,
        widen_to=widen_to,
        widen_after=2,
        lr=3e-2,
        average_steps=average_steps,
        average_share=0.0,  # average_steps = 0: no average at all
        average_use="everywhere",  # pi itself is the average (the default keeps it for control)
    )
    return MLPInverse(config, PluginContext(rng=np.random.default_rng(0), torch_seed=5, problem=PROBLEM))


def test_pi_is_the_mean_then_the_moving_average_of_the_trained_parameters():
    """The first ``average_steps`` Adam steps are averaged evenly, later ones with weight 1 / average_steps;
    the raw network trains exactly as without averaging."""
    x = torch.as_tensor(PROBLEM.bounding_box.grid(8))
    plain, averaged = _averaged(0), _averaged(4)
    history = []
    for _ in range(7):  # one Adam step per round: the raw parameters after each step
        assert plain.train(_fit_target, x, 1) == averaged.train(_fit_target, x, 1)
        history.append(torch.nn.utils.parameters_to_vector(averaged.net.parameters()).detach().clone())
    assert torch.equal(history[-1], torch.nn.utils.parameters_to_vector(plain.net.parameters()).detach())
    expected = torch.stack(history[:4]).mean(0)
    for theta in history[4:]:
        expected = expected + (theta - expected) / 4
    assert averaged._average is not None
    mean = torch.nn.utils.parameters_to_vector(averaged._average.parameters()).detach()
    assert torch.allclose(mean, expected, rtol=0, atol=1e-12)
    with torch.no_grad():  # pi is the averaged network, not the raw one
        assert not torch.allclose(averaged.predict(x), plain.predict(x))
        assert torch.equal(plain.predict(x), plain._command(plain._logits(x), x))


def test_average_share_spans_a_fixed_share_of_the_rounds_so_far():
    """With ``average_share = a`` the time constant in round r (from 0) is ``a (r + 1) epochs`` steps: it
    grows with the run, so early rounds follow the trained network closely and late ones average longer."""
    x = torch.as_tensor(PROBLEM.bounding_box.grid(8))
    config = MLPInverse.Config(width=8, widen_to=None, lr=3e-2, average_share=0.5, average_use="everywhere")
    shared = MLPInverse(config, PluginContext(rng=np.random.default_rng(0), torch_seed=5, problem=PROBLEM))
    plain = _averaged(0)
    expected: torch.Tensor | None = None
    updates = 0
    for round_ in range(6):
        steps = max(1.0, 0.5 * (round_ + 1) * 2)
        for _ in range(2):  # the same two Adam steps as the plain network's, then one average step each
            plain.train(_fit_target, x, 1)
            theta = torch.nn.utils.parameters_to_vector(plain.net.parameters()).detach().clone()
            updates += 1
            expected = theta if expected is None else expected + (theta - expected) * max(1 / steps, 1 / updates)
        shared.train(_fit_target, x, 2)
    assert shared._average is not None and expected is not None
    mean = torch.nn.utils.parameters_to_vector(shared._average.parameters()).detach()
    assert torch.allclose(mean, expected, rtol=0, atol=1e-12)
    steps = MLPInverse(
        MLPInverse.Config(width=8, widen_to=None, average_steps=10, average_share=0.5),
        PluginContext(rng=np.random.default_rng(0), torch_seed=5, problem=PROBLEM),
    )
    assert steps._average_time_constant(2) == 10.0  # average_steps, when set, overrides the share


def test_the_average_survives_a_checkpoint_and_restarts_at_the_widening():
    x = torch.as_tensor(PROBLEM.bounding_box.grid(8))
    original = _averaged(5, widen_to=16)
    original.train(_fit_target, x, 3)
    state = original.state_dict()
    assert int(state["average_updates"]) == 3 and state["average.0.weight"].shape == (8, 2)
    resumed = _averaged(5, widen_to=16)
    resumed.load_state_dict(state)
    for inverse in (original, resumed):
        inverse.train(_fit_target, x, 3)  # round 2
    with torch.no_grad():
        assert torch.equal(resumed.predict(x), original.predict(x))
    unaveraged = _averaged(0, widen_to=16)  # a branch with averaging switched off uses the raw network
    unaveraged.load_state_dict(state)
    with torch.no_grad():
        assert torch.equal(unaveraged.predict(x), unaveraged._command(unaveraged._logits(x), x))
    original.train(_fit_target, x, 3)  # round 3 starts by widening: the average restarts from the wide net
    assert original.hidden_width == 16 and int(original.state_dict()["average_updates"]) == 3
    assert original.state_dict()["average.0.weight"].shape == (16, 2)
