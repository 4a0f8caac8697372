"""The emulator's firmware model, and the real driver against the emulator over pty and TCP."""

import asyncio
import contextlib
import math
import os
import subprocess
import sys
import threading

import pytest
import serial

from controller.core.wheels import mps_to_command
from controller.io.protocol import DriveFrame, StatusFrame, StopFrame, StreamDecoder, encode
from controller.io.serial_link import SerialRobotLink
from controller.ports.link import RobotLink
from controller.sim.robot_emulator import PHYSICS_DT_S, WATCHDOG_S, FirmwareModel, RobotEmulator
from tests.waiting import DEADLINE_S, LOOP_PERIOD_S, Signal, paced

# Waits re-check their condition whenever something may have changed (tests/waiting.py):
# on every pass of the emulator's thread (it reads its clock on each one: the clock the
# test injects notifies), every status frame the driver receives, and every attempt of the
# driver to open its port (the one thing a lost or missing port changes). How fast things
# happen is asserted on the emulator's own clock, never on the wait.


@pytest.fixture
def changed():
    return Signal()


def link_to(url, changed, **options):
    """The real driver on ``url``, telling ``changed`` of its status frames and attempts
    to open the port."""
    return SerialRobotLink(
        url, on_status=changed.notify, opener=changed.wrap(serial.serial_for_url), **options
    )


def drive_for(link, seconds, left=0.3, right=0.3):
    for _ in paced(seconds):  # the live loop's 90 Hz of commands
        link.send(left, right)


@contextlib.contextmanager
def sending(link, left=0.3, right=0.3):
    """Keep sending at the loop's cadence from a thread, as the live loop would, while
    the body waits for something."""
    stop = threading.Event()

    def feed():
        while not stop.is_set():
            link.send(left, right)
            stop.wait(LOOP_PERIOD_S)  # the sender's cadence; ends at once on stop

    thread = threading.Thread(target=feed, name="test-sender", daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join(DEADLINE_S)


# --- FirmwareModel (no I/O) ----------------------------------------------------------------


def test_firmware_model_obeys_and_watchdog():
    fw = FirmwareModel(now_s=0.0)
    fw.receive(encode(DriveFrame(1, 50, -60)), 0.01)
    assert (fw.left, fw.right) == (50, -60)
    fw.poll(0.25)
    assert (fw.left, fw.right) == (50, -60)
    fw.poll(0.2601)
    assert (fw.left, fw.right) == (0, 0)
    assert fw.watchdog_tripped


def test_firmware_model_stop_and_bad_crc():
    fw = FirmwareModel()
    fw.receive(encode(DriveFrame(1, 50, 50)), 0.0)
    bad = bytearray(encode(DriveFrame(2, 127, 127)))
    bad[3] ^= 0x10
    fw.receive(bytes(bad), 0.001)
    assert (fw.left, fw.right) == (50, 50)
    assert fw.bad_frames == 1
    fw.receive(encode(StopFrame(3)), 0.002)
    assert (fw.left, fw.right) == (0, 0)
    status = StreamDecoder().feed(fw.poll(0.1))
    assert isinstance(status[0], StatusFrame)
    assert status[0].seq == 3
    assert status[0].crc_errors == 1
    assert status[0].rx_frames == 2


class ManualClock:
    """A clock the test moves: the emulator thread sees time pass only when told."""

    def __init__(self) -> None:
        self.t_s = 100.0

    def __call__(self) -> float:
        return self.t_s


def test_starved_emulator_never_drives_past_the_watchdog(changed):
    """The emulator's thread wakes 0.6 s late (its clock jumped): its physics catches up
    step by step and the motors stop 250 ms after the last valid frame, not 600 ms."""
    clock = ManualClock()
    with RobotEmulator(clock=changed.clock(clock)) as emu:
        port = serial.serial_for_url(emu.url, baudrate=9600, timeout=0.1)
        try:
            port.write(encode(DriveFrame(1, 80, 80)))
            changed.wait(lambda: emu.bytes_received >= 7, what="the frame's bytes read")
            clock.t_s += 0.01  # the frame's 7 bytes have arrived on the emulated line
            changed.wait(lambda: emu.commands == (80, 80), what="the frame obeyed")
            received_s = emu.firmware.last_valid_s
            x_before = emu.state.x_m
            clock.t_s += 0.6  # starved: the next wake-up sees 0.6 s at once
            changed.wait(
                lambda: emu.physics_s >= clock.t_s - PHYSICS_DT_S, what="the physics caught up"
            )
            assert emu.commands == (0, 0)
            assert emu.firmware.watchdog_tripped
            assert emu.overdrive_steps == 0
            assert WATCHDOG_S < emu.drive_age_max_s <= WATCHDOG_S + PHYSICS_DT_S + 1e-9
            stopped_s = emu.motors_stopped_s
            assert stopped_s is not None
            assert WATCHDOG_S <= stopped_s - received_s <= WATCHDOG_S + PHYSICS_DT_S + 1e-9
            assert emu.state.x_m != x_before
        finally:
            port.close()


# --- driver <-> emulator ----------------------------------------------------------------------


@pytest.fixture(params=["pty", "tcp"])
def emulator(request, changed):
    kwargs = {"listen_port": 0} if request.param == "tcp" else {}
    with RobotEmulator(clock=changed.clock(), **kwargs) as emu:
        yield emu


def test_driver_is_a_robot_link():
    assert isinstance(SerialRobotLink("loop://"), RobotLink)


def test_drive_stop_and_watchdog(emulator, changed):
    with link_to(emulator.url, changed) as link:
        changed.wait(lambda: link.connected, what="the link connected")
        drive_for(link, 0.3, 0.3, -0.2)
        assert emulator.commands == (mps_to_command(0.3), mps_to_command(-0.2))
        link.stop()
        changed.wait(lambda: emulator.commands == (0, 0), what="the stop obeyed")
        assert not emulator.firmware.watchdog_tripped  # stopped by the STOP frame
        drive_for(link, 0.2)
        changed.wait(lambda: emulator.commands == (0, 0), what="the watchdog stop")
        # the watchdog, on the emulator's clock: 250 ms after the last valid frame
        stopped_s = emulator.motors_stopped_s
        assert stopped_s is not None
        assert WATCHDOG_S <= stopped_s - emulator.firmware.last_valid_s <= WATCHDOG_S + PHYSICS_DT_S
        assert emulator.overdrive_steps == 0
        changed.wait(lambda: link.health().watchdog_tripped, what="a status with the flag")
        h = link.health()
        assert h.last_status_age_s is not None
        assert h.crc_errors == 0
    assert emulator.state.x_m > 0.0 or emulator.state.yaw_rad != 0.0


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_stops(emulator, changed, bad):
    with link_to(emulator.url, changed) as link:
        drive_for(link, 0.2)
        assert emulator.commands != (0, 0)
        link.send(bad, 0.3)
        changed.wait(lambda: emulator.commands == (0, 0), what="the stop frame obeyed")
        assert not emulator.firmware.watchdog_tripped  # a STOP frame, not the watchdog


def test_close_sends_stop(emulator, changed):
    link = link_to(emulator.url, changed).start()
    drive_for(link, 0.2)
    assert emulator.commands != (0, 0)
    link.close()
    changed.wait(lambda: emulator.commands == (0, 0), what="the stop frame obeyed")
    assert not emulator.firmware.watchdog_tripped  # a STOP frame, well before the watchdog


def test_stale_command_is_not_replayed_after_reconnect(changed):
    decoded = []
    with (
        RobotEmulator(
            listen_port=0,
            clock=changed.clock(),
            on_decode=lambda frame, t: decoded.append(frame),
        ) as emu,
        link_to(emu.url, changed) as link,
    ):
        drive_for(link, 0.2)
        emu.set_available(False)
        changed.wait(
            lambda: emu.transport_closed_s is not None and not link.health().connected,
            what="the port closed on both sides",
        )
        n_before = len(decoded)
        link.send(0.3, 0.3)  # while the port is gone
        # the watchdog stopped the motors
        changed.wait(lambda: emu.commands == (0, 0), what="the watchdog stop")
        emu.set_available(True)
        changed.wait(lambda: link.health().reconnects == 1, what="the reconnect")
        # two fresh status frames reach the host: the line has worked both ways since
        for _ in range(2):
            seen = link.last_status
            changed.wait(lambda seen=seen: link.last_status is not seen, what="a fresh status")
        after = decoded[n_before:]
        assert after and all(isinstance(f, StopFrame) for f in after), after  # never the drive
        assert emu.commands == (0, 0)


def test_garbage_and_torn_frames_on_the_wire(emulator, changed):
    """Raw bytes straight into the emulator: garbage, a torn frame, then good frames."""
    port = serial.serial_for_url(emulator.url, baudrate=9600, timeout=0.1)
    try:
        port.write(b"\x13\x37garbage\xff\xfe" + encode(DriveFrame(1, 90, 90))[:4])
        port.write(encode(DriveFrame(2, 40, -40)))
        changed.wait(lambda: emulator.commands == (40, -40), what="the good frame obeyed")
        port.write(bytes(range(1, 60)) + b"\x00" + encode(DriveFrame(3, -70, 70)))
        changed.wait(lambda: emulator.commands == (-70, 70), what="the next good frame obeyed")
        assert emulator.firmware.bad_frames >= 2
    finally:
        port.close()


@pytest.mark.slow
@pytest.mark.parametrize("transport", ["pty", "tcp"])
def test_port_lost_and_back(tmp_path, transport, changed):
    """Port closes mid-session: robot stops by its watchdog, host reconnects (the soak
    holds it to 2 s: docs/reliability.md)."""
    kwargs = {"listen_port": 0} if transport == "tcp" else {"link_path": str(tmp_path / "robot")}
    with RobotEmulator(clock=changed.clock(), **kwargs) as emu, link_to(emu.url, changed) as link:
        drive_for(link, 0.3)
        assert emu.commands != (0, 0)
        emu.set_available(False)
        # the host keeps calling send() as the loop would; nothing may raise
        with sending(link):
            changed.wait(
                lambda: emu.commands == (0, 0) and not link.health().connected,
                what=f"the robot stopped and the port seen lost ({link.health()})",
            )
        assert emu.firmware.watchdog_tripped
        assert emu.motors_stopped_s - emu.transport_closed_s <= WATCHDOG_S + PHYSICS_DT_S
        assert emu.overdrive_steps == 0
        emu.set_available(True)
        with sending(link):
            changed.wait(
                lambda: link.health().connected and emu.commands != (0, 0),
                what="the port back and the robot driven",
            )
        assert link.health().reconnects == 1
        drive_for(link, 0.3)
        assert emu.commands == (mps_to_command(0.3), mps_to_command(0.3))


def test_missing_port_never_raises(changed):
    # Each attempt to open follows the detail of the one before it.
    link = link_to("/dev/does-not-exist-ahg", changed, reconnect_max_s=0.05).start()
    try:
        link.send(0.2, 0.2)
        changed.wait(lambda: "cannot open" in link.health().detail, what="the open failure")
        assert not link.health().connected
    finally:
        link.close()


async def test_async_context_and_statuses(emulator):
    async with SerialRobotLink(emulator.url) as link:
        assert await link.wait_connected(DEADLINE_S)
        link.send(0.2, 0.2)

        async def first_status():
            async for status in link.statuses():
                return status
            return None

        status = await asyncio.wait_for(first_status(), DEADLINE_S)
        assert isinstance(status, StatusFrame)


@pytest.mark.slow
def test_cli_prints_pty_path_first(tmp_path, changed):
    env = dict(os.environ, PYTHONPATH=os.getcwd())
    proc = subprocess.Popen(
        [sys.executable, "-m", "controller", "robot-emulator", "--seconds", "5"],
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        url = proc.stdout.readline().strip()
        assert url.startswith("/dev/pts/")
        with link_to(url, changed) as link:
            changed.wait(lambda: link.last_status is not None, what="a status frame")
    finally:
        proc.terminate()
        proc.wait(60)  # liveness only: a loaded machine takes seconds to tear down
