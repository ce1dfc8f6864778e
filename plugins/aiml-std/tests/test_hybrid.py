"""Hybrid control on sim-arm (thesis 3.6, 5.7, 6.11): the feedback law in the ODE, its fixed point, the lambda model.

Everything is measured in simulated time; no assertion depends on the wall clock.
"""

from __future__ import annotations

import numpy as np
import pytest

from aiml.analysis.experiments.hybrid import deviation, recovery_time
from aiml.errors import UsageError
from aiml.method.lambda_model import fit_lambda, usable_rows
from aiml.protocols import PluginContext, SimulatesFeedback
from aiml.types import Box
from aiml_std.plants.sim_arm import dynamics
from aiml_std.plants.sim_arm.feedback import Feedback, rhs
from aiml_std.plants.sim_arm.params import derive
from aiml_std.plants.sim_arm.plant import SimArm
from aiml_std.plants.sim_arm.simulate import U0, rest_state, simulate_many
from aiml_std.plants.sim_arm.skeleton import hand, hand_jacobian

C = derive()
#: Commands near the thesis's u0, where a learned inverse's commands lie (docs/sim-arm.md).
COMMANDS = np.array([[0.2, 0.08, 0.1, 0.07, 0.15, 0.1], [0.26, 0.04, 0.14, 0.03, 0.12, 0.15]])


@pytest.fixture(autouse=True, scope="module")
def one_torch_thread():
    """The lambda fits are small: on a loaded 2-core machine two torch threads spin against each other
    (the 40-point fit measured 37 s with two, 2.7 s with one)."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def arm() -> SimArm:
    return SimArm(SimArm.Config(workers=1), PluginContext(rng=np.random.default_rng(0)))


def test_sim_arm_simulates_feedback(arm):
    assert isinstance(arm, SimulatesFeedback) and arm.lengths_extra == "l_ce"


def test_hand_jacobian_is_the_derivative_of_the_hand_position():
    q = np.array([[0.3, 1.2], [1.1, 0.4], [-0.2, 2.0]])
    h = 1e-7
    for j in range(2):
        step = np.zeros(2)
        step[j] = h
        numeric = (hand(C, q + step) - hand(C, q - step)) / (2 * h)
        np.testing.assert_allclose(hand_jacobian(C, q)[..., :, j], numeric, atol=1e-8)


def test_the_law_is_6_5_and_vanishes_at_its_targets():
    lam = np.asarray(C.l_opt)
    law = Feedback.of(C, np.full(6, 0.2), lam, 0.1, 0.05)
    np.testing.assert_array_equal(law.command(lam, np.zeros(6)), np.full(6, 0.2))
    longer = law.command(lam * 1.1, np.zeros(6))  # stretched by 10 % of l_opt: + K_p * 0.1
    np.testing.assert_allclose(longer, 0.21)
    lengthening = law.command(lam, np.full(6, 0.2))  # dl/dt = 0.2 m/s: - K_d * 0.2 (the thesis's sign)
    np.testing.assert_allclose(lengthening, 0.19)
    assert np.all(law.command(lam * 3, np.zeros(6)) <= 1.0) and np.all(law.command(lam * 0, np.zeros(6)) >= 0.0)


def test_open_loop_law_gives_the_plain_right_hand_side():
    rng = np.random.default_rng(0)
    y = np.tile(rest_state(), (5, 1)) + 1e-3 * rng.standard_normal((5, 16))
    u = np.array(U0)
    np.testing.assert_allclose(rhs(C, y, Feedback.of(C, u, None, 0.1, 0.05)), dynamics.rhs(C, y, u), rtol=1e-12)


@pytest.mark.parametrize("start", ["u0", None])
def test_with_exact_lambda_the_closed_loop_ends_at_the_open_loop_equilibrium(arm, start):
    """lambda* = the true l_CE of u's equilibrium: the feedback vanishes there, the fixed point is pi's (3.6)."""
    for u, outcome in zip(COMMANDS, arm.apply_batch(COMMANDS), strict=True):
        tr = arm.hold_with_feedback(u, outcome.extras["l_ce"], 0.1, 0.05, start=arm.u0 if start else None)
        assert tr.outcome.settled and outcome.settled
        np.testing.assert_allclose(tr.outcome.x, outcome.x, atol=1e-9)  # polished fixed points: ~1e-12
        np.testing.assert_allclose(tr.outcome.extras["l_ce"], outcome.extras["l_ce"], atol=1e-9)
        np.testing.assert_allclose(tr.outcome.extras["trajectory_u"][-1], u, atol=1e-4)  # the feedback has died out
        assert np.linalg.norm(tr.x[-1] - outcome.x) < 1e-3  # the sampled motion ends there too


def test_without_lambda_the_hold_is_the_open_loop_one(arm):
    outcome = arm.apply_batch(COMMANDS[:1])[0]
    tr = arm.hold_with_feedback(COMMANDS[0], None, 0.1, 0.05, start=arm.u0)  # apply_batch starts at u0's rest too
    np.testing.assert_allclose(tr.outcome.x, outcome.x, atol=1e-9)
    np.testing.assert_array_equal(tr.outcome.extras["trajectory_u"], np.tile(COMMANDS[0], (len(tr.t), 1)))


def test_a_wrong_lambda_moves_the_fixed_point(arm):
    u = COMMANDS[0]
    outcome = arm.apply_batch(u[None])[0]
    off = outcome.extras["l_ce"] + 0.02 * np.asarray(C.l_opt) * np.array([1, -1, 1, -1, 1, -1])
    tr = arm.hold_with_feedback(u, off, 0.1, 0.0, start=arm.u0)
    assert tr.outcome.settled and np.linalg.norm(tr.outcome.x - outcome.x) > 1e-4


def test_feedback_shortens_the_disturbance_of_a_force_pulse(arm):
    """10 N for 0.1 s at the hand during a hold, 4 directions: measured in simulated time.

    With the thesis's gains the feedback shortens the recovery and lowers the deviation integrated over
    time; the peak is set within ~0.15 s, before Hatze's activation (time constant ~0.09 s) responds,
    and changes by less than 2 % (docs/hybrid-control.md).
    """
    u = COMMANDS[0]
    lam = arm.apply_batch(u[None])[0].extras["l_ce"]
    start, duration = 0.1, 0.1
    measured = {}
    for mode, target in (("open", None), ("hybrid", lam)):
        rows = []
        for force in 10.0 * np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]]):
            tr = arm.hold_with_feedback(u, target, 0.1, 0.05, None, force, start, duration)
            assert tr.outcome.settled and np.linalg.norm(tr.outcome.x - tr.x[0]) < 1e-9  # back where it was
            peak, area = deviation(tr, start)
            rows.append((peak, area, recovery_time(tr.t, tr.x, tr.outcome.x, start + duration, 1e-3)))
        measured[mode] = np.array(rows)
    open_, hybrid = measured["open"].mean(axis=0), measured["hybrid"].mean(axis=0)
    assert open_[0] > 0.01  # the pulse moves the hand by centimetres
    assert hybrid[1] < 0.95 * open_[1]  # integrated deviation
    assert hybrid[2] < 0.9 * open_[2]  # recovery time
    assert abs(hybrid[0] - open_[0]) < 0.02 * open_[0]  # peak: passive


def test_hold_with_feedback_refuses_bad_input(arm):
    u = COMMANDS[0]
    with pytest.raises(UsageError, match="lam"):
        arm.hold_with_feedback(u, np.ones(5), 0.1, 0.05)
    with pytest.raises(UsageError, match="kp"):
        arm.hold_with_feedback(u, np.ones(6), float("nan"), 0.05)
    with pytest.raises(UsageError, match="pulse"):
        arm.hold_with_feedback(u, None, 0.1, 0.05, force=[1.0, 0.0], pulse_start=0.1, pulse_duration=-1.0)
    with pytest.raises(UsageError, match=r"\[0, 1\]"):
        arm.hold_with_feedback(u + 1.0, None, 0.1, 0.05)


def test_recovery_time_and_deviation_definitions():
    from aiml.types import Outcome, Trajectory

    t = np.arange(0.0, 1.0, 0.1)
    x = np.zeros((10, 2))
    x[2:5, 0] = [0.05, 0.02, 0.002]  # outside 1 mm until t = 0.4, inside from t = 0.5
    assert recovery_time(t, x, np.zeros(2), 0.25, 1e-3) == pytest.approx(0.25)
    assert recovery_time(t, x, np.zeros(2), 0.6, 1e-3) == 0.0
    assert np.isnan(recovery_time(t, x + 1.0, np.zeros(2), 0.0, 1e-3))
    peak, area = deviation(Trajectory(t, x, Outcome(x=x[-1])), 0.0)
    assert peak == pytest.approx(0.05) and area == pytest.approx(0.1 * (0.05 + 0.02 + 0.002))


def _lambda_error(commands: np.ndarray, n_fit: int) -> tuple[np.ndarray, np.ndarray]:
    """Held-out residuals of Lambda and of the constant (mean) predictor, in l_opt units ``(h, 6)``."""
    results = simulate_many(commands, rest_state())
    lengths = np.stack([r.l_ce for r in results])
    rows = usable_rows(commands, lengths, np.array([r.settled for r in results]))
    u, lengths = commands[rows], lengths[rows]
    model = fit_lambda(u[:n_fit], lengths[:n_fit], Box.unit(6))
    residual = (model.predict(u[n_fit:]) - lengths[n_fit:]) / np.asarray(C.l_opt)
    constant = (lengths[:n_fit].mean(axis=0) - lengths[n_fit:]) / np.asarray(C.l_opt)
    return residual, constant


def test_lambda_predicts_held_out_equilibrium_lengths():
    """60 commands around u0 (bootstrap-like), fit on 40, held out the rest (5.102-5.103).

    Measured (seeds 0-3): median error 1.5-3.0 mm (norm over the 6 muscles), mean 0.9-2.1 % of l_opt per
    muscle, 0.15-0.28 times the error of the constant (mean) predictor (6.5-7.7 %). A residual of 2 % of
    l_opt shifts the feedback command by K_p * 0.02 = 0.002.
    """
    rng = np.random.default_rng(0)
    commands = np.clip(np.array(U0) + 0.05 * rng.standard_normal((60, 6)), 0.0, 1.0)
    residual, constant = _lambda_error(commands, 40)
    assert np.median(np.linalg.norm(residual * np.asarray(C.l_opt), axis=1)) < 5e-3
    assert np.mean(np.abs(residual)) < 0.025
    assert np.mean(np.abs(residual)) < 0.3 * np.mean(np.abs(constant))


@pytest.mark.slow
def test_lambda_on_300_random_equilibria():
    """300 commands uniform in [0, 0.4]^6 (the working range of a learned inverse), fit on 200, error on the rest.

    Measured: median 0.85 mm, mean 0.69 % of l_opt (the constant predictor: 8.3 %), largest 18 %.
    """
    commands = 0.4 * np.random.default_rng(0).random((300, 6))
    residual, constant = _lambda_error(commands, 200)
    assert np.median(np.linalg.norm(residual * np.asarray(C.l_opt), axis=1)) < 1.5e-3
    assert np.mean(np.abs(residual)) < 0.01
    assert np.mean(np.abs(residual)) < 0.15 * np.mean(np.abs(constant))
