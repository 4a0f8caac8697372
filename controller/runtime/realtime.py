"""Real-time scheduling for the control loop's thread, and the interpreter's GIL switch interval.

Why. On a machine shared with other work (a console, browsers, a study
sweep), a normally scheduled thread that wakes for its tick waits behind
whatever else holds the CPU; the loop then starts late, or is preempted in the
middle of its sinks. ``ahg bench loop`` measured this (docs/architecture.md,
"Loop timing"): with the machine loaded by other processes, the tick started
tens of milliseconds late while the loop thread itself used almost no CPU.
Under ``SCHED_FIFO`` the kernel runs the loop thread as soon as it wakes,
ahead of every normally scheduled thread.

:class:`RealtimeThread` puts the *calling* thread (on Linux
``sched_setscheduler(0, ...)`` acts on the calling thread only) under
``SCHED_FIFO`` with :data:`DEFAULT_PRIORITY` and ``SCHED_RESET_ON_FORK``:
processes started from it afterwards (the console process, a browser) run
normally scheduled, and so do threads until they are adopted (below). It
restores the thread's previous policy on exit. Without the privilege (not
root, no ``CAP_SYS_NICE``, no ``rtprio`` limit) or off Linux it changes nothing
and says why in :attr:`Scheduling.detail`: the loop runs as before.

The other threads. The process's other Python threads (the serial link's
writer and reader, the recorder's writer, a name lookup) share the GIL with
the loop. One of them preempted by a normally scheduled process while it holds
the lock holds the loop off until the kernel runs it again: a priority
inversion no switch interval bounds. Both overruns of the session-8 30-minute
soak came while two Chromiums started (ticks of 6.9 and 10.1 ms), on a machine
whose loop thread was real-time and otherwise met every tick: this is the
likely mechanism, not a traced one (docs/reliability.md, "Last long run"). So
:meth:`RealtimeThread.adopt_threads` puts every other Python thread of the
process under ``SCHED_FIFO`` too, at :data:`HELPER_PRIORITY` (below the loop,
above every normal thread): at entry, and again whenever the loop calls it
(once a second, for threads started since). They are restored to normal
scheduling at exit.

The GIL. Another thread of the process (the recorder's writer, an MQTT client
thread) may hold the interpreter lock when the loop wakes. CPython makes a
waiting thread wait up to ``sys.getswitchinterval()`` (5 ms by default) before
it asks the holder to let go, so the tick could start up to 5 ms late even on a
free CPU. :data:`SWITCH_INTERVAL_S` bounds that wait at 0.5 ms while the loop
runs; the other threads then get the lock back in 0.5 ms slices, which costs
them only a little more switching.
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading
from dataclasses import dataclass
from types import TracebackType

__all__ = [
    "DEFAULT_PRIORITY",
    "HELPER_PRIORITY",
    "MAX_PRIORITY",
    "SWITCH_INTERVAL_S",
    "RealtimeThread",
    "Scheduling",
]

DEFAULT_PRIORITY = 10
"""``SCHED_FIFO`` priority of the loop thread (1-99, higher runs first). Above every
normally scheduled thread, and below the kernel's threaded interrupt handlers
(``SCHED_FIFO`` 50), so the serial port's and the network's interrupts are still
served before the loop."""

HELPER_PRIORITY = 5
"""``SCHED_FIFO`` priority of the loop process's other Python threads while the loop is
real-time (module docstring, "The other threads"): above every normally scheduled
thread, so none is preempted by one while it holds the GIL, and below the loop, so
none delays the loop's wake-up. Never above the loop's own priority: a loop asked
for at a priority <= 5 gets helpers one below it (at least 1)."""

MAX_PRIORITY = 49
"""Highest priority the command line accepts: below the interrupt threads (above)."""

SWITCH_INTERVAL_S = 0.0005
"""GIL switch interval while the loop runs (s): the longest the loop thread waits for
another thread to release the interpreter lock (CPython's default is 0.005 s)."""


@dataclass(frozen=True, slots=True)
class Scheduling:
    """How the loop's thread is scheduled: ``policy`` (``"SCHED_FIFO"`` or
    ``"SCHED_OTHER"``), its real-time ``priority`` (0 when not real-time), the
    process's GIL ``switch_interval_s`` and, when real-time was asked for but not
    granted, ``detail`` (why)."""

    policy: str
    priority: int
    switch_interval_s: float
    detail: str = ""

    @property
    def realtime(self) -> bool:
        return self.policy == "SCHED_FIFO"

    def describe(self) -> str:
        """One line for logs and ``ahg bench loop``: ``SCHED_FIFO 10`` or
        ``SCHED_OTHER (why)``."""
        if self.realtime:
            return f"SCHED_FIFO {self.priority}"
        return f"SCHED_OTHER ({self.detail})" if self.detail else "SCHED_OTHER"


class RealtimeThread:
    """``with RealtimeThread(priority) as scheduling:`` the calling thread under
    ``SCHED_FIFO`` (module docstring); ``priority`` 0 keeps normal scheduling.

    ``switch_interval_s`` (``None``: leave it) is set for the block and restored
    after it, as is the thread's scheduling policy.
    """

    def __init__(
        self, priority: int = DEFAULT_PRIORITY, switch_interval_s: float | None = SWITCH_INTERVAL_S
    ) -> None:
        if not 0 <= priority <= MAX_PRIORITY:
            raise ValueError(f"realtime priority must be in [0, {MAX_PRIORITY}], got {priority}")
        if switch_interval_s is not None and not switch_interval_s > 0.0:
            raise ValueError(f"switch_interval_s must be > 0, got {switch_interval_s!r}")
        self.priority = priority
        self.switch_interval_s = switch_interval_s
        self._restore_policy: tuple[int, int] | None = None
        self._restore_interval: float | None = None
        self._loop_ident: int | None = None
        self._adopted: dict[int, tuple[int, int] | None] = {}
        """Native id of every thread :meth:`adopt_threads` has seen: its policy and
        priority before (``None``: it was not adopted)."""
        self.scheduling = Scheduling("SCHED_OTHER", 0, sys.getswitchinterval())

    def __enter__(self) -> Scheduling:
        if self.switch_interval_s is not None:
            self._restore_interval = sys.getswitchinterval()
            sys.setswitchinterval(self.switch_interval_s)
        interval = sys.getswitchinterval()
        if self.priority == 0:
            self.scheduling = Scheduling("SCHED_OTHER", 0, interval)
            return self.scheduling
        detail = ""
        if not hasattr(os, "sched_setscheduler") or not hasattr(os, "SCHED_FIFO"):
            detail = "real-time scheduling is not available on this platform"
        else:
            try:
                previous = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
                flags = getattr(os, "SCHED_RESET_ON_FORK", 0)
                os.sched_setscheduler(0, os.SCHED_FIFO | flags, os.sched_param(self.priority))
                self._restore_policy = previous
            except PermissionError:
                detail = (
                    "SCHED_FIFO not permitted: run as root, grant CAP_SYS_NICE or an rtprio limit"
                )
            except OSError as exc:
                detail = f"SCHED_FIFO refused: {exc.strerror or exc}"
        if detail:
            self.scheduling = Scheduling("SCHED_OTHER", 0, interval, detail)
        else:
            self.scheduling = Scheduling("SCHED_FIFO", self.priority, interval)
            self._loop_ident = threading.get_ident()
            self.adopt_threads()
        return self.scheduling

    def adopt_threads(self) -> int:
        """Put the process's other Python threads not yet adopted under ``SCHED_FIFO``
        at the helper priority (module docstring, "The other threads"); the number
        adopted now. Nothing while the loop is not real-time. A thread that ended
        meanwhile, or a refusal, is skipped (it stays as it was)."""
        if not self.scheduling.realtime:
            return 0
        priority = max(1, min(HELPER_PRIORITY, self.priority - 1))
        flags = getattr(os, "SCHED_RESET_ON_FORK", 0)
        adopted = 0
        for thread in threading.enumerate():
            tid = thread.native_id
            if thread.ident == self._loop_ident or tid is None or tid in self._adopted:
                continue
            self._adopted[tid] = None
            try:
                previous = (os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority)
                os.sched_setscheduler(tid, os.SCHED_FIFO | flags, os.sched_param(priority))
            except OSError:
                continue
            self._adopted[tid] = previous
            adopted += 1
        return adopted

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._restore_policy is not None:
            policy, priority = self._restore_policy
            self._restore_policy = None
            # Lowering one's own priority is always allowed; nothing to do if it is not.
            with contextlib.suppress(OSError):
                os.sched_setscheduler(0, policy, os.sched_param(priority))
        if self._restore_interval is not None:
            sys.setswitchinterval(self._restore_interval)
            self._restore_interval = None
        alive = {t.native_id for t in threading.enumerate()}
        for tid, previous in self._adopted.items():
            if previous is not None and tid in alive:
                with contextlib.suppress(OSError):
                    os.sched_setscheduler(tid, previous[0], os.sched_param(previous[1]))
        self._adopted.clear()
