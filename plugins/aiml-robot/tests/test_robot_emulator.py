"""The emulator over a real pty (pyserial, as the host driver will open it) and over TCP."""

from __future__ import annotations

import time

import pytest
import serial

from aiml_robot.codec import (
    Arm,
    EStop,
    FrameError,
    FrameReader,
    Identify,
    IdentifyReply,
    Read,
    Reply,
    Request,
    SetPressures,
    State,
    StateReply,
    encode,
)
from aiml_robot.emulator import Emulator, FaultConfig


def exchange(port: serial.SerialBase, request: Request) -> Reply | FrameError | None:
    """Send one request and read one reply line (``None`` on timeout)."""
    port.write(encode(request))
    line = port.readline()
    if not line:
        return None
    items = FrameReader("reply").feed(line)
    assert len(items) == 1
    return items[0]


@pytest.fixture
def emulator():
    with Emulator(time_scale=1.0, tcp_port=0) as em:
        yield em


def test_identify_arm_set_read_over_a_real_pty(emulator: Emulator) -> None:
    with serial.serial_for_url(emulator.path, baudrate=115200, timeout=0.2, exclusive=True) as port:
        port.reset_input_buffer()
        ident = exchange(port, Identify(1))
        assert isinstance(ident, IdentifyReply)
        assert (ident.seq, ident.proto, ident.pmax, ident.nmus, ident.njoint) == (1, 1, 5000, 5, 2)
        armed = exchange(port, Arm(2))
        assert isinstance(armed, StateReply) and armed.seq == 2 and armed.state is State.ARMED
        reply = exchange(port, SetPressures(3, (2000, 0, 0, 0, 500)))
        assert isinstance(reply, StateReply) and reply.state is State.ARMED
        time.sleep(0.3)
        state = exchange(port, Read(4))
        assert isinstance(state, StateReply) and state.seq == 4 and state.state is State.ARMED
        assert state.pressures[0] > 0 and state.t_ms >= 200  # lenient: the machine may be loaded
        assert exchange(port, EStop(5)).state is State.ESTOP


def test_pty_is_exclusive(emulator: Emulator) -> None:
    with (
        serial.serial_for_url(emulator.path, baudrate=115200, timeout=0.2, exclusive=True),
        pytest.raises(serial.SerialException),
    ):
        serial.serial_for_url(emulator.path, baudrate=115200, timeout=0.2, exclusive=True)


def test_watchdog_trips_when_the_host_goes_quiet() -> None:
    from aiml_robot.firmware import Firmware, FirmwareConfig, FirstOrderPhysics

    firmware = Firmware(FirstOrderPhysics(), FirmwareConfig(wd_ms=50))
    with (
        Emulator(firmware, time_scale=20.0) as em,
        serial.serial_for_url(em.path, baudrate=115200, timeout=0.2, exclusive=True) as port,
    ):
        assert exchange(port, Arm(1)).state is State.ARMED
        time.sleep(0.15)  # 150 ms wall > wd_ms on the wall clock (3 s of device time)
        reply = exchange(port, Read(2))
        assert reply.state is State.FAULT_WD and reply.t_ms >= 1000  # device time runs 20x


def test_tcp_socket_url(emulator: Emulator) -> None:
    assert emulator.tcp_url is not None
    with serial.serial_for_url(emulator.tcp_url, baudrate=115200, timeout=0.2) as port:
        assert isinstance(exchange(port, Identify(7)), IdentifyReply)


def test_fault_injection_corrupts_and_drops() -> None:
    with (
        Emulator(faults=FaultConfig(corrupt_pct=100.0, seed=1)) as em,
        serial.serial_for_url(em.path, baudrate=115200, timeout=0.2, exclusive=True) as port,
    ):
        for seq in range(1, 6):
            item = exchange(port, Read(seq))
            assert isinstance(item, FrameError) and item.reason in ("crc", "charset", "framing")
        assert em.counts["corrupted"] == 5
    with (
        Emulator(faults=FaultConfig(drop_pct=100.0, seed=1)) as em,
        serial.serial_for_url(em.path, baudrate=115200, timeout=0.05, exclusive=True) as port,
    ):
        assert exchange(port, Read(1)) is None
        assert em.counts["dropped"] == 1
