"""The pneumatic arm model: force law, rest posture, both kernels agree, friction history, firmware on top."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aiml_robot.codec import Arm, Heartbeat, SetPressures, State
from aiml_robot.firmware import Firmware, FirmwareConfig, PlantPhysics
from aiml_robot.physics import ArmParams, ArmState, PneumaticArmPhysics, muscle_forces, simulate

PARAMS = ArmParams()
U0_BAR = np.array([1.0, 2.0, 1.0, 2.0, 0.5])  # the thesis's robot u0 at p_max = 5 bar


def hold(physics: PneumaticArmPhysics, p_bar, seconds: float, slew_bar_per_s: float = 2.0) -> None:
    """Ramp the valve commands to ``p_bar`` at the firmware's slew limit, then hold them (1 ms ticks)."""
    target = np.asarray(p_bar, dtype=float)
    current = np.asarray(physics._arm.cmd, dtype=float)
    for _ in range(round(seconds / 0.001)):
        current = current + np.clip(target - current, -slew_bar_per_s * 0.001, slew_bar_per_s * 0.001)
        physics.set_pressures(current.tolist())
        physics.step(0.001)


def test_satisfies_the_firmware_protocol() -> None:
    assert isinstance(PneumaticArmPhysics(), PlantPhysics)


def test_mckibben_force_law() -> None:
    p = PARAMS
    assert p.tondu_a == pytest.approx(3 / math.tan(math.radians(20)) ** 2)
    assert p.tondu_b == pytest.approx(1 / math.sin(math.radians(20)) ** 2)
    assert p.max_force(5.0) == pytest.approx(553.6, abs=0.5)  # a 10 mm PAM at 5 bar: Festo DMSP-10 class
    # the unit's tension balances the PAM law with the spring: F = P (a (1 - k eps)^2 - b) = k_s (e + l0 eps)
    q = np.array([0.3, 0.5])
    F, eps = muscle_forces(p, [1.0, 2.0, 1.0, 2.0, 0.5], q)
    P = np.array([1.0, 2.0, 1.0, 2.0, 0.5]) * 1e5 * p.pam_area
    pam = P * (p.tondu_a * (1 - p.tondu_k * eps) ** 2 - p.tondu_b)
    taut = (F > 0) & (eps > 0)
    assert taut.sum() >= 3
    np.testing.assert_allclose(F[taut], pam[taut], rtol=1e-9)
    assert np.all(eps <= p.max_contraction + 1e-12) and np.all(eps >= 0)
    # vented muscles on a slack unit pull nothing; more pressure never pulls less
    F0, _ = muscle_forces(p, np.zeros(5), np.asarray(p.joint_low))
    np.testing.assert_allclose(F0, 0.0, atol=1e-9)
    forces = [muscle_forces(p, np.full(5, bar), q)[0] for bar in np.linspace(0, 5, 11)]
    assert np.all(np.diff(np.stack(forces), axis=0) >= -1e-9)
    # a vented PAM stretched past its rest length is a cable: the spring carries k_s e
    far = np.array([0.6, 1.0])  # extensors stretched
    Fv, epsv = muscle_forces(p, np.zeros(5), far)
    e = (far - np.asarray(p.joint_low)) @ np.asarray(p.moment_arms).T - p.slack
    np.testing.assert_allclose(Fv, np.maximum(np.asarray(p.spring_rate) * e, 0.0), atol=1e-9)
    assert np.all(epsv[Fv > 1e-6] == 0)


def test_vented_arm_rests_exactly_on_its_stops() -> None:
    physics = PneumaticArmPhysics()
    physics.step(1.0)
    assert physics.angles() == list(PARAMS.joint_low) and physics.velocities() == [0.0, 0.0]
    hold(physics, [0, 5, 0, 5, 5], 4.0)  # raise the arm
    assert physics.angles()[0] > 0.5 and physics.angles()[1] > 1.0
    physics.set_pressures([0.0] * 5)  # vent (the firmware bypasses its slew limit here)
    physics.step(3.0)
    assert physics.angles() == list(PARAMS.joint_low), "from anywhere, venting returns to the same rest state"
    assert physics.pressures() == [0.0] * 5 and physics.velocities() == [0.0, 0.0]


def test_pressure_dynamics_first_order() -> None:
    physics = PneumaticArmPhysics()
    physics.set_pressures([2.0] * 5)
    physics.step(PARAMS.tau_fill)
    np.testing.assert_allclose(physics.pressures(), 2.0 * (1 - math.exp(-1)), rtol=1e-3)
    physics.step(2.0)
    assert physics.pressures() == [2.0] * 5  # snapped exactly onto the command
    physics.supply_bar = 1.5  # a valve cannot deliver more than the supply
    physics.set_pressures([3.0] * 5)
    physics.step(2.0)
    assert physics.pressures() == [1.5] * 5


def test_scalar_kernel_matches_the_vectorised_reference() -> None:
    rng = np.random.default_rng(3)
    commands = np.vstack([[0, 5, 0, 5, 5], [5, 0, 5, 0, 0], U0_BAR, rng.random((4, 5)) * 5])
    state = ArmState(PARAMS, len(commands))
    arms = [PneumaticArmPhysics() for _ in commands]
    for arm, cmd in zip(arms, commands, strict=True):
        arm.set_pressures(cmd.tolist())
    for _ in range(10):  # 2 s, through the ramp-up, stick-slip and the stops
        simulate(commands, 0.2, state=state)
        for arm in arms:
            arm.step(0.2)
        scalar = np.array([arm.angles() for arm in arms])
        np.testing.assert_allclose(scalar, state.q, atol=1e-12)


def test_history_dependence_from_two_sides_but_not_from_rest() -> None:
    def from_rest() -> np.ndarray:
        arm = PneumaticArmPhysics()
        hold(arm, U0_BAR, 6.0)
        return np.array(arm.angles())

    first, second = from_rest(), from_rest()
    assert np.array_equal(first, second), "from rest, the same pressures give the same angles"
    below = PneumaticArmPhysics()
    hold(below, [2.0, 1.0, 2.0, 1.0, 0.0], 3.0)  # extensor-heavy: the arm stays low
    hold(below, U0_BAR, 6.0)
    above = PneumaticArmPhysics()
    hold(above, [0.0, 3.5, 0.0, 3.5, 1.5], 4.0)  # flexor-heavy: the arm comes from above
    hold(above, U0_BAR, 6.0)
    for arm in (below, above):
        assert arm.velocities() == [0.0, 0.0], "the arm is stuck (static friction), not still moving"
    gap = np.degrees(np.array(above.angles()) - np.array(below.angles()))
    assert gap[0] > 0.2, f"approaching from above should stop higher (friction band), got {gap} deg"
    assert np.all(np.abs(gap) < 3.0), f"but within a friction band of a few degrees, got {gap} deg"


def test_joint_ranges_are_small_and_not_a_rectangle() -> None:
    corners = np.array(np.meshgrid(*[[0.0, 5.0]] * 5, indexing="ij")).reshape(5, -1).T
    state = simulate(corners, 5.0, slew_bar_per_s=2.0)
    q = state.q
    span = q.max(0) - q.min(0)
    assert 0.4 < span[0] < 1.0 and 0.7 < span[1] < 1.5, f"joint ranges {span} rad"
    assert np.all(q >= np.asarray(PARAMS.joint_low)) and np.all(q <= np.asarray(PARAMS.joint_high))
    # not a rectangle: at the highest shoulder postures the elbow cannot flex as far as elsewhere
    top = q[:, 0] > q[:, 0].max() - 0.05
    assert q[top, 1].max() < q[:, 1].max() - 0.3, "the corner (max shoulder, max elbow) should be unreachable"


def test_firmware_on_the_arm_physics_trips_on_injected_overpressure() -> None:
    physics = PneumaticArmPhysics()
    firmware = Firmware(physics, FirmwareConfig())
    firmware.handle(Arm(1))
    firmware.handle(SetPressures(2, (1000, 2000, 1000, 2000, 500)))
    for _ in range(40):
        firmware.advance(0.1)
        firmware.handle(Heartbeat(3))
    assert firmware.state is State.ARMED and max(physics.pressures()) == pytest.approx(2.0)
    physics.p[1] = 5.6
    firmware.advance(0.002)
    assert firmware.state is State.FAULT_OP and firmware.valve_command_mbar == (0.0,) * 5
