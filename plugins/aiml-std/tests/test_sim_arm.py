"""Unit tests of the ``sim-arm`` plant: the model against the spec's §8, the physics, the plugin contract.

Reference numbers are from the project's arm specification ("the spec", summarised with its
sources in docs/sim-arm.md): §4 derived constants, §8 MTU test vectors, Hatze values and the
static equilibrium under ``u0``; each is checked to its printed precision.
"""

from __future__ import annotations

import itertools
import pickle

import numpy as np
import pytest
from pydantic import ValidationError
from scipy.integrate import solve_ivp

from aiml.errors import UsageError
from aiml.protocols import Plant, PluginContext
from aiml.testing import check_plant
from aiml_std.plants.sim_arm.activation import activation_rate, rho, steady_activation
from aiml_std.plants.sim_arm.dynamics import forces, jacobian, rhs, rhs_single
from aiml_std.plants.sim_arm.muscle import contraction
from aiml_std.plants.sim_arm.params import ArmParams, derive
from aiml_std.plants.sim_arm.plant import SimArm
from aiml_std.plants.sim_arm.simulate import U0, SimSettings, hand_position, rest_state, simulate
from aiml_std.plants.sim_arm.skeleton import gravity_torque, moment_arms
from aiml_std.plants.sim_arm.statics import initial_state, joint_stiffness, solve_static, static_residual

#: one xdist worker runs this module, so its module-scoped fixture is built once (`make test` runs -n 2)
pytestmark = pytest.mark.xdist_group("sim-arm-survey")

C = derive()


def make(**options: object) -> SimArm:
    return SimArm(SimArm.Config(**options), PluginContext(rng=np.random.default_rng(0)))


def rounds_to(value: float, printed: float, decimals: int) -> bool:
    """``value`` printed with ``decimals`` decimals gives ``printed`` (half a unit of the last digit)."""
    return abs(value - printed) <= 0.5 * 10.0**-decimals + 1e-12


def sig_close(value: float, printed: float, digits: int) -> bool:
    """``value`` agrees with ``printed`` to ``digits`` significant digits (half a unit of the last one)."""
    return abs(value - printed) <= 0.5 * 10.0 ** (np.floor(np.log10(abs(printed))) - digits + 1)


@pytest.fixture(scope="module")
def arm():
    plant = make(workers=2)
    yield plant
    plant.close()


@pytest.fixture(scope="module")
def survey(arm):
    """200 random commands and all 64 corners of U, applied as one batch on 2 workers."""
    rng = np.random.default_rng(7)
    commands = np.concatenate([rng.random((200, 6)), np.array(list(itertools.product((0.0, 1.0), repeat=6)))])
    return commands, arm.apply_batch(commands)


# ---------------------------------------------------------------------------------------------- spec §4, §8


def test_derived_constants_match_spec_table():
    table = {  # the spec, §4, H14
        "K_pee": [1.8771e6, 2.4232e6, 8.1551e6, 8.6465e6, 8.7740e5, 1.5446e6],
        "d_se": [208.46, 287.38, 515.22, 555.20, 100.73, 158.27],
        "l_nll": [0.04066, 0.06881, 0.17931, 0.19495, 0.21267, 0.22622],
        "K_see_nl": [2.9969e9, 1.1586e9, 1.2450e8, 1.1004e8, 2.3660e7, 2.9529e7],
        "K_see_l": [5.0558e5, 4.3030e5, 1.9453e5, 1.9490e5, 4.7751e4, 6.5384e4],
    }
    decimals = {"d_se": 2, "l_nll": 5}  # printed with fixed decimals; the others with 5 significant digits
    for name, printed in table.items():
        for i, p in enumerate(printed):
            value = float(getattr(C, name)[i])
            ok = rounds_to(value, p, decimals[name]) if name in decimals else sig_close(value, p, 5)
            assert ok, (name, i, value, p)
    assert C.nu_see == pytest.approx(2.5)
    np.testing.assert_allclose(C.DF_see0, [335.2, 482.8, 568.8, 619.6, 165.6, 241.2])


@pytest.mark.parametrize(
    ("l_ce", "l_mtu", "dl_mtu", "a", "F_isom", "F_pee", "F_see", "v", "F_mtu"),
    [  # the spec, §8, muscle 3
        (0.090, 0.270, -0.10, 0.5, 0.999760, 35.8724, 703.0244, -0.011222, 680.885),
        (0.090, 0.270, 0.30, 0.5, 0.999760, 35.8724, 703.0244, 0.003736, 788.325),
        (0.092, 0.270, 0.0, 1.0, 1.000000, 66.2061, 347.1717, -0.330122, 395.733),
        (0.100, 0.275, 0.05, 0.01, 0.883524, 316.4097, 61.3719, -1.906945, 239.738),
    ],
)
def test_mtu_vectors_match_spec(l_ce, l_mtu, dl_mtu, a, F_isom, F_pee, F_see, v, F_mtu):
    def col(value: float) -> np.ndarray:  # muscle 3 in slot 2; the other slots get harmless values
        return np.where(np.arange(6) == 2, value, 0.1)

    result = contraction(C, col(l_mtu), col(dl_mtu), col(l_ce), col(a))
    out = {k: float(np.asarray(val)[2]) for k, val in result.items()}
    assert rounds_to(out["F_isom"], F_isom, 6)
    assert rounds_to(out["F_pee"], F_pee, 4)
    assert rounds_to(out["F_see"], F_see, 4)
    assert rounds_to(out["v"], v, 6)
    # F_MTU to one unit of the last printed digit: for the full-activation vector we get 395.73246 N (both sides
    # of the force balance agree to 1e-12 N) against the printed 395.733; with dF_MTU/dv = 1084 N s/m the printed
    # v = -0.330122 allows 395.7319 ... 395.7330, so the spec's value sits at the edge of its own rounding
    assert abs(out["F_mtu"] - F_mtu) <= 1e-3
    if F_mtu != 395.733:
        assert rounds_to(out["F_mtu"], F_mtu, 3)
    assert out["eccentric"] == (v > 0)


def test_both_roots_satisfy_the_force_balance():
    """Spec §2.2: F_CE + F_PEE = F_SEE + F_SDE for random admissible inputs, both branches."""
    rng = np.random.default_rng(0)
    n = 400
    l_ce = C.l_opt * rng.uniform(0.5, 1.4, (n, 6))
    l_mtu = l_ce + C.l_see0 * rng.uniform(1.0, 1.06, (n, 6))
    out = contraction(C, l_mtu, rng.uniform(-0.5, 0.5, (n, 6)), l_ce, rng.uniform(0.01, 1.0, (n, 6)))
    balance = out["F_ce"] + out["F_pee"] - out["F_see"] - out["F_sde"]
    assert out["eccentric"].any() and (~out["eccentric"]).any()
    assert np.max(np.abs(balance) / C.F_max) < 1e-9


def test_hatze_values_match_spec():
    ones = np.ones(6)
    assert rounds_to(float(rho(C, ones)[0]), 7.2199, 4)
    assert rounds_to(float(rho(C, 0.8 * ones)[0]), 5.22583, 5)
    a = np.full(6, 0.2)
    assert rounds_to(float(activation_rate(C, a, 0.22, C.l_opt, 0 * C.l_opt)[0]), 8.19974, 5)
    assert rounds_to(float(activation_rate(C, a, 0.22, C.l_opt, -0.5 * C.l_opt)[0]), 7.84079, 5)
    # §3: steady states at l_rel = 1
    for u, printed in ((0.05, 0.0497), (0.12, 0.397), (0.15, 0.562), (0.22, 0.801)):
        value = float(steady_activation(C, np.full(6, u), C.l_opt)[0])
        assert sig_close(value, printed, 3), (u, value)


def test_activation_ode_equals_the_gamma_form():
    """Spec §3: the ODE in a with the rho'/rho term integrates like Hatze's gamma form under a moving l_CE."""
    u = np.array([0.05, 0.1, 0.2, 0.3, 0.6, 1.0])

    def l_ce(t: float) -> np.ndarray:
        return C.l_opt * (1.0 + 0.2 * np.sin(2 * np.pi * 2.0 * t))

    def dl_ce(t: float) -> np.ndarray:
        return C.l_opt * 0.2 * 2 * np.pi * 2.0 * np.cos(2 * np.pi * 2.0 * t)

    def a_of_gamma(g: np.ndarray, t: float) -> np.ndarray:
        x = (rho(C, l_ce(t) / C.l_opt) * g) ** C.nu_act
        return (C.q0 + x) / (1 + x)

    g0 = np.full(6, 0.1)
    t_end = 1.0
    sol_g = solve_ivp(lambda t, g: C.m_act * (u - g), (0, t_end), g0, rtol=1e-11, atol=1e-13)
    sol_a = solve_ivp(
        lambda t, a: activation_rate(C, a, u, l_ce(t), dl_ce(t)),
        (0, t_end),
        a_of_gamma(g0, 0.0),
        rtol=1e-11,
        atol=1e-13,
    )
    np.testing.assert_allclose(sol_a.y[:, -1], a_of_gamma(sol_g.y[:, -1], t_end), atol=1e-7)


def test_rest_equilibrium_matches_spec():
    """Spec §8, static equilibrium under u0: q*, hand, l_MTU, l_CE, a, F_MTU and R F_MTU = G."""
    y = rest_state()
    m = forces(C, y)
    q_deg = np.degrees(y[0:2])
    assert rounds_to(q_deg[0], 60.45, 2) and rounds_to(q_deg[1], 81.14, 2)
    hand = hand_position(y[0:2])
    assert rounds_to(hand[0], 0.515, 3) and rounds_to(hand[1], 0.117, 3)
    for value, printed in zip(m["l_mtu"], (0.1665, 0.2167, 0.2443, 0.2665, 0.2869, 0.3195), strict=True):
        assert rounds_to(value, printed, 4)
    for value, printed in zip(y[4:10], (0.12524, 0.14855, 0.06800, 0.07699, 0.08007, 0.09670), strict=True):
        assert rounds_to(value, printed, 5)
    for value, printed in zip(y[4:10] / C.l_opt, (0.935, 1.061, 0.739, 0.828, 0.584, 0.761), strict=True):
        assert rounds_to(value, printed, 3)
    for value, printed in zip(y[10:16], (0.7485, 0.0631, 0.1558, 0.0251, 0.1273, 0.1718), strict=True):
        assert rounds_to(value, printed, 4)
    for value, printed in zip(m["F_mtu"], (625.9, 255.9, 146.4, 34.5, 9.9, 75.5), strict=True):
        assert rounds_to(value, printed, 1)
    tau = moment_arms(C, y[0:2]) @ m["F_mtu"]
    G = gravity_torque(C, y[0:2])
    assert rounds_to(tau[0], 9.134, 3) and rounds_to(tau[1], 1.800, 3)
    np.testing.assert_allclose(tau, G, atol=1e-9)
    assert np.max(np.abs(rhs(C, y, np.array(U0)))) < 1e-9  # a fixed point of the ODE


def test_relaxed_arm_hangs_near_the_bottom():
    """Spec §8: u = 0 settles (slowly: weakly damped) at q = (24.5, 11.2) deg, hand (0.35, -0.60) m."""
    res = simulate(np.zeros(6), rest_state(), None, SimSettings(max_time=25.0))
    assert res.settled and res.polished
    q_deg = np.degrees(res.q)
    assert rounds_to(q_deg[0], 24.5, 1) and rounds_to(q_deg[1], 11.2, 1)
    hand = hand_position(res.q)
    assert rounds_to(hand[0], 0.35, 2) and rounds_to(hand[1], -0.60, 2)
    # within the default 6 s it still swings: reported as unsettled, at the time limit
    short = make(workers=1, max_time=6.0, start="rest").apply(np.zeros(6))
    assert not short.settled and short.time_s == pytest.approx(6.0)
    assert np.linalg.norm(short.x - hand) < 0.08


#: A command whose joints are still by 2 s (the elbow pinned at its flexion limit) while two activations
#: drift with a creeping ``l_CE`` for ~15 s: it misses the 6 s hold (a row of a sim-arm run, 2026-12-21).
PINNED_AT_LIMIT = (0.364, 0.0, 0.239, 0.0, 0.193, 0.0)


def test_a_still_arm_that_misses_the_hold_is_settled_at_its_stable_fixed_point():
    """The fixed-point test at max_time: the outcome is the equilibrium a long hold reaches, not thrown away."""
    u = np.array(PINNED_AT_LIMIT)
    old = simulate(u, rest_state(), None, SimSettings(max_time=6.0, fixed_point_at_timeout=False))
    assert not old.settled  # the hold alone: unsettled
    new = simulate(u, rest_state(), None, SimSettings(max_time=6.0))
    assert new.settled and new.fixed_point and new.polished and np.isnan(new.t_settle)
    assert new.t == pytest.approx(6.0)
    long = simulate(u, rest_state(), None, SimSettings(max_time=60.0, fixed_point_at_timeout=False))
    assert long.settled and not long.fixed_point and long.t_settle > 6.0
    # the same equilibrium: the long hold's integrated state (its own polish is refused) to the solver's tolerance
    np.testing.assert_allclose(new.q, long.q, atol=1e-6)
    assert np.linalg.norm(hand_position(new.q) - hand_position(long.q)) < 1e-6
    assert np.max(np.abs(rhs(derive(), new.y, u))) < 1e-9
    # through the plugin: settled, recorded per row, and the switch is a plant field
    outcome = make(workers=1).apply(u)
    assert outcome.settled and bool(outcome.extras["fixed_point"])
    assert not bool(make(workers=1).apply(np.array(U0)).extras["fixed_point"])  # the hold alone settles u0
    assert not make(workers=1, fixed_point_at_timeout=False).apply(u).settled


def test_an_arm_still_swinging_at_max_time_stays_unsettled():
    """The test refuses an arm still moving: u = 0 swings for ~13 s, and at 4.17 and 4.65 s the swing passes within
    Newton's reach of its rest point (a first version of the test, without the joints' hold, accepted it there)."""
    for max_time in (2.0, 4.0, 4.17, 4.65, 6.0, 8.0):
        res = simulate(np.zeros(6), rest_state(), None, SimSettings(max_time=max_time))
        assert not res.settled and not res.fixed_point


# ---------------------------------------------------------------------------------------------- implementation


@pytest.mark.parametrize("one_sided", [False, True])
def test_single_state_rhs_equals_batched_rhs(one_sided):
    consts = derive(ArmParams.model_validate({"limits": {"one_sided": one_sided}}))
    rng = np.random.default_rng(1)
    y0 = rest_state()
    u = rng.random(6)
    Y = y0 + rng.normal(0, 1, (300, 16)) * np.r_[0.5, 0.5, 3, 3, [0.01] * 6, [0.2] * 6]
    Y[:, 0:2] = rng.uniform([-0.9, -0.2], [2.7, 2.9], (300, 2))  # inside and beyond the joint limits
    batched = rhs(consts, Y, u)
    single = np.stack([rhs_single(consts, y, u) for y in Y])
    np.testing.assert_allclose(single, batched, rtol=1e-12, atol=1e-12)


def test_jacobian_matches_central_differences():
    y = rest_state().copy()
    y[2:4] = (0.3, -0.5)
    u = np.array([0.4, 0.3, 0.2, 0.5, 0.1, 0.3])
    J = jacobian(C, y, u)
    h = 1e-6 * np.maximum(np.abs(y), 0.1)
    ref = np.stack(
        [(rhs(C, y + h[j] * np.eye(16)[j], u) - rhs(C, y - h[j] * np.eye(16)[j], u)) / (2 * h[j]) for j in range(16)],
        axis=1,
    )
    scale = np.maximum(np.abs(ref), 1.0)
    assert np.max(np.abs(J - ref) / scale) < 1e-4


def test_initial_state_is_at_force_equilibrium():
    u = np.array([0.3, 0.1, 0.2, 0.05, 0.4, 0.2])
    y = initial_state(np.radians([40.0, 70.0]), u)
    out = forces(C, y)
    assert np.max(np.abs(out["v"])) < 1e-9  # dl_CE = 0: CE + PEE balance the SEE at v = 0
    np.testing.assert_allclose(y[10:], steady_activation(C, u, y[4:10]))


def test_params_are_typed_sourced_and_overridable():
    for name, field in ArmParams.model_fields.items():
        assert field.description, name
    for sub in ("mtu", "activation", "muscles", "geometry", "segments", "limits"):
        model = type(getattr(ArmParams(), sub))
        for name, field in model.model_fields.items():
            assert field.description, f"{sub}.{name} has no description (unit and source)"
    h19 = ArmParams.model_validate({"mtu": {"preset": "H19", "R_se": 0.02}})
    mtu = h19.mtu
    assert (mtu.DW_des, mtu.DW_asc, mtu.A_rel0, mtu.B_rel0, mtu.L_pee0, mtu.R_se) == (0.45, 0.45, 0.2, 2.0, 0.95, 0.02)
    assert ArmParams.model_validate({"geometry": {"preset": "source"}}).geometry.a0[2] == 0.2859
    assert ArmParams().geometry.a0[2] == 0.2721 and ArmParams().geometry.a0[4] == 0.3055  # variant C
    assert ArmParams.model_validate({"segments": {"preset": "N"}}).segments.L1 == 0.309
    with pytest.raises(ValidationError):
        ArmParams.model_validate({"mtu": {"not_a_constant": 1.0}})
    with pytest.raises(ValidationError):
        ArmParams.model_validate({"muscles": {"F_max": [1.0, 2.0]}})
    with pytest.raises(ValidationError):
        SimArm.Config.model_validate({"params": {"limits": {"low_deg": [10, 5], "high_deg": [0, 150]}}})
    # a run config's plant section reaches the model
    arm = make(workers=1, params={"segments": {"L2": 0.30}})
    assert arm.params.segments.L2 == 0.30
    assert hand_position(np.array([0.0, 0.0]), arm.params)[1] == pytest.approx(-0.635)
    pickle.loads(pickle.dumps((ArmParams(), SimSettings())))  # picklable for the pool


# ---------------------------------------------------------------------------------------------- physics


def test_attractor_same_equilibrium_from_six_start_states():
    """The same u from 6 different start states (the ends of other commands) ends at the same hand position."""
    arm = make(workers=1, start="previous")
    u = np.array([0.3, 0.2, 0.25, 0.15, 0.2, 0.1])
    priors = [
        None,
        [0.6, 0.1, 0.1, 0.4, 0.1, 0.3],
        [0.1, 0.5, 0.4, 0.1, 0.5, 0.1],
        [0.9, 0.9, 0.9, 0.9, 0.9, 0.9],
        [0.2, 0.05, 0.6, 0.05, 0.6, 0.05],
        [0.05, 0.4, 0.05, 0.7, 0.05, 0.7],
    ]
    hands = []
    for prior in priors:
        arm.reset()
        if prior is not None:
            arm.apply(np.array(prior))
        start = arm.state.copy()
        out = arm.apply(u)
        assert out.settled
        hands.append(out.x)
        assert not np.allclose(start[:2], arm.state[:2])  # it did move
    hands = np.stack(hands)
    assert np.max(np.linalg.norm(hands - hands[0], axis=1)) < 1e-4
    # also without the Newton polish: the integration alone ends within 0.1 mm
    raw = make(workers=1, start="previous", polish=False)
    ends = []
    for prior in priors:
        raw.reset()
        if prior is not None:
            raw.apply(np.array(prior))
        ends.append(raw.apply(u).x)
    assert np.max(np.linalg.norm(np.stack(ends) - hands[0], axis=1)) < 1e-4


def test_cocontraction_keeps_the_posture_and_stiffens_the_joints():
    """Scaling an antagonistic pair by 1.5 moves the hand < 4 cm and raises the stiffness of the joints it spans.

    Stiffness is the static joint stiffness (Schur complement of the torque balance with the muscles
    re-equilibrated), checked against the response to a small external torque.
    """
    start = rest_state()
    base_u = np.array([0.3, 0.3, 0.2, 0.2, 0.2, 0.2])
    base = simulate(base_u, start)
    K0 = joint_stiffness(C, base.y, base_u)
    spans = {(0, 1): [0], (2, 3): [1], (4, 5): [0, 1]}
    for pair, joints in spans.items():
        u = base_u.copy()
        u[list(pair)] *= 1.5
        res = simulate(u, start)
        assert res.settled
        assert np.linalg.norm(hand_position(res.q) - hand_position(base.q)) < 0.04
        K = joint_stiffness(C, res.y, u)
        for j in joints:
            assert K[j, j] > K0[j, j] + 0.5, (pair, K0, K)
    # the stiffness is what a small torque feels: dq = K^-1 dtau
    x0 = np.concatenate((base.y[0:2], base.y[4:10]))
    torque = np.array([0.05, -0.03])
    x1 = solve_static(C, x0, base_u, torque=torque)
    assert x1 is not None
    np.testing.assert_allclose(x1[0:2] - x0[0:2], np.linalg.solve(K0, torque), rtol=2e-3)
    assert np.max(np.abs(static_residual(C, x0, base_u))) < 1e-8


def test_no_nan_and_inside_the_box_for_random_and_corner_commands(survey, arm):
    _, outs = survey
    xs = np.stack([o.x for o in outs])
    assert np.all(np.isfinite(xs))
    assert np.all(arm.bounding_box.contains(xs))
    for o in outs:
        assert np.all(np.isfinite(o.extras["l_ce"])) and np.all(o.extras["l_ce"] > 0)
        assert np.all((o.extras["a"] > 0) & (o.extras["a"] < 1))
        assert 0 < o.time_s <= 6.0 + 1e-9
    settled = np.array([o.settled for o in outs])
    assert settled[:200].mean() > 0.95  # a few weakly activated ones creep or swing past 6 s
    assert all(o.time_s == pytest.approx(6.0) for o in np.array(outs)[~settled])


# ---------------------------------------------------------------------------------------------- plugin


def test_plant_protocol_and_attributes(arm):
    assert isinstance(arm, Plant)
    assert arm.limits.low == (0.0,) * 6 and arm.limits.high == (1.0,) * 6
    np.testing.assert_array_equal(arm.u0, [0.22, 0.05, 0.12, 0.05, 0.15, 0.12])
    assert arm.x_units == "m"
    assert arm.antagonistic_pairs == ((0, 1), (2, 3), (4, 5))
    assert arm.bounding_box.low == (-0.2, -0.75) and arm.bounding_box.high == (0.75, 0.35)


def test_check_plant_conformance():
    check_plant(SimArm, SimArm.Config(workers=2))


@pytest.mark.parametrize(
    "bad",
    [np.full(6, 1.5), np.r_[0.1, 0.1, -0.2, 0.1, 0.1, 0.1], np.full(6, np.nan), np.zeros(5), np.zeros((1, 6))],
)
def test_refuses_commands_outside_the_unit_cube(arm, bad):
    with pytest.raises(UsageError, match=r"\[0, 1\]\^6|shape"):
        arm.apply(bad)


def test_refusal_messages_name_the_range(arm):
    with pytest.raises(UsageError, match=r"must lie in \[0, 1\]\^6"):
        arm.apply(np.full(6, 2.0))
    with pytest.raises(UsageError, match=r"\(N, 6\)"):
        arm.apply_batch(np.zeros(6))
    with pytest.raises(UsageError, match="NaN"):
        arm.apply_batch(np.full((2, 6), np.nan))


def test_apply_batch_is_bit_identical_for_any_worker_count_and_order():
    rng = np.random.default_rng(3)
    commands = rng.random((6, 6))
    one, two = make(workers=1), make(workers=2)
    try:
        a = one.apply_batch(commands)
        b = two.apply_batch(commands)
        c = two.apply_batch(commands[::-1])[::-1]
        for oa, ob, oc in zip(a, b, c, strict=True):
            assert np.array_equal(oa.x, ob.x) and np.array_equal(oa.x, oc.x)
            assert np.array_equal(oa.extras["l_ce"], ob.extras["l_ce"])
            assert oa.settled == ob.settled and oa.time_s == ob.time_s
        # a single apply from rest gives the same
        rest = make(workers=1, start="rest")
        assert np.array_equal(rest.apply(commands[0]).x, a[0].x)
    finally:
        two.close()
        two.close()  # safe twice
        one.close()


def test_start_previous_vs_rest_and_batch_leaves_the_state():
    arm = make(workers=1)  # start = "previous" by default
    rest = arm.rest.copy()
    u = np.array([0.5, 0.1, 0.3, 0.1, 0.2, 0.2])
    out = arm.apply(u)
    assert not np.allclose(arm.state, rest)
    np.testing.assert_allclose(arm.state[0:2], out.extras["q"])
    before = arm.state.copy()
    arm.apply_batch(np.array([U0, u]))
    np.testing.assert_array_equal(arm.state, before)
    arm.reset()
    np.testing.assert_array_equal(arm.state, rest)


def test_outcome_joints_extras_and_trajectory():
    arm = make(workers=1, outcome="joints", record_trajectory=True, start="rest")
    assert arm.x_units == "rad" and arm.bounding_box.dim == 2
    out = arm.apply(arm.u0)
    np.testing.assert_allclose(out.x, np.radians([60.45, 81.14]), atol=1e-4)
    assert out.settled and out.time_s >= 0.2  # it must hold still for `hold` seconds
    assert out.extras["l_ce"].shape == (6,) and out.extras["q"].shape == (2,) and out.extras["a"].shape == (6,)
    np.testing.assert_allclose(out.extras["hand"], [0.515, 0.117], atol=5e-4)
    t, y = out.extras["trajectory_t"], out.extras["trajectory_y"]
    assert t.ndim == 1 and y.shape == (t.size, 16) and t[0] == 0.0 and t[-1] == pytest.approx(out.time_s)
    assert "trajectory_t" not in make(workers=1).apply(arm.u0).extras


def test_method_defaults_are_the_thesis_geometry_and_leave_kernel_and_beta_to_the_data():
    hand = SimArm.method_defaults(SimArm.Config())
    assert hand == {
        "method": {
            "c": 0.02,
            "trust_radius": 0.1,
            "target_separation": 0.02,
            "target_memory": 200,
            "n_noisy": 22,
            "noise_common": 1 / 15,
            "noise_opposite": 1 / 30,
            "eta": 1e-5,
            "epochs": 30,
        },
        "inverse": {"lr": 5e-4},
    }
    joints = SimArm.method_defaults({"outcome": "joints"})
    assert joints["method"]["c"] == pytest.approx(0.06) and "beta" not in joints["method"]
    assert SimArm.Config.model_validate({"outcome": "joints"}).outcome == "joints"
    assert SimArm.method_defaults(None) == hand
