"""Firmware state machine: boot, arming, RANGE, slew flag, watchdog, overpressure, e-stop latch."""

from __future__ import annotations

import math

import pytest

from aiml_robot.codec import (
    Arm,
    ErrorCode,
    ErrorReply,
    EStop,
    Flag,
    Heartbeat,
    Identify,
    IdentifyReply,
    Read,
    SetPressures,
    State,
    StateReply,
    Vent,
    crc16_ccitt_false,
    decode_reply,
    encode,
)
from aiml_robot.firmware import Firmware, FirmwareConfig, FirstOrderPhysics, PlantPhysics


def make(**config) -> tuple[Firmware, FirstOrderPhysics]:
    physics = FirstOrderPhysics()
    return Firmware(physics, FirmwareConfig(**config)), physics


def armed(**config) -> tuple[Firmware, FirstOrderPhysics]:
    fw, physics = make(**config)
    assert isinstance(fw.handle(Arm(1)), StateReply)
    return fw, physics


def run(fw: Firmware, seconds: float, heartbeat_s: float = 0.1) -> None:
    """Advance ``seconds`` with a heartbeat every ``heartbeat_s``, as a healthy host does."""
    for _ in range(round(seconds / heartbeat_s)):
        fw.advance(heartbeat_s)
        fw.handle(Heartbeat(99))


def test_stand_in_physics_satisfies_the_protocol() -> None:
    assert isinstance(FirstOrderPhysics(), PlantPhysics)


def test_boots_safe_and_vented() -> None:
    fw, physics = make()
    reply = fw.handle(Read(1))
    assert isinstance(reply, StateReply)
    assert reply.state is State.SAFE and reply.pressures == (0,) * 5 and reply.t_ms == 0
    assert fw.valve_command_mbar == (0.0,) * 5
    fw.advance(1.0)  # nothing happens while SAFE: no watchdog, no pressure
    assert fw.state is State.SAFE and fw.t_ms == 1000 and max(physics.pressures()) == 0.0


def test_identify_reports_the_config() -> None:
    fw, _ = make(pmax_mbar=4000, wd_ms=200)
    assert fw.handle(Identify(9)) == IdentifyReply(9, "aiml-emu-0.1", 1, 4000, 200, 5, 2)


def test_setpoints_need_arming() -> None:
    fw, _ = make()
    assert fw.handle(SetPressures(2, (1000, 0, 0, 0, 0))) == ErrorReply(2, ErrorCode.NOT_ARMED)
    assert fw.setpoints_mbar == (0.0,) * 5
    assert fw.handle(Arm(3)).state is State.ARMED
    assert isinstance(fw.handle(SetPressures(4, (1000, 0, 0, 0, 0))), StateReply)
    assert fw.setpoints_mbar == (1000.0, 0, 0, 0, 0)


@pytest.mark.parametrize("bad", [(5001, 0, 0, 0, 0), (0, -1, 0, 0, 0), (0, 0, 0, 0, 99999)])
def test_out_of_range_setpoints_are_rejected_not_clamped(bad) -> None:
    fw, _ = armed()
    fw.handle(SetPressures(2, (1000, 1000, 0, 0, 0)))
    assert fw.handle(SetPressures(3, bad)) == ErrorReply(3, ErrorCode.RANGE)
    assert fw.setpoints_mbar == (1000.0, 1000.0, 0, 0, 0)  # the whole frame is refused
    assert fw.state is State.ARMED


def test_range_is_against_the_configured_pmax() -> None:
    fw, _ = armed(pmax_mbar=3000)
    assert fw.handle(SetPressures(2, (3001, 0, 0, 0, 0))) == ErrorReply(2, ErrorCode.RANGE)
    assert isinstance(fw.handle(SetPressures(3, (3000, 0, 0, 0, 0))), StateReply)


def test_slew_limit_and_flag() -> None:
    fw, _ = armed(slew_mbar_per_s=2000.0)
    reply = fw.handle(SetPressures(2, (5000, 0, 0, 0, 1000)))
    assert reply.flags & Flag.SLEW_LIMITED
    run(fw, 1.0)
    assert fw.valve_command_mbar[0] == pytest.approx(2000.0)  # 2 bar/s
    assert fw.valve_command_mbar[4] == pytest.approx(1000.0)  # reached after 0.5 s
    assert fw.handle(Read(3)).flags & Flag.SLEW_LIMITED
    run(fw, 1.5)
    assert fw.valve_command_mbar == pytest.approx((5000.0, 0, 0, 0, 1000.0))
    assert not fw.handle(Read(4)).flags & Flag.SLEW_LIMITED
    # Coming down is slew-limited too; venting is not.
    fw.handle(SetPressures(5, (0, 0, 0, 0, 1000)))
    run(fw, 0.5)
    assert fw.valve_command_mbar[0] == pytest.approx(4000.0)
    fw.handle(Vent(6))
    assert fw.valve_command_mbar == (0.0,) * 5 and fw.state is State.SAFE


def test_pressures_follow_and_are_reported() -> None:
    fw, _ = armed(slew_mbar_per_s=math.inf)
    fw.handle(SetPressures(2, (2500, 0, 0, 5000, 1)))
    run(fw, 2.0)
    reply = fw.handle(Read(4))
    assert reply.pressures == pytest.approx((2500, 0, 0, 5000, 1), abs=2)
    assert reply.angles != (0, 0)


@pytest.mark.parametrize("wd_ms", [50, 500, 2000])
def test_watchdog_vents_within_wd_ms(wd_ms: int) -> None:
    fw, _ = armed(wd_ms=wd_ms, slew_mbar_per_s=math.inf)
    fw.handle(SetPressures(2, (3000, 3000, 0, 0, 0)))  # a valid frame at t = 0
    fw.advance((wd_ms - 1) / 1000)
    assert fw.state is State.ARMED and fw.valve_command_mbar[0] == 3000.0
    fw.advance(0.001)  # t = wd_ms since the last valid frame
    assert fw.state is State.FAULT_WD
    assert fw.valve_command_mbar == (0.0,) * 5 and fw.setpoints_mbar == (0.0,) * 5
    assert fw.counts["watchdog_trips"] == 1


def test_watchdog_is_fed_by_any_valid_frame_only() -> None:
    fw, _ = armed(wd_ms=100)
    for _ in range(10):
        fw.advance(0.08)
        fw.handle(Read(2))
    assert fw.state is State.ARMED
    for _ in range(2):  # frames that do not decode do not feed it, even when answered
        fw.advance(0.05)
        assert fw.handle_line(b"Q 5*%04X\n" % crc16_ccitt_false(b"Q 5")) is not None
    assert fw.state is State.FAULT_WD


def test_leaving_fault_wd_needs_an_explicit_arm() -> None:
    fw, _ = armed(wd_ms=100)
    fw.advance(0.2)
    assert fw.state is State.FAULT_WD
    assert fw.handle(SetPressures(2, (1000, 0, 0, 0, 0))) == ErrorReply(2, ErrorCode.NOT_ARMED)
    reply = fw.handle(Read(3))
    assert reply.state is State.FAULT_WD and reply.flags & Flag.WATCHDOG_RECOVERED
    fw.advance(1.0)
    assert fw.state is State.FAULT_WD  # frames alone do not re-arm
    reply = fw.handle(Arm(4))
    assert reply.state is State.ARMED and not reply.flags & Flag.WATCHDOG_RECOVERED
    assert fw.setpoints_mbar == (0.0,) * 5  # arming never restores old pressures


def test_watchdog_flag_survives_vent_until_next_arm() -> None:
    fw, _ = armed(wd_ms=100)
    fw.advance(0.2)
    assert fw.handle(Vent(2)).state is State.SAFE
    assert fw.handle(Read(3)).flags & Flag.WATCHDOG_RECOVERED
    assert not fw.handle(Arm(4)).flags & Flag.WATCHDOG_RECOVERED


def test_watchdog_on_link_time() -> None:
    fw, _ = armed(wd_ms=500, tick_ms=10)
    fw.advance(100.0, link_dt_s=0.1)  # 100 s of physics in 0.1 s of wall time
    assert fw.state is State.ARMED and fw.t_ms == 100_000
    fw.advance(100.0, link_dt_s=0.4)
    assert fw.state is State.FAULT_WD


def test_estop_is_latched() -> None:
    fw, _ = armed(slew_mbar_per_s=math.inf)
    fw.handle(SetPressures(2, (4000, 0, 0, 0, 0)))
    fw.advance(0.05)
    fw.handle(Heartbeat(3))
    reply = fw.handle(EStop(4))
    assert reply.state is State.ESTOP and fw.valve_command_mbar == (0.0,) * 5
    assert fw.handle(Arm(5)) == ErrorReply(5, ErrorCode.ESTOP)
    assert fw.handle(SetPressures(6, (100, 0, 0, 0, 0))) == ErrorReply(6, ErrorCode.ESTOP)
    assert fw.handle(Vent(7)).state is State.ESTOP  # V vents but does not leave ESTOP
    fw.advance(5.0)
    assert fw.handle(Read(8)).state is State.ESTOP
    assert fw.handle(Identify(9)).seq == 9
    fw.reset()  # power cycle
    assert fw.state is State.SAFE and fw.t_ms == 0
    assert fw.handle(Arm(10)).state is State.ARMED


def test_hardware_estop_from_any_state() -> None:
    fw, _ = make()
    fw.press_estop()
    assert fw.state is State.ESTOP


def test_overpressure_vents_and_faults() -> None:
    fw, physics = armed()
    physics.p[2] = 5.4  # above pmax + margin (5.3 bar)
    fw.advance(0.001)
    assert fw.state is State.FAULT_OP and fw.fault_cause is ErrorCode.OVERPRESSURE
    assert fw.valve_command_mbar == (0.0,) * 5
    assert fw.handle(Arm(2)) == ErrorReply(2, ErrorCode.OVERPRESSURE)
    assert fw.handle(SetPressures(3, (0,) * 5)) == ErrorReply(3, ErrorCode.NOT_ARMED)
    fw.advance(2.0)  # vented: the pressure decays
    assert fw.handle(Vent(4)).state is State.SAFE
    assert fw.handle(Arm(5)).state is State.ARMED


def test_broken_pressure_sensor_faults_and_flags() -> None:
    fw, physics = armed()
    physics.p[0] = math.nan
    fw.advance(0.001)
    assert fw.state is State.FAULT_OP and fw.fault_cause is ErrorCode.SENSOR
    reply = fw.handle(Read(2))
    assert reply.flags & Flag.SENSOR_RANGE and reply.pressures[0] == -500
    assert fw.handle(Arm(3)) == ErrorReply(3, ErrorCode.SENSOR)


def test_supply_low_flag() -> None:
    fw, physics = make()
    assert not fw.handle(Read(1)).flags & Flag.SUPPLY_LOW
    physics.supply_bar = 3.0
    assert fw.handle(Read(2)).flags & Flag.SUPPLY_LOW


def test_unparseable_frames_get_no_answer_bad_op_and_bad_args_do() -> None:
    fw, _ = make()
    assert fw.handle_line(b"R 1*0000\n") is None  # bad CRC
    assert fw.handle_line(b"garbage\n") is None
    body = b"Q 5"
    assert decode_reply(fw.handle_line(body + b"*%04X\n" % crc16_ccitt_false(body))) == ErrorReply(5, ErrorCode.BAD_OP)
    body = b"P 6 1 2"
    assert decode_reply(fw.handle_line(body + b"*%04X\n" % crc16_ccitt_false(body))) == ErrorReply(
        6, ErrorCode.BAD_ARGS
    )
    assert decode_reply(fw.handle_line(encode(Read(7)))).seq == 7


def test_config_validation() -> None:
    for bad in ({"wd_ms": 49}, {"wd_ms": 2001}, {"pmax_mbar": 5001}, {"pmax_mbar": 0}, {"fw": "a b"}):
        with pytest.raises(ValueError):
            FirmwareConfig(**bad)
