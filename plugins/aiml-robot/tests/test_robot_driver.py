"""The host driver over the real emulator pty (and TCP): retries, stale replies, reconnects, heartbeat, safety."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time

import numpy as np
import pytest
import serial

from aiml.errors import UsageError
from aiml_robot.codec import Arm, Flag, Read, SetPressures, State, StateReply, encode
from aiml_robot.driver import (
    EStopError,
    HandshakeError,
    Link,
    LinkConfig,
    LinkError,
    ReconnectedError,
    RobotDriver,
)
from aiml_robot.emulator import Emulator, FaultConfig
from aiml_robot.firmware import Firmware, FirmwareConfig, FirstOrderPhysics


def emulator(faults: FaultConfig | None = None, tcp: bool = False, **firmware) -> Emulator:
    """A started emulator over the fast placeholder physics (these tests are about the link)."""
    em = Emulator(
        Firmware(FirstOrderPhysics(), FirmwareConfig(**firmware)),
        time_scale=1.0,
        tcp_port=0 if tcp else None,
        faults=faults,
    )
    em.start()
    return em


@pytest.fixture
def em():
    em = emulator()
    yield em
    em.stop()


def open_link(port: str, **config) -> Link:
    link = Link(LinkConfig(port=port, **config))
    link.open()
    return link


def test_handshake_and_leftover_replies_are_flushed(em: Emulator) -> None:
    with serial.serial_for_url(em.path, baudrate=115200, timeout=0.2, exclusive=True) as raw:
        for seq in range(1, 4):
            raw.write(encode(Read(seq)))  # replies nobody reads stay in the pty
        time.sleep(0.1)
    link = open_link(em.path)
    try:
        assert link.identity is not None and link.identity.proto == 1 and link.identity.pmax == 5000
        reply = link.request(Read)
        assert isinstance(reply, StateReply) and reply.seq == link.seq
        counts = link.counters()
        assert counts["stale"] == 0 and counts["frames_sent"] == 2 and counts["replies"] == 2
    finally:
        link.close()


def test_corrupted_and_dropped_replies_every_command_succeeds_no_stale_accepted() -> None:
    em = emulator(FaultConfig(corrupt_pct=5.0, drop_pct=2.0, seed=11))
    link = open_link(em.path, reply_timeout_s=0.25)  # > a busy machine's scheduling delays: timeouts = faults
    rng = np.random.default_rng(0)
    try:
        assert link.request(Arm).state is State.ARMED
        for i in range(200):
            if i % 2:
                mbar = tuple(int(v) for v in rng.integers(0, 3000, 5))
                reply = link.request(lambda seq, mbar=mbar: SetPressures(seq, mbar))
                assert em.firmware.setpoints_mbar == tuple(float(v) for v in mbar)
            else:
                reply = link.request(Read)
            assert isinstance(reply, StateReply) and reply.state is State.ARMED
            assert reply.seq == link.seq, "a reply is accepted only for the request in flight"
        counts = link.counters()
        assert counts["crc_errors"] + counts["frame_errors"] > 0 and counts["timeouts"] > 0
        assert counts["retries"] == counts["timeouts"] and counts["link_errors"] == 0
        assert em.counts["corrupted"] > 0 and em.counts["dropped"] > 0
    finally:
        link.close()
        em.stop()


def test_late_replies_are_dropped_as_stale() -> None:
    em = emulator(FaultConfig(delay_pct=30.0, delay_s=0.08, seed=3))
    link = open_link(em.path, retries=5)
    try:
        for _ in range(40):
            reply = link.request(Read)
            assert reply.seq == link.seq
        counts = link.counters()
        assert counts["stale"] > 0, counts
        assert counts["stale"] <= counts["timeouts"]
    finally:
        link.close()
        em.stop()


def test_unanswered_requests_raise_after_three_retries(em: Emulator) -> None:
    link = open_link(em.path)
    try:
        em.faults = FaultConfig(drop_pct=100.0)
        with pytest.raises(LinkError, match="after 4 attempts"):
            link.request(Read)
        counts = link.counters()
        assert counts["timeouts"] == 4 and counts["retries"] == 3 and counts["link_errors"] == 1
        assert len({link.seq - i for i in range(4)}) == 4  # each attempt had its own seq
    finally:
        link.close()


def test_handshake_refuses_a_device_with_a_lower_pmax() -> None:
    em = emulator(pmax_mbar=4000)
    try:
        with pytest.raises(HandshakeError, match="pmax"):
            open_link(em.path)
        link = open_link(em.path, p_max_mbar=4000)  # a host that asks for no more is fine
        link.close()
    finally:
        em.stop()


@pytest.mark.parametrize("auto_rearm", [False, True])
def test_reconnect_after_unplug_rehandshakes_and_rearms_only_if_asked(auto_rearm: bool) -> None:
    em = emulator(tcp=True, wd_ms=50)
    assert em.tcp_url is not None
    link = open_link(em.tcp_url, reconnect_first_s=0.12, auto_rearm=auto_rearm)
    try:
        assert link.request(Arm).state is State.ARMED
        em.unplug()
        time.sleep(0.02)
        with pytest.raises(ReconnectedError) as info:
            link.request(Read)
        assert info.value.rearmed is auto_rearm
        counts = link.counters()
        assert counts["reconnects"] == 1 and link.epoch == 1 and em.counts["unplugged"] == 1
        state = link.request(Read)
        # >= 120 ms without a frame tripped the 50 ms watchdog; only auto_rearm arms again
        assert state.state is (State.ARMED if auto_rearm else State.FAULT_WD)
    finally:
        link.close()
        em.stop()


def test_reconnect_gives_up() -> None:
    em = emulator(tcp=True)
    assert em.tcp_url is not None
    link = open_link(em.tcp_url, reconnect_give_up_s=0.3)
    em.stop()
    start = time.monotonic()
    with pytest.raises(LinkError, match="gave up reconnecting"):
        link.request(Read)
    # at least the configured 0.3 s of retries, and well short of the 10 s default (a bound on which
    # setting was used, loose enough for a loaded machine; not a speed test)
    assert 0.2 < time.monotonic() - start < 8.0
    assert link.counters()["link_errors"] == 1
    link.close()


def test_pressures_are_validated_before_sending(em: Emulator) -> None:
    with RobotDriver(LinkConfig(port=em.path, p_max_mbar=4000), install_signal_handlers=False) as driver:
        driver.arm()
        sent = driver.counters()["frames_sent"]
        for bad in (
            [4001, 0, 0, 0, 0],
            [-1, 0, 0, 0, 0],
            [2500.5, 0, 0, 0, 0],
            [True, 0, 0, 0, 0],
            [float("nan"), 0, 0, 0, 0],
            [0, 0, 0, 0],
        ):
            with pytest.raises(UsageError):
                driver.set_pressures(bad)
        assert driver.counters()["frames_sent"] == sent, "nothing was sent"
        reply = driver.set_pressures(np.array([4000, 0, 10, 0, 0]))
        assert reply.state is State.ARMED


_GIL_HOLD = {"n": 26}


def hold_the_gil(seconds: float) -> float:
    """Keep the GIL for at least ``seconds`` in one C call (``re`` never releases it); the time it was held.

    A backtracking regex grows about 1.9x per character; it is grown until one call lasted long
    enough, measured, so this holds on a fast machine, a slow one, and one whose load changes.
    """
    import re

    pattern = re.compile(r"(a|aa)*c")
    while True:
        start = time.monotonic()
        pattern.fullmatch("a" * _GIL_HOLD["n"])
        held = time.monotonic() - start
        if held >= seconds:
            return held
        _GIL_HOLD["n"] += 1 if held > seconds / 4 else 2


@pytest.fixture
def emulator_process():
    """An emulator in its own process (watchdog 1 s, wall clock): a stalled test process cannot stall it."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "aiml_robot.emulator", "--physics", "first-order", "--wd-ms", "1000"],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None
    yield proc.stdout.readline().strip()
    proc.terminate()
    proc.wait(10)


@pytest.mark.parametrize("keeper", ["process", "thread"])
def test_the_watchdog_stays_fed_only_by_a_link_process_while_this_one_holds_the_gil(keeper, emulator_process) -> None:
    driver = RobotDriver(LinkConfig(port=emulator_process), install_signal_handlers=False, keeper=keeper)
    driver.open()
    try:
        driver.arm()
        driver.set_pressures([1000, 2000, 1000, 2000, 500])
        before = driver.counters()["heartbeats"]
        hold_the_gil(1.5)  # > wd_ms (1 s) in one C call: no thread of this process runs meanwhile
        reply = driver.read()
        tripped = reply.state is State.FAULT_WD or bool(reply.flag_set & Flag.WATCHDOG_RECOVERED)
        if keeper == "process":
            assert reply.state is State.ARMED and not tripped, reply
            assert driver.counters()["heartbeats"] - before >= 10, "the child kept sending H meanwhile"
        else:
            assert tripped, "a heartbeat thread is silenced by a GIL-holding call: why 'process' is the default"
    finally:
        driver.close()


def test_the_link_process_vents_when_its_parent_is_killed(emulator_process) -> None:
    host = textwrap.dedent(
        """
        import sys, time
        from aiml_robot.driver import LinkConfig, RobotDriver
        driver = RobotDriver(LinkConfig(port=sys.argv[1]))
        driver.open()
        driver.arm()
        driver.set_pressures([2000, 0, 2000, 0, 0])
        print(driver.keeper.pid, flush=True)
        time.sleep(60)
        """
    )
    proc = subprocess.Popen([sys.executable, "-c", host, emulator_process], stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    child = int(proc.stdout.readline())
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(5)
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline:  # the child vents and exits once its request pipe closes
        try:
            os.kill(child, 0)
        except ProcessLookupError:
            break
        time.sleep(0.05)
    else:
        pytest.fail("the link process outlived its parent")
    with RobotDriver(LinkConfig(port=emulator_process), install_signal_handlers=False) as driver:
        reply = driver.read()
    assert reply.state is State.SAFE and reply.pressures == (0, 0, 0, 0, 0), "vented by the orphaned child"
    assert not reply.flag_set & Flag.WATCHDOG_RECOVERED, "by the child's vent, before the watchdog had to"


def test_estop_latch_is_seen_by_the_driver(em: Emulator) -> None:
    with RobotDriver(LinkConfig(port=em.path), install_signal_handlers=False) as driver:
        driver.arm()
        driver.set_pressures([2000, 0, 0, 0, 0])
        em.press_estop()
        assert driver.read().state is State.ESTOP
        with pytest.raises(EStopError) as info:
            driver.set_pressures([2000, 0, 0, 0, 0])
        assert info.value.exit_code == 5
        with pytest.raises(EStopError):
            driver.arm()
        assert driver.vent().state is State.ESTOP, "latched: a vent does not leave it"
    assert em.firmware.state is State.ESTOP


def test_vent_when_the_with_block_fails(em: Emulator) -> None:
    with pytest.raises(RuntimeError), RobotDriver(LinkConfig(port=em.path), install_signal_handlers=False) as d:
        d.arm()
        d.set_pressures([3000, 0, 0, 0, 0])
        raise RuntimeError("experiment crashed")
    assert em.firmware.state is State.SAFE and em.firmware.setpoints_mbar == (0.0,) * 5


def test_sigterm_and_sigint_vent_chain_and_restore(em: Emulator) -> None:
    calls: list[int] = []
    original = signal.signal(signal.SIGTERM, lambda signum, frame: calls.append(signum))
    original_int = signal.signal(signal.SIGINT, signal.default_int_handler)  # Python's, whatever ran before
    driver = RobotDriver(LinkConfig(port=em.path))
    try:
        driver.open()
        assert driver.signal_handlers_installed
        driver.arm()
        driver.set_pressures([3000, 0, 0, 0, 0])
        signal.raise_signal(signal.SIGTERM)
        assert em.firmware.state is State.SAFE, "vented by the handler"
        assert calls == [signal.SIGTERM], "then the previous handler ran"
        driver.arm()
        driver.set_pressures([3000, 0, 0, 0, 0])
        with pytest.raises(KeyboardInterrupt):
            signal.raise_signal(signal.SIGINT)  # previous: Python's default_int_handler
        assert em.firmware.state is State.SAFE
        driver.close()
        assert signal.getsignal(signal.SIGTERM) is not driver._on_signal
        signal.raise_signal(signal.SIGTERM)
        assert calls == [signal.SIGTERM, signal.SIGTERM], "the previous handler is back"
    finally:
        driver.close()  # a driver left open would reconnect to whichever pty gets this number next
        signal.signal(signal.SIGTERM, original)
        signal.signal(signal.SIGINT, original_int)


def test_sigterm_with_the_default_handler_exits_143(em: Emulator) -> None:
    original = signal.signal(signal.SIGTERM, signal.SIG_DFL)
    try:
        with RobotDriver(LinkConfig(port=em.path)) as driver:
            driver.arm()
            with pytest.raises(SystemExit) as info:
                signal.raise_signal(signal.SIGTERM)
            assert info.value.code == 128 + signal.SIGTERM
            assert em.firmware.state is State.SAFE
    finally:
        signal.signal(signal.SIGTERM, original)


def test_no_signal_handlers_outside_the_main_thread(em: Emulator) -> None:
    before = signal.getsignal(signal.SIGTERM)
    result: dict[str, bool] = {}

    def worker() -> None:
        driver = RobotDriver(LinkConfig(port=em.path))
        driver.open()
        result["installed"] = driver.signal_handlers_installed
        driver.close()

    thread = threading.Thread(target=worker)
    thread.start()
    thread.join(10)
    assert result == {"installed": False} and signal.getsignal(signal.SIGTERM) is before


HOST = textwrap.dedent(
    """
    import sys, time
    from aiml_robot.driver import LinkConfig, RobotDriver
    driver = RobotDriver(LinkConfig(port=sys.argv[1]), keeper="thread")  # all of the host dies at once
    driver.open()
    driver.arm()
    driver.set_pressures([2000, 0, 2000, 0, 0])
    print("ready", flush=True)
    time.sleep(60)
    """
)


def test_sigkill_of_the_whole_host_vents_through_the_watchdog() -> None:
    em = emulator(wd_ms=200)
    proc = subprocess.Popen([sys.executable, "-c", HOST, em.path], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
        time.sleep(0.4)  # > wd_ms: the host's heartbeats keep it armed meanwhile
        assert em.firmware.state is State.ARMED and em.firmware.setpoints_mbar[0] == 2000.0
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(5)
        killed = time.monotonic()
        while em.firmware.state is not State.FAULT_WD and time.monotonic() - killed < 30.0:
            time.sleep(0.01)
        waited = time.monotonic() - killed
        print(f"\nwatchdog vented {waited * 1000:.0f} ms after SIGKILL of the host (wd_ms = 200)")
        assert em.firmware.state is State.FAULT_WD, "the watchdog vents a silent host"
        assert em.firmware.valve_command_mbar == (0.0,) * 5
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
        em.stop()
