"""The firmware under simavr: build it once, run the harness per test, parse its pin log."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import threading
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from tests.waiting import DEADLINE_S, Signal

ROOT = Path(__file__).resolve().parents[2]
FIRMWARE_DIR = ROOT / "assets" / "firmware"
ELF = FIRMWARE_DIR / "ahg_robot" / "build-uno" / "ahg_robot.elf"
HARNESS = FIRMWARE_DIR / "harness" / "ahg_simavr"
_PINS = re.compile(r"(\w+)=(-?\d+)")


def _missing_tools() -> list[str]:
    missing = [t for t in ("avr-gcc", "make", "pkg-config") if shutil.which(t) is None]
    probe = ["pkg-config", "--exists", "simavr"]
    if not missing and subprocess.run(probe, check=False).returncode != 0:
        missing.append("simavr (libsimavr-dev)")
    if not Path("/usr/share/arduino/Arduino.mk").exists():
        missing.append("arduino-mk")
    return missing


@pytest.fixture(scope="session")
def firmware_build() -> Path:
    missing = _missing_tools()
    if missing:
        message = f"firmware toolchain missing: {', '.join(missing)} (.ci/run installs it)"
        if os.environ.get("CI"):
            pytest.fail(message)
        pytest.skip(message)
    result = subprocess.run(
        ["make", "-s", "-C", str(FIRMWARE_DIR), "firmware", "harness"],
        check=False,
        capture_output=True,
        text=True,
    )
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    assert ELF.exists()
    assert HARNESS.exists()
    return ELF


@dataclass
class Simavr:
    """A running harness: ``url`` of its pty; what it logged, stamped with AVR time.

    Every time here is the emulated AVR's clock in seconds since power-up (the
    harness's ``t_us``), not the host's: the AVR clock stands still while the
    harness waits for a core, so durations on it hold on a loaded machine.
    ``pins``: (t, {name: value}) per change; ``rx``: t of each frame delimiter
    the host's bytes put into the UART; ``resets``: t of each AVR reset;
    ``clock``: the newest AVR time logged (at least every 5 ms of it).
    Waits block on the log: ``logged`` is notified after every line the reader
    thread takes in (and at the log's end), and a wait re-checks then.
    Host-side waits (``timeout_s``) are only liveness bounds.
    """

    proc: subprocess.Popen[str]
    url: str
    pins: list[tuple[float, dict[str, int]]] = field(default_factory=list)
    rx: list[float] = field(default_factory=list)
    resets: list[float] = field(default_factory=list)
    clock: float = 0.0
    logged: Signal = field(default_factory=Signal)
    ended: bool = False

    def latest(self) -> dict[str, int]:
        return self.pins[-1][1] if self.pins else {}

    def _until(self, found, timeout_s: float):
        """``found()`` once it is not None, re-checked after each log line; None if the
        harness's log ends or ``timeout_s`` passes first."""
        hits = []

        def done() -> bool:
            hit = found()
            if hit is not None:
                hits.append(hit)
                return True
            return self.ended

        try:
            self.logged.wait(done, timeout_s)
        except AssertionError:
            return None  # the deadline: the caller's assertion shows what was logged
        return hits[-1] if hits else None

    def wait_pins(
        self, predicate, timeout_s: float = DEADLINE_S, since: float | None = None
    ) -> tuple[float, dict[str, int]] | None:
        """First pin state at or after AVR time ``since`` matching ``predicate`` (without
        ``since``: the latest state, once it matches)."""

        def found() -> tuple[float, dict[str, int]] | None:
            if since is None:
                return self.pins[-1] if self.pins and predicate(self.pins[-1][1]) else None
            return next(((t, p) for t, p in list(self.pins) if t >= since and predicate(p)), None)

        return self._until(found, timeout_s)

    def wait_clock(self, t_s: float, timeout_s: float = DEADLINE_S) -> bool:
        """Wait until the AVR has run to ``t_s`` (so everything before it is logged)."""
        return self._until(lambda: True if self.clock >= t_s else None, timeout_s) is not None

    def settle(self, quiet_s: float = 0.3) -> float:
        """Wait until the AVR has run ``quiet_s`` past the last frame it was sent; return
        that frame's time (None: no frame yet counts as 0)."""
        while True:
            last = self.rx[-1] if self.rx else 0.0
            assert self.wait_clock(last + quiet_s), "the harness stopped logging its clock"
            if (self.rx[-1] if self.rx else 0.0) == last:
                return last

    def last_rx_before(self, t_s: float) -> float:
        before = [t for t in list(self.rx) if t <= t_s]
        assert before, f"no frame reached the AVR before t = {t_s:.4f} s"
        return before[-1]

    def states_between(self, t0_s: float, t1_s: float) -> list[tuple[float, dict[str, int]]]:
        """The state in effect at ``t0_s`` and every change up to ``t1_s``."""
        pins = list(self.pins)
        out = [(t, p) for t, p in pins if t0_s < t <= t1_s]
        before = [(t, p) for t, p in pins if t <= t0_s]
        return before[-1:] + out


@pytest.fixture
def simavr(firmware_build):
    proc = subprocess.Popen(
        [str(HARNESS), str(firmware_build)],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        bufsize=1,
    )
    url = None
    assert proc.stdout is not None
    for line in proc.stdout:
        if line.startswith("PTY "):
            url = line.split()[1]
            break
    assert url, "harness printed no PTY line"
    sim = Simavr(proc, url)

    def read() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            fields = {k: int(v) for k, v in _PINS.findall(line)}
            if "t_us" not in fields:
                continue
            t = fields.pop("t_us") / 1e6
            if line.startswith("PINS "):
                sim.pins.append((t, fields))
            elif line.startswith("RX "):
                sim.rx.append(t)
            elif line.startswith("RESET"):
                sim.resets.append(t)
            sim.clock = max(sim.clock, t)
            sim.logged.notify()
        sim.ended = True
        sim.logged.notify()

    threading.Thread(target=read, name="simavr-log", daemon=True).start()
    yield sim
    proc.terminate()
    try:
        proc.wait(3)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(3)
