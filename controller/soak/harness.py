"""The soak: the whole live path for N minutes, with faults injected at random times.

What runs (one process each where a real lab has one):

- **mosquitto** on a free loopback port (:class:`~controller.soak.broker.Broker`);
- **the controller**: ``ahg run --config lab.toml --record DIR`` as a child
  process, at 90 Hz, with its robot on a serial port (a pty), recording on and
  its operator console served on a free loopback port (no browser attached yet);
- **the robot**: :class:`~controller.sim.robot_emulator.RobotEmulator` in this
  process, behind that pty, paced at 9600 baud, with the firmware's 250 ms
  watchdog; every frame it decodes is logged (what the robot *received*);
- **tracking**: ``ahg track-sim``'s simulated participant in this process,
  publishing poses through the broker at 90 Hz; the tracked robot pose is
  the emulator's physics, so the participant, the leash and the car close
  the loop through the real controller.

Faults, each at a random time, one at a time, each with its pass rule:

==========  ==================================================================
broker      SIGKILL mosquitto, restart it 2-4 s later on the same port: the
            controller publishes ``online`` again within 10 s of the restart
            and tracking is back (its overruns meanwhile are reported).
serial      close the robot's pty for 1-2 s, then reopen it at the same path:
            the motors stop within 255 ms of the close on the emulator's clock
            (250 ms watchdog + one 5 ms physics step) and the robot decodes a
            frame again within 2 s of the reopen.
tracking    stop publishing poses for 2-4 s: no non-zero drive frame reaches
            the robot from 150 ms after the stop until poses return, and the
            controller's ``state`` shows tracking ok within 1 s of them.
malformed   a burst of 200 bad payloads (tracking and commands: garbage,
            non-UTF-8, NaN, oversize, wrong types, retained commands): all
            refused (``state.mqtt.rejected`` grows by exactly 200), the session
            still runs (overruns meanwhile are reported).
estop       engage the e-stop over MQTT for 1-3 s: no non-zero drive frame
            reaches the robot from 30 ms after the ack until the release.
sigkill     SIGKILL the controller: ``status`` turns ``offline`` (the Last
            Will) within 2 s, the session's recording reads back with its
            last tick within 1 s of the kill, the motors stop within 255 ms of
            the last frame the robot received (emulator clock);
            the controller is then restarted and a session starts again.
browsers    two headless Chromiums (Playwright, Debian's chromium; 480x320 windows) open the
            controller's console, wait until it shows, stay 2-5 s and close;
            twice: both show the console each time and the session still runs.
==========  ==================================================================

The timing goals (no overrun after a process's first second, jitter p99
<= 1 ms, RSS growth <= 20 MB) are reported separately from the rules
(``summary.rules_held``, ``summary.timing_goals``): they are figures of the
machine the soak ran on. Global checks: the emulator's motors never run
in its physics more than 255 ms after the last valid frame it received
(:attr:`~controller.sim.robot_emulator.RobotEmulator.overdrive_steps`, decided
inside its own physics step, so a starved soak process cannot break or fake
it); the robot never receives a non-zero drive command while
tracking is known stale (tracking and broker faults) or the e-stop latched;
every recording reads back; per controller process: loop jitter p99
(whole run, from its ``state``), overruns after its first second, RSS at
start (10 s after launch) and at the end.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from controller.core.frames import Pose2
from controller.core.params import Params
from controller.io.bus import BusMessage
from controller.io.payloads import Topics
from controller.ports.link import LinkHealth
from controller.runtime.loop import run_fixed_rate
from controller.sim.robot_emulator import PHYSICS_DT_S, WATCHDOG_S, RobotEmulator
from controller.sim.robot_physics import RobotState
from controller.sim.session import SessionConfig, SimWorld
from controller.sim.track_sim import TrackSim
from controller.soak.broker import Broker, free_port

__all__ = ["FAULT_KINDS", "SoakConfig", "run_soak"]

BROWSER_VIEWPORT = "480x320"
"""Window size of the browsers fault's Chromiums (see :meth:`Soak.fault_browsers`)."""
BROWSER_READY_S = 2 * 120.0 + 30.0
"""How long the browsers fault waits for ``ready``: the child's own bound per window
(``controller/benches/browsers.py``: 120 s each, two windows) and its start-up."""

FAULT_KINDS = ("broker", "serial", "tracking", "malformed", "estop", "sigkill", "browsers")
ROOM = "soak"
STALE_GRACE_S = 0.15
"""Tracking timeout (0.1 s) + a tick + a frame on the wire, with margin."""
ESTOP_GRACE_S = 0.03
"""A drive frame already on the wire when the e-stop was applied (7.3 ms), with margin."""
STARTUP_TIMEOUT_S = 180.0
"""How long a controller may take to start a session (liveness, not a timing goal)."""
RSS_SETTLE_S = 30.0
"""A process's RSS growth is counted from its first sample this long after its session
started: start-up (imports, the first session's caches) takes 10-30 s to reach its
plateau on a loaded machine, and is not growth (docs/reliability.md)."""
RSS_SERIES_EVERY_S = 30.0
"""The report's ``rss_mb_at``: one RSS sample of each controller process per 30 s."""
WATCHDOG_LIMIT_S = WATCHDOG_S + PHYSICS_DT_S
"""The firmware's 250 ms watchdog plus one 5 ms physics step of the emulator (its clock)."""


def drive_violations(
    frames: list[tuple[float, int, int]], start: float, end: float, cause: float
) -> int:
    """Non-zero drive frames the emulator decoded between ``start`` and ``end``
    (this process's clock), not counting those still on their way from before
    the stop.

    The grace before ``start`` covers a frame on the wire, but on a loaded
    machine the emulator's reader can decode a frame the controller sent
    before ``cause`` (the fault) well after the grace. The link delivers
    frames in order, and the controller's stop is a zero frame, so the window
    starts no earlier than the first zero frame decoded after ``cause``; when
    no zero frame came before ``end`` the robot was never stopped, and every
    non-zero frame after ``start`` counts."""
    first_zero = next((t for t, left, right in frames if t >= cause and not (left or right)), None)
    if first_zero is not None and first_zero <= end:
        start = max(start, first_zero)
    return sum(1 for t, left, right in frames if start <= t <= end and (left or right))


def settled_rss(
    samples: list[tuple[float, int]], started_s: float, session_s: float | None
) -> list[tuple[float, int]]:
    """The samples growth is counted over: from :data:`RSS_SETTLE_S` after the session
    started (never before 10 s after the spawn). A process that never started a session,
    or died before settling, is counted from 10 s after its spawn."""
    since = started_s + 10.0
    if session_s is not None:
        since = max(since, session_s + RSS_SETTLE_S)
    settled = [(t, kb) for t, kb in samples if t >= since]
    return settled or [(t, kb) for t, kb in samples if t >= started_s + 10.0]


def rss_series(
    samples: list[tuple[float, int]], t0_s: float, every_s: float = RSS_SERIES_EVERY_S
) -> list[list[float]]:
    """``[[at_s, MB], ...]`` from ``(monotonic s, VmRSS kB)`` samples: the first of each
    ``every_s`` and the last, ``at_s`` from ``t0_s`` (the faults' clock), so a report
    places a growth against the faults around it."""
    series: list[list[float]] = []
    last_bin = None
    for t, kb in samples:
        at_s = t - t0_s
        b = int(at_s // every_s)
        if b != last_bin:
            last_bin = b
            series.append([round(at_s, 1), round(kb / 1024, 1)])
    if samples and len(samples) > 1:
        t, kb = samples[-1]
        last = [round(t - t0_s, 1), round(kb / 1024, 1)]
        if series[-1] != last:
            series.append(last)
    return series


@dataclass(frozen=True, slots=True)
class SoakConfig:
    """``minutes`` of soak; each fault kind ``faults_each`` times; ``seed`` picks the times."""

    minutes: float = 1.0
    faults_each: int = 1
    kinds: tuple[str, ...] = FAULT_KINDS
    seed: int = 1
    workdir: Path | None = None
    keep: bool = False


@dataclass
class _Instance:
    """One controller process."""

    number: int
    proc: subprocess.Popen[bytes]
    started_s: float
    started_unix_s: float
    """When it was spawned, on the clock of the ``t`` its states carry."""
    ended_s: float | None = None
    killed: bool = False
    rss_kb: list[tuple[float, int]] = field(default_factory=list)
    session_s: float | None = None
    """When its first state with a running session arrived (monotonic)."""
    last_state: dict[str, Any] | None = None
    first_loop_after_1s: dict[str, Any] | None = None


class _EmulatorBody:
    """The simulated world's robot is the emulator's physics (a
    :class:`~controller.sim.body.RobotBody`).

    The controller under soak drives the emulator over its serial port, so the
    simulator's own ``send``/``stop`` do nothing and ``close`` leaves the
    emulator to the soak, which closes it."""

    def __init__(self, emulator: RobotEmulator, state: RobotState, rng: random.Random) -> None:
        self.emulator = emulator
        self.rng = rng
        emulator.set_state(state)

    def advance(self, dt_s: float) -> RobotState:
        return self.emulator.state

    @property
    def state(self) -> RobotState:
        return self.emulator.state

    @state.setter
    def state(self, value: RobotState) -> None:
        self.emulator.set_state(value)

    def tracked_pose(self) -> Pose2:
        return self.emulator.tracked_pose(self.rng)

    def send(self, left_mps: float, right_mps: float) -> None:
        """Commands reach the emulator through the serial port, not from here."""

    def stop(self) -> None:
        """As :meth:`send`."""

    def health(self) -> LinkHealth:
        return LinkHealth(connected=True, detail="emulator (driven over its serial port)")

    def close(self) -> None:
        """The soak closes the emulator."""


class _Tracking(TrackSim):
    """``ahg track-sim`` with a pause switch (the tracking fault)."""

    paused = False

    def tick(self, now_s: float) -> None:
        if self.paused:
            self._last_s = now_s
            return
        super().tick(now_s)


class Soak:
    """One soak run. :meth:`run` returns the report (JSON-ready)."""

    def __init__(self, config: SoakConfig) -> None:
        self.config = config
        self.rng = random.Random(config.seed)
        self.root = Path(config.workdir or tempfile.mkdtemp(prefix="ahg-soak-"))
        self.root.mkdir(parents=True, exist_ok=True)
        self.record_dir = self.root / "recordings"
        self.pty_link = str(self.root / "robot.pty")
        self.topics = Topics(ROOM)
        self.t0 = time.monotonic()
        self.results: list[dict[str, Any]] = []
        self.instances: list[_Instance] = []
        self.decoded: list[tuple[float, int, int]] = []  # (t, left, right) as the robot got them
        # (why, from, to, cause): no drive allowed (see _violations for cause)
        self.windows: list[tuple[str, float, float, float]] = []
        self.status: list[tuple[float, str, str]] = []  # (t, status, reason)
        self.acks: dict[str, tuple[float, dict[str, Any]]] = {}
        self.state_t: float | None = None
        self.errors: list[str] = []
        self.console_port: int | None = None

    # --- the pieces ----------------------------------------------------------------------
    def _on_decode(self, frame: Any, t_s: float) -> None:
        left = getattr(frame, "left", 0)
        right = getattr(frame, "right", 0)
        self.decoded.append((t_s, left, right))

    def _write_lab(self) -> Path:
        lab = self.root / "lab.toml"
        lab.write_text(
            'room = "lab-4x4"\ncity = "city"\n'
            f'[mqtt]\nurl = "{self.broker.url}"\nroom = "{ROOM}"\nkeepalive_s = 2\n'
            f'[robot]\nport = "{self.pty_link}"\n'
            "[params]\ntracking_timeout_s = 0.1\n"
        )
        return lab

    def _spawn_controller(self) -> _Instance:
        import controller

        env = dict(os.environ)
        package_root = str(Path(controller.__file__).resolve().parents[1])
        env["PYTHONPATH"] = package_root + os.pathsep + env.get("PYTHONPATH", "")
        log = open(self.root / "controller.log", "ab")  # noqa: SIM115 - the child owns it
        argv = [
            sys.executable,
            "-m",
            "controller",
            "run",
            "--config",
            str(self.lab),
            "--record",
            str(self.record_dir),
            "--log-level",
            "WARNING",
        ]
        # The operator console runs as in the lab, on a free loopback port of its own.
        self.console_port = free_port()
        argv += ["--console-host", "127.0.0.1", "--console-port", str(self.console_port)]
        proc = subprocess.Popen(argv, stdout=log, stderr=log, env=env)
        log.close()
        inst = _Instance(len(self.instances) + 1, proc, time.monotonic(), time.time())
        self.instances.append(inst)
        return inst

    @property
    def current(self) -> _Instance:
        return self.instances[-1]

    def _on_state(self, message: BusMessage) -> None:
        body = json.loads(message.payload)
        now = time.monotonic()
        self.state_t = now
        inst = self.current
        if inst.ended_s is not None or not float(body["t"]) >= inst.started_unix_s:
            # A state stamped before this process was spawned is the killed one's, which a
            # loaded broker can deliver seconds late: it is not this process's session.
            return
        inst.last_state = {
            "t": now,
            "loop": body.get("loop"),
            "mqtt": body.get("mqtt"),
            "tracking_ok": body["tracking"]["ok"],
            "counters": body.get("counters"),
            "running": body["session"]["running"],
            "estop": body.get("estop"),
        }
        if inst.session_s is None and inst.last_state["running"]:
            inst.session_s = now
        if (
            inst.first_loop_after_1s is None
            and now - inst.started_s > 1.0
            and body.get("loop", {}).get("ticks", 0) > 0
        ):
            inst.first_loop_after_1s = dict(body["loop"])

    def _on_status(self, message: BusMessage) -> None:
        if not message.payload:
            return
        body = json.loads(message.payload)
        self.status.append((time.monotonic(), str(body.get("status")), str(body.get("reason"))))

    def _on_ack(self, message: BusMessage) -> None:
        body = json.loads(message.payload)
        if isinstance(body.get("id"), str):
            self.acks[body["id"]] = (time.monotonic(), body)

    async def _wait(self, predicate: Any, timeout_s: float, poll_s: float = 0.01) -> float | None:
        """Seconds until ``predicate()`` held, or ``None`` after ``timeout_s``."""
        start = time.monotonic()
        while True:
            if predicate():
                return time.monotonic() - start
            if time.monotonic() - start > timeout_s:
                return None
            await asyncio.sleep(poll_s)

    def _loop(self) -> dict[str, Any]:
        state = self.current.last_state
        return dict(state["loop"]) if state and state.get("loop") else {}

    def _session_running(self) -> bool:
        state = self.current.last_state
        return bool(
            state
            and state["running"]
            and state["tracking_ok"]
            and time.monotonic() - float(state["t"]) < 0.5
        )

    def _online_since(self, t: float) -> bool:
        return any(s == "online" and ts >= t for ts, s, _ in self.status)

    def _sample_rss(self) -> None:
        inst = self.current
        if inst.ended_s is not None or inst.proc.poll() is not None:
            return
        try:
            text = Path(f"/proc/{inst.proc.pid}/status").read_text()
        except OSError:
            return
        for line in text.splitlines():
            if line.startswith("VmRSS:"):
                inst.rss_kb.append((time.monotonic(), int(line.split()[1])))

    async def _rss_task(self, stop: asyncio.Event) -> None:
        while not stop.is_set():
            self._sample_rss()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(stop.wait(), 2.0)

    async def _start_session(self, timeout_s: float = 30.0) -> float | None:
        self.sim.session_acked = False
        self.sim.running = False
        self.sim._last_request_s = -math.inf
        return await self._wait(self._session_running, timeout_s)

    # --- faults --------------------------------------------------------------------------
    async def fault_broker(self) -> dict[str, Any]:
        before = self._loop()
        t_kill = time.monotonic()
        self.broker.kill()
        down = self.rng.uniform(2.0, 4.0)
        await asyncio.sleep(down)
        t_up = time.monotonic()
        self.broker.start()
        self.windows.append(("broker down", t_kill + STALE_GRACE_S, t_up, t_kill))
        reconnect = await self._wait(lambda: self._online_since(t_up), 15.0)
        resumed = await self._wait(self._session_running, 15.0)
        after = self._loop()
        overruns = after.get("overruns_after_1s", 0) - before.get("overruns_after_1s", 0)
        ticks = after.get("ticks", 0) - before.get("ticks", 0)
        elapsed = time.monotonic() - t_kill
        ok = reconnect is not None and reconnect <= 10.0 and resumed is not None
        return {
            "down_s": round(down, 2),
            "reconnect_s": _r(reconnect),
            "tracking_back_s": _r(resumed),
            "overruns": overruns,
            "tick_rate_hz": round(ticks / elapsed, 1) if elapsed > 0 else None,
            "ok": ok,
        }

    async def fault_serial(self) -> dict[str, Any]:
        t_close = time.monotonic()
        moving = self.emulator.commands != (0, 0)
        closed_before = self.emulator.transport_closed_s
        self.emulator.set_available(False)
        halted = await self._wait(
            lambda: (
                self.emulator.commands == (0, 0)
                and self.emulator.transport_closed_s != closed_before
            ),
            5.0,
        )
        stopped = None
        closed_s = self.emulator.transport_closed_s
        if halted is not None and closed_s is not None:
            stopped_s = self.emulator.motors_stopped_s
            # on the emulator's clock: from the port's close to the motors' stop (0: never moving)
            stopped = max(0.0, (stopped_s if stopped_s is not None else closed_s) - closed_s)
        await asyncio.sleep(max(0.0, self.rng.uniform(1.0, 2.0) - (time.monotonic() - t_close)))
        t_open = time.monotonic()
        n = len(self.decoded)
        self.emulator.set_available(True)
        back = await self._wait(
            lambda: len(self.decoded) > n and self.decoded[-1][0] >= t_open, 5.0, 0.002
        )
        ok = (
            stopped is not None and stopped <= WATCHDOG_LIMIT_S and back is not None and back <= 2.0
        )
        return {
            "moving_at_close": moving,
            "motors_stopped_s": _r(stopped, 3),
            "link_back_s": _r(back, 3),
            "closed_s": round(t_open - t_close, 2),
            "ok": ok,
        }

    async def fault_tracking(self) -> dict[str, Any]:
        pause = self.rng.uniform(2.0, 4.0)
        t_stop = time.monotonic()
        self.sim.paused = True
        await asyncio.sleep(pause)
        t_resume = time.monotonic()
        self.sim.paused = False
        self.windows.append(("tracking stopped", t_stop + STALE_GRACE_S, t_resume, t_stop))
        back = await self._wait(
            lambda: (
                self._session_running()
                and self.current.last_state is not None
                and self.current.last_state["t"] > t_resume + 0.05
            ),
            5.0,
        )
        violations = self._violations(t_stop + STALE_GRACE_S, t_resume, t_stop)
        return {
            "paused_s": round(pause, 2),
            "drive_frames_while_stale": violations,
            "tracking_back_s": _r(back, 3),
            "ok": violations == 0 and back is not None and back <= 1.0,
        }

    async def fault_malformed(self) -> dict[str, Any]:
        before_loop = self._loop()
        state = self.current.last_state or {}
        before = (state.get("mqtt") or {}).get("rejected", 0)
        sent = 0
        bus = self.sim.bus
        t = self.topics
        bad_tracking = [
            b"",
            b"\xff\xfe\x00",
            b"{",
            b"[1,2]",
            b'{"t": NaN}',
            b'{"t": 1, "position": [0, 0, 0], "wxyz": [1, 0, 0, 0]}',
            json.dumps({"t": time.time(), "position": [1e9, 0, 0], "wxyz": [1, 0, 0, 0]}).encode(),
            b"x" * 5000,
            b'{"t": "now", "position": 1, "wxyz": null}',
            b'{"t": 1e999, "position": [0, 0, 0], "wxyz": [0, 0, 0, 0]}',
        ]
        bad_commands = [
            b"{",
            b'{"id": 5}',
            b'{"id": "m", "engage": "yes"}',
            b'{"id": "m", "params": {"tracking_timeout_s": "fast"}}',
            b'{"id": "m", "params": []}',
            b'{"id": "m", "action": "dance"}',
            b'{"id": "' + b"i" * 100 + b'"}',
            b"\x00" * 10,
        ]
        kinds = ("reset", "estop", "params", "session")
        for i in range(200):
            if i % 2 == 0:
                body = ("hmd", "leash", "robot", "bogus")[i // 2 % 4]
                bus.publish(t.tracking(body), bad_tracking[i // 2 % len(bad_tracking)], qos=0)
            else:
                payload = bad_commands[i // 2 % len(bad_commands)]
                if not payload:
                    continue
                bus.publish(t.command(kinds[i // 2 % 4]), payload, qos=1)
            sent += 1
            if i % 20 == 19:
                await asyncio.sleep(0.02)
        expected = before + sent

        def all_rejected() -> bool:
            st = self.current.last_state or {}
            return bool((st.get("mqtt") or {}).get("rejected", 0) >= expected)

        # A liveness bound: 200 messages through the broker and the controller's checks,
        # counted in its next state message, can take seconds on a starved machine.
        got = await self._wait(all_rejected, 30.0)
        await asyncio.sleep(0.5)
        st = self.current.last_state or {}
        rejected = (st.get("mqtt") or {}).get("rejected", 0) - before
        overruns = self._loop().get("overruns_after_1s", 0) - before_loop.get(
            "overruns_after_1s", 0
        )
        return {
            "sent": sent,
            "rejected": rejected,
            "all_rejected_s": _r(got),
            "overruns": overruns,
            "still_running": self._session_running(),
            "ok": rejected == sent and self._session_running(),
        }

    async def fault_estop(self) -> dict[str, Any]:
        n = len(self.results)
        engage_id, release_id = f"soak-estop-{n}-on", f"soak-estop-{n}-off"
        t_sent = time.monotonic()
        self.sim.bus.publish(
            self.topics.command("estop"),
            json.dumps({"id": engage_id, "engage": True, "who": "soak"}).encode(),
            qos=1,
        )
        acked = await self._wait(lambda: engage_id in self.acks, 5.0)
        hold = self.rng.uniform(1.0, 3.0)
        await asyncio.sleep(hold)
        t_release = time.monotonic()
        self.sim.bus.publish(
            self.topics.command("estop"),
            json.dumps({"id": release_id, "engage": False, "who": "soak"}).encode(),
            qos=1,
        )
        released = await self._wait(lambda: release_id in self.acks, 5.0)
        if acked is None:
            return {"acked": False, "ok": False}
        t_ack = self.acks[engage_id][0]
        self.windows.append(("e-stop latched", t_ack + ESTOP_GRACE_S, t_release, t_sent))
        violations = self._violations(t_ack + ESTOP_GRACE_S, t_release, t_sent)
        return {
            "ack_s": _r(t_ack - t_sent, 3),
            "held_s": round(hold, 2),
            "drive_frames_while_latched": violations,
            "released": released is not None,
            "ok": violations == 0 and released is not None,
        }

    async def fault_sigkill(self) -> dict[str, Any]:
        inst = self.current
        self._sample_rss()
        t_kill = time.monotonic()
        wall_kill = time.time()
        inst.proc.send_signal(signal.SIGKILL)
        inst.proc.wait()
        inst.ended_s = t_kill
        inst.killed = True
        offline = await self._wait(
            lambda: any(s == "offline" and ts >= t_kill for ts, s, _ in self.status), 5.0
        )
        halted = await self._wait(lambda: self.emulator.commands == (0, 0), 5.0)
        stopped = None
        if halted is not None:
            # on the emulator's clock: from the last frame it received to the motors' stop
            stopped_s = self.emulator.motors_stopped_s
            last_frame_s = self.emulator.firmware.last_valid_s
            stopped = (
                0.0 if stopped_s is None or stopped_s < last_frame_s else stopped_s - last_frame_s
            )
        recording = self._newest_recording_since(inst.started_s)
        lag = None
        readback: dict[str, Any] = {"file": None}
        if recording is not None:
            readback = _read_back(recording)
            if readback.get("last_tick_unix_s") is not None:
                lag = wall_kill - readback["last_tick_unix_s"]
        t_restart = time.monotonic()
        self._spawn_controller()
        session = await self._start_session(STARTUP_TIMEOUT_S)
        ok = (
            offline is not None
            and offline <= 2.0
            and lag is not None
            and lag <= 1.0
            and stopped is not None
            and stopped <= WATCHDOG_LIMIT_S
            and session is not None
        )
        return {
            "offline_s": _r(offline, 3),
            "motors_stopped_after_last_frame_s": _r(stopped, 3),
            "motors_stopped_after_kill_s": _r(halted, 3),
            "recording_lag_s": _r(lag, 3),
            "recording_ticks": readback.get("ticks"),
            "recording_truncated": readback.get("truncated"),
            "restart_to_session_s": _r(None if session is None else time.monotonic() - t_restart),
            "ok": ok,
        }

    async def fault_browsers(self) -> dict[str, Any]:
        """Two headless Chromiums open the console, stay 2-5 s, close; twice."""
        before = self._loop()
        url = f"http://127.0.0.1:{self.console_port}"
        cycles = []
        ok = True
        for cycle in range(2):
            t_open = time.monotonic()
            log_path = self.root / f"browsers-{len(self.results)}-{cycle}.log"
            log = open(log_path, "wb")  # noqa: SIM115 - the child owns it
            proc = await asyncio.create_subprocess_exec(
                sys.executable,
                "-m",
                "controller.benches.browsers",
                url,
                "2",
                # Small windows: SwiftShader renders WebGL on the CPU, and two 1280x800
                # windows redrawing the scene take every cycle a loaded machine has (the
                # console they wait for included). The fault is the clients, not pixels.
                "--viewport",
                BROWSER_VIEWPORT,
                stdin=asyncio.subprocess.PIPE,
                stdout=asyncio.subprocess.PIPE,
                stderr=log,
            )
            log.close()
            assert proc.stdout is not None and proc.stdin is not None
            try:
                # The child gives each window up to 120 s to show the console and then
                # exits with the reason; wait for its verdict rather than guess a shorter one.
                line = await asyncio.wait_for(proc.stdout.readline(), BROWSER_READY_S)
            except TimeoutError:
                line = b""
            ready = line.strip() == b"ready"
            ready_s = time.monotonic() - t_open
            await asyncio.sleep(self.rng.uniform(2.0, 5.0))
            proc.stdin.close()
            try:
                await asyncio.wait_for(proc.wait(), 20.0)
            except TimeoutError:
                proc.kill()
                await proc.wait()
            entry: dict[str, Any] = {"ready": ready, "ready_s": round(ready_s, 2)}
            if not ready:  # why: the last line the browsers process wrote
                lines = log_path.read_text(errors="replace").strip().splitlines()
                entry["error"] = lines[-1][-300:] if lines else f"exit {proc.returncode}"
            cycles.append(entry)
            ok = ok and ready
        running = await self._wait(self._session_running, 5.0)
        after = self._loop()
        return {
            "cycles": cycles,
            "clients": 2,
            "overruns": after.get("overruns_after_1s", 0) - before.get("overruns_after_1s", 0),
            "still_running": running is not None,
            "ok": ok and running is not None,
        }

    def _violations(self, start: float, end: float, cause: float) -> int:
        return drive_violations(list(self.decoded), start, end, cause)

    def _newest_recording_since(self, t_mono: float) -> Path | None:
        files = sorted(self.record_dir.glob("*.mcap"), key=lambda p: p.stat().st_mtime)
        return files[-1] if files else None

    # --- the run -------------------------------------------------------------------------
    def _schedule(self, duration_s: float, warmup_s: float) -> list[tuple[float, str]]:
        kinds = [k for k in self.config.kinds for _ in range(self.config.faults_each)]
        self.rng.shuffle(kinds)
        if not kinds:
            return []
        span = max(1.0, duration_s - warmup_s - 5.0)
        slot = span / len(kinds)
        return [
            (warmup_s + i * slot + self.rng.uniform(0.0, 0.5 * slot), kind)
            for i, kind in enumerate(kinds)
        ]

    async def _main(self) -> dict[str, Any]:
        cfg = self.config
        duration_s = cfg.minutes * 60.0
        self.broker = Broker(self.root)
        self.broker.start()
        self.emulator = RobotEmulator(
            link_path=self.pty_link, on_decode=self._on_decode, seed=cfg.seed
        ).start()
        from controller.io.bridge import make_bus

        params = Params().updated({"tracking_timeout_s": 0.1})
        config = SessionConfig(
            room="lab-4x4",
            city="city",
            params=params,
            task="explore",
            seed=cfg.seed,
            duration_s=max(duration_s, 600.0),
        )
        bus = make_bus(self.broker.url, client_id="soak-tracking")
        self.sim = _Tracking(bus, ROOM, config, start_session=True, participant="soak")
        self.sim.world = SimWorld(
            config, robot_factory=lambda model, state, rng: _EmulatorBody(self.emulator, state, rng)
        )
        self.sim.T_VP = self.sim.world.start_T_VP
        bus.subscribe(self.topics.state, self._on_state)
        bus.subscribe(self.topics.status, self._on_status, qos=1)
        bus.subscribe(self.topics.ack, self._on_ack, qos=1)
        self.lab = self._write_lab()
        stop = asyncio.Event()
        bus_stop = asyncio.Event()
        rss_stop = asyncio.Event()
        t_start = time.monotonic()
        self._spawn_controller()
        report: dict[str, Any] = {}
        async with asyncio.TaskGroup() as tg:
            tg.create_task(bus.run(bus_stop), name="bus")
            tg.create_task(
                run_fixed_rate(self.sim.tick, 90.0, clock=time.monotonic, stop=stop),
                name="tracking",
            )
            tg.create_task(self._rss_task(rss_stop), name="rss")
            try:
                # Liveness only (the figure is reported): a controller's start-up on a
                # loaded 2-core machine has been seen to take over a minute.
                first = await self._start_session(STARTUP_TIMEOUT_S)
                if first is None:
                    raise RuntimeError(
                        f"the controller did not start a session within {STARTUP_TIMEOUT_S} s "
                        f"(see {self.root / 'controller.log'})"
                    )
                warmup = time.monotonic() - t_start + 5.0
                for at, kind in self._schedule(duration_s, warmup):
                    delay = t_start + at - time.monotonic()
                    if delay > 0:
                        await asyncio.sleep(delay)
                    t_fault = time.monotonic() - t_start
                    result = await getattr(self, f"fault_{kind}")()
                    result = {"kind": kind, "at_s": round(t_fault, 1), **result}
                    self.results.append(result)
                    print(json.dumps(result), file=sys.stderr, flush=True)
                remaining = t_start + duration_s - time.monotonic()
                if remaining > 0:
                    await asyncio.sleep(remaining)
                report = await self._finish(t_start)
            finally:
                stop.set()
                rss_stop.set()
                await asyncio.sleep(0.2)
                bus_stop.set()
        return report

    async def _finish(self, t_start: float) -> dict[str, Any]:
        inst = self.current
        self._sample_rss()
        inst.proc.send_signal(signal.SIGTERM)
        try:
            await asyncio.wait_for(asyncio.to_thread(inst.proc.wait), 20.0)
        except TimeoutError:
            inst.proc.kill()
            self.errors.append("the controller did not exit within 20 s of SIGTERM")
        inst.ended_s = time.monotonic()
        if inst.proc.returncode not in (0, None):
            self.errors.append(f"the controller exited with {inst.proc.returncode} on SIGTERM")
        await asyncio.sleep(0.3)
        return self._report(time.monotonic() - t_start)

    def _report(self, wall_s: float) -> dict[str, Any]:
        instances: list[dict[str, Any]] = []
        for inst in self.instances:
            loop = (inst.last_state or {}).get("loop") or {}
            rss = [(t, kb) for t, kb in inst.rss_kb if t - inst.started_s >= 10.0]
            settled = settled_rss(inst.rss_kb, inst.started_s, inst.session_s)
            start_mb = settled[0][1] / 1024 if settled else None
            end_mb = rss[-1][1] / 1024 if rss else None
            end = inst.ended_s or time.monotonic()
            instances.append(
                {
                    "number": inst.number,
                    "lived_s": round(end - inst.started_s, 1),
                    "killed": inst.killed,
                    "ticks": loop.get("ticks"),
                    "overruns": loop.get("overruns"),
                    "overruns_after_1s": loop.get("overruns_after_1s"),
                    "jitter_p99_ms": loop.get("jitter_p99_ms"),
                    "max_tick_ms": _r(loop.get("max_tick_ms"), 3),
                    "gc": {k[3:]: v for k, v in loop.items() if k.startswith("gc_")},
                    "rss_10s_mb": _r(rss[0][1] / 1024 if rss else None, 1),
                    "rss_start_mb": _r(start_mb, 1),
                    "rss_end_mb": _r(end_mb, 1),
                    "rss_growth_mb": _r(
                        None if start_mb is None or end_mb is None else end_mb - start_mb, 1
                    ),
                    "rss_span_s": (
                        round(settled[-1][0] - settled[0][0], 1) if len(settled) > 1 else 0.0
                    ),
                    "rss_mb_at": rss_series(rss, self.t0),
                    "mqtt_rejected": ((inst.last_state or {}).get("mqtt") or {}).get("rejected"),
                    "mqtt_bus": ((inst.last_state or {}).get("mqtt") or {}).get("bus"),
                    "errors": ((inst.last_state or {}).get("counters") or {}).get("errors"),
                }
            )
        recordings = [_read_back(p) for p in sorted(self.record_dir.glob("*.mcap"))]
        faults: dict[str, dict[str, int]] = {}
        for result in self.results:
            f = faults.setdefault(result["kind"], {"injected": 0, "passed": 0})
            f["injected"] += 1
            f["passed"] += int(bool(result["ok"]))
        counted = [(name, a, self._violations(a, b, cause)) for name, a, b, cause in self.windows]
        by_window = [
            {"window": name, "start_s": round(a - self.t0, 2), "frames": n}
            for name, a, n in counted
            if n
        ]
        violations = sum(n for _, _, n in counted)
        crashes = sum(
            1
            for inst in self.instances
            if not inst.killed and inst.proc.returncode not in (0, None)
        )
        jitters = [i["jitter_p99_ms"] for i in instances if i["jitter_p99_ms"] is not None]
        growths = [i["rss_growth_mb"] for i in instances if i["rss_growth_mb"] is not None]
        longest = max(instances, key=lambda i: i["lived_s"]) if instances else {}
        summary: dict[str, Any] = {
            "minutes": self.config.minutes,
            "wall_s": round(wall_s, 1),
            "controller_processes": len(instances),
            "crashes": crashes,
            "overruns_after_1s": sum(i["overruns_after_1s"] or 0 for i in instances),
            "jitter_p99_ms_max": max(jitters) if jitters else None,
            "rss_growth_mb_max": max(growths) if growths else None,
            "longest_process": longest,
            "drive_frames_while_stale_or_estop": violations,
            "drive_frames_by_window": by_window,
            "watchdog_violations": self.emulator.overdrive_steps,
            "motors_drive_age_max_s": _r(self.emulator.drive_age_max_s, 4),
            "robot_frames_decoded": len(self.decoded),
            "recordings": len(recordings),
            "recordings_unreadable": sum(1 for r in recordings if r.get("error")),
            "faults": faults,
            "harness_errors": self.errors,
        }
        # Safety and function (asserted in CI) and the timing goals (figures of the machine).
        held = (
            crashes == 0
            and violations == 0
            and summary["watchdog_violations"] == 0
            and summary["recordings_unreadable"] == 0
            and len(recordings) > 0
            and all(f["passed"] == f["injected"] for f in faults.values())
            and not self.errors
        )
        goals = {
            "overruns_after_1s": summary["overruns_after_1s"] == 0,
            "jitter_p99_le_1ms": (summary["jitter_p99_ms_max"] or 0.0) <= 1.0,
            "rss_growth_le_20mb": (summary["rss_growth_mb_max"] or 0.0) <= 20.0,
        }
        summary["rules_held"] = held
        summary["timing_goals"] = goals
        passed = held and all(goals.values())
        return {
            "passed": passed,
            "summary": summary,
            "faults": self.results,
            "instances": instances,
            "recordings": recordings,
            "tracking": {k: v for k, v in self.sim.summary().items() if k != "acks"},
            "workdir": str(self.root),
        }

    def run(self) -> dict[str, Any]:
        try:
            return asyncio.run(self._main())
        finally:
            for inst in self.instances:
                if inst.proc.poll() is None:
                    inst.proc.kill()
                    inst.proc.wait()
            with contextlib.suppress(Exception):
                self.emulator.close()
            with contextlib.suppress(Exception):
                self.broker.stop()


def _r(value: float | None, digits: int = 2) -> float | None:
    return None if value is None else round(value, digits)


def _read_back(path: Path) -> dict[str, Any]:
    """Read one recording back: ticks, truncation, the wall time of its last tick."""
    from controller.io.recorder import read_recording

    try:
        rec = read_recording(path)
    except Exception as exc:
        return {"file": path.name, "error": f"{type(exc).__name__}: {exc}"}
    t = rec.ticks.get("t_s")
    last = None
    if t is not None and len(t):
        session = rec.session
        last = session["started_unix_ns"] / 1e9 + (float(t[-1]) - float(session.get("t0_s", 0.0)))
    return {
        "file": path.name,
        "ticks": rec.n_ticks,
        "truncated": rec.truncated,
        "ended_cleanly": rec.end is not None,
        "last_tick_unix_s": last,
    }


def run_soak(config: SoakConfig) -> dict[str, Any]:
    """Run a soak and return its report (see the module docstring)."""
    return Soak(config).run()
