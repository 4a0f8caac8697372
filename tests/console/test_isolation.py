"""The console is a process of its own: hanging or killing it leaves the loop and the robot alone.

``ahg demo`` runs as a subprocess (controller and simulated robot in one
process, the console as its child on the local socket). This test watches
the controller through its own ``state`` messages on the same socket (a
second client), SIGSTOPs the console and then SIGKILLs it, and checks by the
controller's own counters that the loop keeps ticking, the session and the
robot carry on, and the console's port works again after SIGCONT.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import re
import signal
import subprocess
import sys
import threading
import urllib.request
from collections.abc import Iterator
from typing import Any

import pytest

from console.remote import ControllerLink, LiveState
from controller.io.local_bus import LocalBusClient
from controller.io.payloads import Topics
from tests.waiting import DEADLINE_S, Signal, wait_until

pytestmark = pytest.mark.slow

TICKS_WHILE_STOPPED = 900
"""Ten seconds of ticks at 90 Hz, counted by the controller itself."""


class Watcher:
    """A second client on the controller's socket, decoding its ``state``; :meth:`until`
    re-checks a condition on every ``state`` message."""

    def __init__(self, socket_path: str, room: str) -> None:
        self.bus = LocalBusClient(socket_path)
        self.link = ControllerLink(self.bus, room)
        self.changed = Signal()
        self.bus.subscribe(Topics(room).state, self.changed.notify)  # after the link's
        self._loop = asyncio.new_event_loop()
        self._stop = asyncio.Event()
        self._thread = threading.Thread(
            target=self._loop.run_until_complete, args=(self.bus.run(self._stop),), daemon=True
        )
        self._thread.start()

    def state(self) -> LiveState | None:
        return self.link.poll()

    def until(self, predicate: Any, timeout_s: float = DEADLINE_S, what: str = "") -> Any:
        return self.changed.wait(predicate, timeout_s, what)

    def close(self) -> None:
        self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(5.0)


def _children(pid: int) -> list[int]:
    found = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            except OSError:
                continue
            if ppid == pid:
                found.append(int(entry))
    return found


def _cmdline(pid: int) -> str:
    with open(f"/proc/{pid}/cmdline", "rb") as f:
        return f.read().replace(b"\0", b" ").decode()


@pytest.fixture
def demo() -> Iterator[dict[str, Any]]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "controller", "demo", "--port", "0", "--seconds", "600"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    info: dict[str, Any] = {"proc": proc}
    try:
        assert proc.stdout is not None
        for line in proc.stdout:  # the console's URL comes once it serves
            if m := re.match(r"Console: (\S+)", line):
                info["url"] = m.group(1)
            if m := re.match(r"Controller socket: (\S+)", line):
                info["socket"] = m.group(1)
            if "url" in info and "socket" in info:
                break
        assert "url" in info and "socket" in info, "the demo did not print its URL and socket"
        consoles = [p for p in _children(proc.pid) if " console " in _cmdline(p)]
        assert len(consoles) == 1, consoles
        info["console_pid"] = consoles[0]
        yield info
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(10)


def _http_ok(url: str) -> bool:
    with contextlib.suppress(OSError), urllib.request.urlopen(url, timeout=5) as response:
        return bool(response.status == 200)
    return False


def test_stopping_or_killing_the_console_leaves_the_loop_and_robot_alone(demo):
    watcher = Watcher(demo["socket"], "lab-4x4")
    console_pid = demo["console_pid"]
    try:

        def running() -> LiveState | None:
            s = watcher.state()
            ok = (
                s is not None
                and s.session.running
                and s.tracking.ok
                and s.tracking.robot is not None
                and s.link is not None
                and s.link.connected
            )
            return s if ok else None

        def check_unaffected(start: LiveState, what: str) -> LiveState:
            end = watcher.until(
                lambda: (
                    s
                    if (s := running()) is not None
                    and s.loop["ticks"] >= start.loop["ticks"] + TICKS_WHILE_STOPPED
                    else None
                ),
                timeout_s=120.0,
                what=f"{TICKS_WHILE_STOPPED} more ticks with the console {what}",
            )
            # The same session runs on, the robot is still driven: it moved.
            assert end.session.number == start.session.number
            a, b = start.tracking.robot, end.tracking.robot
            assert a is not None and b is not None
            assert (a.x_m, a.y_m, a.yaw_rad) != (b.x_m, b.y_m, b.yaw_rad)
            assert end.counters.get("errors", 0) == start.counters.get("errors", 0)
            return end

        start = watcher.until(running, what="a running session with the robot")
        assert _http_ok(demo["url"])

        os.kill(console_pid, signal.SIGSTOP)
        try:
            end = check_unaffected(start, "stopped (SIGSTOP)")
            # The stopped console's backlog was bounded: its newest-wins messages were
            # replaced in its outbox instead of piling up (or blocking the loop).
            assert end.mqtt["bus"]["superseded"] > start.mqtt["bus"]["superseded"]
        finally:
            os.kill(console_pid, signal.SIGCONT)
        # The console is another process, its HTTP server without a signal to us: polled.
        assert wait_until(lambda: _http_ok(demo["url"]), what="the console back")

        os.kill(console_pid, signal.SIGKILL)
        start = watcher.until(running, what="the state after the kill")
        check_unaffected(start, "killed (SIGKILL)")
        assert demo["proc"].poll() is None  # the controller is still running
    finally:
        watcher.close()
