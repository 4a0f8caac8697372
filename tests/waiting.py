"""How the tests wait: on a signal from the thing waited for, never on a sleep.

The project's rule (docs/architecture.md, "Testing notes"): tests wait on
conditions, never sleep to synchronise, and hold on a machine whose cores are
busy with something else. Timeouts here are failure deadlines only, generous
(60 s by default): a healthy run never reaches them, and reaching one fails
the test with what it waited for.

- :class:`Signal` (threads) and :class:`AsyncSignal` (one asyncio loop): a
  predicate is re-checked each time the observed part says something may have
  changed: its callback (a message handler, ``on_decode``, ``on_status``), a
  controller's tick (:func:`on_ticks`), a line of a child's log.
- :func:`wait_until`: polling, for the few waits with no signal to wait on
  (a browser's page state read through Playwright, another process's HTTP
  server or MQTT state); every such wait is this one visible construct.
- :func:`paced` / :func:`apaced` (on the project's fixed-rate loop): a sender's rhythm
  (poses or drive commands at the live loop's 90 Hz, as a tracker or the loop sends
  them), not a wait.
"""

from __future__ import annotations

import asyncio
import math
import threading
import time
from collections.abc import AsyncIterator, Callable, Iterator
from typing import Any

from controller.benches.xr import wait_for
from controller.runtime.loop import run_fixed_rate

DEADLINE_S = 60.0
"""Default failure deadline of every wait (s): liveness only, never a timing claim."""

LOOP_PERIOD_S = 1.0 / 90.0
"""The live loop's period (90 Hz): the rhythm a tracker or the loop sends at."""


class Signal:
    """A change counter threads bump (:meth:`notify`, usable as any callback) and
    :meth:`wait` blocks on.

    :meth:`wait` reads the counter, evaluates the predicate outside any lock (it
    may take the observed part's locks), and sleeps on a condition only until
    the counter moves: a change between the check and the wait is never lost.
    """

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._count = 0

    def notify(self, *_args: Any, **_kwargs: Any) -> None:
        with self._cond:
            self._count += 1
            self._cond.notify_all()

    def wait(self, predicate: Callable[[], Any], timeout_s: float = DEADLINE_S, what: str = ""):
        """Return ``predicate()``'s first truthy value, re-checked after every
        :meth:`notify`; fail (AssertionError) after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while True:
            with self._cond:
                seen = self._count
            value = predicate()
            if value:
                return value
            with self._cond:
                left = deadline - time.monotonic()
                if left <= 0.0:
                    raise AssertionError(
                        f"timed out after {timeout_s} s waiting for {what or predicate}"
                    )
                self._cond.wait_for(lambda seen=seen: self._count != seen, left)

    def wrap(self, fn: Callable[..., Any]) -> Callable[..., Any]:
        """``fn`` that notifies after every call, returned or raised (a serial link's
        ``opener``: each attempt to open the port follows whatever came before it)."""

        def wrapped(*args: Any, **kwargs: Any) -> Any:
            try:
                return fn(*args, **kwargs)
            finally:
                self.notify()

        return wrapped

    def clock(self, base: Callable[[], float] = time.monotonic) -> Callable[[], float]:
        """A clock that notifies on every read: injected into a part whose thread reads
        its clock on every pass of its loop (the robot emulator), each pass signals."""

        def read() -> float:
            t = base()
            self.notify()
            return t

        return read


class AsyncSignal:
    """:class:`Signal` for one asyncio loop: :meth:`notify` from that loop's callbacks."""

    def __init__(self) -> None:
        self._changed = asyncio.Event()

    def notify(self, *_args: Any, **_kwargs: Any) -> None:
        self._changed.set()

    async def wait(
        self, predicate: Callable[[], Any], timeout_s: float = DEADLINE_S, what: str = ""
    ):
        """Return ``predicate()``'s first truthy value, re-checked after every
        :meth:`notify`; fail (AssertionError) after ``timeout_s``."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while True:
            self._changed.clear()
            value = predicate()
            if value:
                return value
            left = deadline - loop.time()
            try:
                if left <= 0.0:
                    raise TimeoutError
                await asyncio.wait_for(self._changed.wait(), left)
            except TimeoutError:
                raise AssertionError(
                    f"timed out after {timeout_s} s waiting for {what or predicate}"
                ) from None


def on_ticks(controller: Any, signal: Signal | AsyncSignal) -> Callable[[], None]:
    """Notify ``signal`` after every tick of ``controller`` (a sink, run after the tick's
    outputs and snapshot exist); returns the function that detaches it."""

    def sink(_out: Any, _snap: Any) -> None:
        signal.notify()

    controller.sinks.append(sink)
    return lambda: controller.sinks.remove(sink)


def wait_until(predicate: Callable[[], Any], timeout_s: float = DEADLINE_S, what: str = ""):
    """Poll ``predicate`` every 20 ms until it returns something truthy; fail after
    ``timeout_s``.

    Only for what cannot signal this thread: a page's state read through
    Playwright's synchronous API (the browser runs in its own process and pushes
    nothing to the test), another process's HTTP or MQTT state. Everything a test
    can hook (a callback, a tick, a message, a log line) uses :class:`Signal`.
    The poll is the project's own (:func:`controller.benches.xr.wait_for`); a
    timeout fails the test (``AssertionError``).
    """
    try:
        return wait_for(predicate, timeout_s, what or str(predicate))
    except TimeoutError as exc:
        raise AssertionError(str(exc)) from None


def paced(
    seconds: float = math.inf, period_s: float = LOOP_PERIOD_S, count: int | None = None
) -> Iterator[int]:
    """Yield ``0, 1, ...`` once per ``period_s`` for ``seconds`` of wall time (or ``count``
    times): the rhythm of a sender (a host feeding a robot link at the loop's rate, a noisy
    line's bad frames), not a wait for anything. Plain and synchronous: paced by the
    project's fixed-rate loop in ``asyncio.run`` (as :func:`apaced` is), the robot
    emulator's ``test_close_sends_stop`` saw the watchdog trip in 2 runs of 3 (not traced),
    so the sync senders keep this plain cadence."""
    start = time.monotonic()
    k = 0
    while time.monotonic() - start < seconds and (count is None or k < count):
        yield k
        k += 1
        time.sleep(period_s)  # the sender's cadence


async def apaced(count: int, period_s: float = LOOP_PERIOD_S) -> AsyncIterator[int]:
    """``0 .. count - 1``, each on a beat of the project's fixed-rate loop
    (:func:`controller.runtime.loop.run_fixed_rate`), for asyncio: a tracker publishing
    at its rate."""
    beats: asyncio.Queue[None] = asyncio.Queue()
    pacer = asyncio.create_task(
        run_fixed_rate(lambda _now_s: beats.put_nowait(None), 1.0 / period_s, max_ticks=count)
    )
    try:
        for k in range(count):
            await beats.get()
            yield k
    finally:
        pacer.cancel()
