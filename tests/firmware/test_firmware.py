"""The real firmware on an emulated ATmega328P, driven by the real host driver.

Pins of the ELEGOO V4 (TB6612): STBY 3, PWMA 5 (right), PWMB 6 (left),
AIN1 7 (right direction, 1 = forward), BIN1 8 (left direction).

Timing is asserted on the AVR's own clock (the harness stamps every pin change
and every frame the host's bytes put into the UART; tests/firmware/conftest.py),
so a loaded host cannot make these fail: host-side timeouts are liveness bounds.
"""

import time

import pytest
import serial

from controller.core.wheels import command_to_duty
from controller.io.protocol import (
    DriveFrame,
    StatusFrame,
    StreamDecoder,
    cobs_encode,
    crc8,
    encode,
)
from controller.io.serial_link import SerialRobotLink
from tests.waiting import DEADLINE_S, Signal, paced

pytestmark = pytest.mark.firmware


def duty(cmd):
    return command_to_duty(cmd)[0]


def expect(left, right):
    def check(p):
        return (
            p.get("pwm6") == duty(left)
            and p.get("pwm5") == duty(right)
            and p.get("d8") == (1 if left >= 0 else 0)
            and p.get("d7") == (1 if right >= 0 else 0)
            and p.get("d3") == (1 if (left or right) else 0)
        )

    return check


def stopped(p):
    return p.get("pwm5") == 0 and p.get("pwm6") == 0 and p.get("d3") == 0


WATCHDOG_S = 0.25
"""The firmware's link watchdog: motors stop 250 ms after the last valid frame."""
FRAME_DELIVERY_S = 0.02
"""From the harness putting a frame's last byte into the UART to the firmware acting
on it, on the AVR clock: that byte's time on the wire at 9600 baud (1.04 ms; the
harness feeds the UART at the wire's rate, so no backlog sits in its FIFO however
late the host's frames came), the firmware's 1 ms loop, the harness's 20 µs pin
poll; 20 ms leaves a wide margin."""


def never_stopped_while_fed(simavr, t0_s, t1_s):
    """Pin states between ``t0_s`` and ``t1_s`` (AVR clock) where the motors were
    stopped although a frame had reached the AVR less than 250 ms before."""
    return [
        (t, p)
        for t, p in simavr.states_between(t0_s, t1_s)
        if stopped(p) and t - simavr.last_rx_before(t) < WATCHDOG_S - FRAME_DELIVERY_S
    ]


def keep_sending(link, left, right, seconds):
    for _ in paced(seconds):  # the live loop's 90 Hz of commands
        link.send_commands(left, right)


def test_motors_off_at_power_up(simavr):
    hit = simavr.wait_pins(stopped, since=0.0)
    assert hit, simavr.latest()
    assert simavr.wait_clock(hit[0] + 0.3)
    assert all(stopped(p) for _, p in simavr.states_between(hit[0], hit[0] + 0.3))


@pytest.mark.parametrize(
    ("left", "right"),
    [(100, 100), (-80, -80), (60, -60), (-127, 30), (127, 127)],
    ids=["forward", "reverse", "spin-right", "arc-reverse-left", "full"],
)
def test_pwm_and_direction(simavr, left, right):
    with SerialRobotLink(simavr.url) as link:
        keep_sending(link, left, right, 0.15)
        hit = simavr.wait_pins(expect(left, right), since=0.0)
        assert hit, simavr.latest()
        keep_sending(link, left, right, 0.1)
        last = simavr.settle(0.0)
        # While frames kept coming the motors kept the command (a host that stalls
        # 250 ms lets the watchdog stop them: that is allowed, and checked to be so).
        assert not never_stopped_while_fed(simavr, hit[0], last)
        link.stop()
        halted = simavr.wait_pins(stopped, since=last)
        assert halted, simavr.latest()
        assert halted[0] - simavr.last_rx_before(halted[0]) < FRAME_DELIVERY_S


def test_stop_within_250_ms_of_silence(simavr):
    statuses = Signal()
    with SerialRobotLink(simavr.url, on_status=statuses.notify) as link:
        keep_sending(link, 90, 90, 0.3)
        running = simavr.wait_pins(expect(90, 90), since=0.0)
        assert running, simavr.latest()
        last = simavr.settle(0.3)  # the host sends nothing more
        hit = simavr.wait_pins(stopped, since=last)
        assert hit
        assert not never_stopped_while_fed(simavr, running[0], last)
        silence_s = hit[0] - last
        assert WATCHDOG_S <= silence_s < WATCHDOG_S + FRAME_DELIVERY_S, silence_s
        # The next status frame (every 100 ms) carries the flag.
        statuses.wait(lambda: link.health().watchdog_tripped, what="a status with the flag")


def _statuses(port, want, timeout_s=DEADLINE_S):
    """Status frames read from ``port`` until one satisfies ``want`` (or the deadline)."""
    decoder = StreamDecoder()
    seen = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        seen += [f for f in decoder.feed(port.read(64)) if isinstance(f, StatusFrame)]
        if seen and want(seen[-1]):
            break
    return seen


def test_bad_crc_rejected(simavr):
    with SerialRobotLink(simavr.url) as link:
        keep_sending(link, 50, 50, 0.2)
        assert simavr.wait_pins(expect(50, 50), since=0.0)
    quiet = simavr.settle(0.3)  # the link's last frames are in
    port = serial.serial_for_url(simavr.url, baudrate=9600, timeout=0.05)
    try:
        payload = bytes((0x44, 9, 127, 127))
        bad = cobs_encode(payload + bytes((crc8(payload) ^ 0x5A,))) + b"\x00"
        port.write(encode(DriveFrame(8, 50, 50)))
        for _ in paced(period_s=0.012, count=10):  # the bad frames, as a noisy link sends
            port.write(bad)
        good = simavr.wait_pins(expect(50, 50), since=quiet)
        assert good, simavr.latest()
        valid_rx = simavr.last_rx_before(good[0])
        # The bad frames are not valid frames: the watchdog stops the motors 250 ms
        # after the good one, however many bad ones came after it.
        hit = simavr.wait_pins(stopped, since=good[0])
        assert hit
        assert WATCHDOG_S <= hit[0] - valid_rx < WATCHDOG_S + FRAME_DELIVERY_S
        assert not any(expect(127, 127)(p) for _, p in list(simavr.pins))
        port.reset_input_buffer()
        statuses = _statuses(port, lambda f: f.crc_errors >= 10)
    finally:
        port.close()
    assert statuses
    assert statuses[-1].crc_errors >= 10
    assert statuses[-1].seq == 8


def test_garbage_and_torn_frame_then_good_frame(simavr):
    port = serial.serial_for_url(simavr.url, baudrate=9600, timeout=0.05)
    try:
        sent = simavr.clock  # AVR time: the bytes below go in after it
        port.write(b"\x01\x02\x03 junk \xff" * 3 + encode(DriveFrame(1, 90, 90))[:3])
        port.write(encode(DriveFrame(2, -45, 45)))
        # Any pin state since the write counts: the watchdog stops the motors again
        # 250 ms (AVR time) later, possibly before this thread looks.
        assert simavr.wait_pins(expect(-45, 45), since=sent), simavr.latest()
    finally:
        port.close()


@pytest.mark.slow
def test_port_reopened_driver_recovers(simavr):
    """Host closes and reopens the port (e.g. rfcomm drop): the robot stops, then obeys again."""
    with SerialRobotLink(simavr.url) as link:
        keep_sending(link, 70, 70, 0.2)
        running = simavr.wait_pins(expect(70, 70), since=0.0)
        assert running
    # Closed: the link's stop frame, or at the latest the watchdog, stops the robot.
    hit = simavr.wait_pins(stopped, since=running[0])
    assert hit
    assert hit[0] - simavr.last_rx_before(hit[0]) < WATCHDOG_S + FRAME_DELIVERY_S
    reopened = simavr.settle(0.3)
    assert all(stopped(p) for _, p in simavr.states_between(hit[0], reopened))
    with SerialRobotLink(simavr.url) as link:
        keep_sending(link, -70, 70, 0.2)
        assert simavr.wait_pins(expect(-70, 70), since=reopened)
