"""The asyncio fixed-rate runner that calls the guidance tick at 90 Hz.

Deadlines are absolute (``next_t += period_s``, as python-can's broadcast
manager schedules), so the rate does not drift with the tick's own duration.
A tick that ends after the next deadline is an *overrun*: it is counted and
the schedule skips the deadlines already missed instead of bursting to catch
up (a burst would feed the robot a clump of stale commands). The clock and
the sleep are injected so tests drive the runner with a virtual clock.

Waking precisely: ``asyncio.sleep`` wakes 0-1 ms late, because the event
loop's selector (epoll) takes its timeout in whole milliseconds, rounded up.
With ``wake_early_s > 0`` the runner awaits only until that long before the
deadline and then blocks in ``final_wait`` (``time.sleep``: a
``clock_nanosleep`` that releases the GIL and is typically 50-100 µs late)
for the rest. The event loop is then blocked for at most ``wake_early_s``
per period; other tasks still run in the remaining time. Measured on the
demo (2 cores, Linux): start-time error p99 1.26 ms with the plain await,
see ``ahg bench loop`` for the figures with the final wait.
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import math
import sys
import time
from collections import deque
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from typing import Any

__all__ = ["GcMonitor", "LoopStats", "TickBudget", "TickGc", "run_fixed_rate", "run_paced"]


HISTOGRAM_BIN_S = 50e-6
HISTOGRAM_BINS = 1000
"""Start errors are also binned over the whole run (50 µs bins up to 50 ms, then one
overflow bin) for :meth:`LoopStats.jitter_p99_total_ms`: cheap enough per tick."""


@dataclass(slots=True)
class LoopStats:
    """Live figures of the runner (mutated by it; read them, do not write).

    ``period_errors_s`` keeps the recent start-time errors against the
    deadline (a ring of ``window`` values) for jitter percentiles;
    ``error_histogram`` bins every one of them for the whole run.
    ``overruns_after_warmup`` counts the overruns of ticks that started
    ``warmup_s`` or more after the first tick (``started_s``): start-up
    (imports, first allocations, connecting) is not steady state.
    """

    rate_hz: float
    ticks: int = 0
    overruns: int = 0
    skipped_deadlines: int = 0
    last_tick_s: float = 0.0
    max_tick_s: float = 0.0
    window: int = 2048
    period_errors_s: list[float] = field(default_factory=list)
    warmup_s: float = 1.0
    started_s: float | None = None
    overruns_after_warmup: int = 0
    error_histogram: list[int] = field(default_factory=lambda: [0] * (HISTOGRAM_BINS + 1))
    in_tick: bool = False
    tick_durations_s: list[float] = field(default_factory=list)
    after_durations_s: list[float] = field(default_factory=list)
    _next_slot: int = 0
    _next_tick_slot: int = 0

    def record_tick(self, tick_s: float, after_s: float) -> None:
        """Durations of a tick and of the work after it (rings of ``window`` values)."""
        if len(self.tick_durations_s) < self.window:
            self.tick_durations_s.append(tick_s)
            self.after_durations_s.append(after_s)
        else:
            self.tick_durations_s[self._next_tick_slot] = tick_s
            self.after_durations_s[self._next_tick_slot] = after_s
            self._next_tick_slot = (self._next_tick_slot + 1) % self.window

    def record_error(self, error_s: float) -> None:
        if len(self.period_errors_s) < self.window:
            self.period_errors_s.append(error_s)
        else:
            self.period_errors_s[self._next_slot] = error_s
            self._next_slot = (self._next_slot + 1) % self.window
        self.error_histogram[min(int(abs(error_s) / HISTOGRAM_BIN_S), HISTOGRAM_BINS)] += 1

    def record_overrun(self, now_s: float) -> None:
        """Count an overrun of the tick that started at ``now_s``."""
        self.overruns += 1
        if self.started_s is not None and now_s - self.started_s >= self.warmup_s:
            self.overruns_after_warmup += 1

    def jitter_p99_total_ms(self) -> float:
        """p99 of |start error| over the whole run (upper edge of its 50 µs bin)."""
        hist = self.error_histogram
        total = sum(hist)
        if total == 0:
            return 0.0
        rank = math.ceil(0.99 * total)
        seen = 0
        for i, count in enumerate(hist):
            seen += count
            if seen >= rank:
                return 1000.0 * HISTOGRAM_BIN_S * (i + 1) if i < HISTOGRAM_BINS else math.inf
        return math.inf  # pragma: no cover - the loop always reaches rank

    def jitter_p99_ms(self) -> float:
        if not self.period_errors_s:
            return 0.0
        values = sorted(abs(e) for e in self.period_errors_s)
        return 1000.0 * values[min(len(values) - 1, math.ceil(0.99 * len(values)) - 1)]


async def run_fixed_rate(
    tick: Callable[[float], None],
    rate_hz: float,
    *,
    stats: LoopStats | None = None,
    clock: Callable[[], float] = time.perf_counter,
    sleep: Callable[[float], Awaitable[None]] = asyncio.sleep,
    stop: asyncio.Event | None = None,
    max_ticks: int | None = None,
    wake_early_s: float = 0.0,
    final_wait: Callable[[float], None] = time.sleep,
    after: Callable[[float], None] | None = None,
) -> LoopStats:
    """Call ``tick(now_s)`` every ``1/rate_hz`` seconds until ``stop`` is set.

    ``tick`` is synchronous and must not block; an exception from it
    propagates (the caller decides; the controller app catches per stage).
    ``wake_early_s`` (s, ``0 <= wake_early_s < 1/rate_hz``) and ``final_wait``
    (blocking, seconds) implement the precise wake-up of the module
    docstring; ``0`` awaits ``sleep`` all the way to the deadline.
    ``after(slack_s)`` runs right after each tick, outside its timing, with the
    time left until the next deadline (publishing, recording, garbage
    collection: work that must not delay the robot's command).
    """
    if not (rate_hz > 0.0 and math.isfinite(rate_hz)):
        raise ValueError(f"rate_hz must be a positive number, got {rate_hz!r}")
    period = 1.0 / rate_hz
    if not (0.0 <= wake_early_s < period):
        raise ValueError(f"wake_early_s must be in [0, {period:g}) s, got {wake_early_s!r}")
    stats = stats if stats is not None else LoopStats(rate_hz)
    next_t = clock()
    while (stop is None or not stop.is_set()) and (max_ticks is None or stats.ticks < max_ticks):
        now = clock()
        delay = next_t - now
        if delay > 0.0:
            await sleep(max(0.0, delay - wake_early_s))  # always yields to other tasks
            now = clock()
            if wake_early_s > 0.0 and next_t > now:
                final_wait(next_t - now)
                now = clock()
        else:
            await sleep(0)  # let other tasks (I/O, console) run even when late
            now = clock()
        if stats.started_s is None:
            stats.started_s = now
        stats.record_error(now - next_t)
        stats.in_tick = True
        try:
            tick(now)
        finally:
            stats.in_tick = False
        end = clock()
        stats.ticks += 1
        stats.last_tick_s = end - now
        stats.max_tick_s = max(stats.max_tick_s, stats.last_tick_s)
        next_t += period
        after_s = 0.0
        if after is not None:
            after(next_t - end)
            after_end = clock()
            after_s = after_end - end
            end = after_end
        stats.record_tick(stats.last_tick_s, after_s)
        if end > next_t:
            stats.record_overrun(now)
            missed = math.floor((end - next_t) / period)
            if missed > 0:
                stats.skipped_deadlines += missed
                next_t += missed * period
    return stats


async def run_paced(
    tick: Callable[[float], None],
    rate_hz: float,
    wake: asyncio.Event,
    *,
    stats: LoopStats | None = None,
    clock: Callable[[], float] = time.perf_counter,
    stop: asyncio.Event | None = None,
    max_ticks: int | None = None,
    after: Callable[[float], None] | None = None,
) -> LoopStats:
    """Tick as soon as ``wake`` is set (a fresh pose), else one period after the last tick.

    Live tracking arrives at its own rate (typically 90 Hz); waiting for the
    next fixed deadline would add up to a whole period between a pose and the
    drive command it causes. Here the pose's arrival starts the tick. Without
    a pose the loop ticks anyway, 1.5 periods after a woken tick (a pose that
    is merely late by jitter still starts its own tick instead of waiting
    behind a deadline tick) and one period after a deadline tick, so
    staleness is still detected when tracking stops.

    Several trackers out of step (one per user) each wake the loop; a
    :class:`TickBudget` keeps it at ``rate_hz`` on average all the same (a
    pose that finds the budget spent waits for it, and the tick then takes
    the newest pose of every user), while one tracker at up to ``rate_hz``,
    jitter included, passes undelayed. Two woken ticks never come closer
    than half a period (a burst of poses cannot spin the loop).
    ``period_errors_s`` records how late deadline-driven ticks start (woken
    ticks count as on time). ``after(slack_s)`` as in :func:`run_fixed_rate`
    (the slack counts to one period after the tick's start).
    """
    if not (rate_hz > 0.0 and math.isfinite(rate_hz)):
        raise ValueError(f"rate_hz must be a positive number, got {rate_hz!r}")
    period = 1.0 / rate_hz
    min_gap = 0.5 * period
    stats = stats if stats is not None else LoopStats(rate_hz)
    budget = TickBudget(rate_hz)
    loop = asyncio.get_running_loop()
    last: float | None = None
    last_woken = False
    # ``stop`` ends any wait at once (a slow --rate-hz must not hold Ctrl-C for a period).
    relay = None if stop is None else loop.create_task(_relay(stop, wake))
    while (stop is None or not stop.is_set()) and (max_ticks is None or stats.ticks < max_ticks):
        now = clock()
        woken = False
        if last is None:
            await asyncio.sleep(0)
            deadline = now
        else:
            deadline = last + (1.5 * period if last_woken else period)
            # The budget is never short at a deadline (it refills a tick per period).
            earliest = max(budget.ready_s(), last + min_gap if last_woken else last)
            if now < earliest:
                await _sleep_unless(stop, earliest - now)  # budget and burst guard
                now = clock()
            if not wake.is_set() and now < deadline:
                timer = loop.call_later(deadline - clock(), _set_woken_by_timer, wake)
                try:
                    await wake.wait()
                finally:
                    timer.cancel()
            else:
                await asyncio.sleep(0)  # let I/O run even when late
            if stop is not None and stop.is_set():
                break
            now = clock()
            woken = now < deadline
        wake.clear()
        last_woken = woken
        if stats.started_s is None:
            stats.started_s = now
        stats.record_error(max(0.0, now - deadline) if now >= deadline else 0.0)
        budget.spend(now)
        stats.in_tick = True
        try:
            tick(now)
        finally:
            stats.in_tick = False
        end = clock()
        last = now
        stats.ticks += 1
        stats.last_tick_s = end - now
        stats.max_tick_s = max(stats.max_tick_s, stats.last_tick_s)
        after_s = 0.0
        if after is not None:
            after(now + period - end)
            after_end = clock()
            after_s = after_end - end
            end = after_end
        stats.record_tick(stats.last_tick_s, after_s)
        if end - now > period:
            stats.record_overrun(now)
    if relay is not None:
        relay.cancel()
    return stats


@dataclass(slots=True)
class TickBudget:
    """A token bucket of ticks: ``rate_hz`` on average, at most ``burst`` at once.

    A tick spends one token; tokens come back at ``rate_hz`` up to ``burst``.
    Over any window of ``W`` seconds at most ``rate_hz * W + burst`` ticks
    start, however many trackers wake the loop. Poses of one tracker at
    ``rate_hz`` with jitter up to ``(burst - 1) / 2`` periods either way
    conform to the bucket and never wait for a token; with ``burst = 2`` the
    tighter limit is :func:`run_paced`'s half-period gap between woken ticks,
    so a 90 Hz tracker may be up to a quarter period (2.8 ms) early or late
    and still start its own tick on arrival. A tracker faster than
    ``rate_hz`` (a 120 Hz headset with the loop at 90) waits up to a period,
    as it would for a fixed-rate loop.
    """

    rate_hz: float
    burst: float = 2.0
    credit: float = math.nan
    """Tokens left right after the last tick (``burst`` before the first)."""
    at_s: float | None = None
    """When the last tick was spent."""

    def __post_init__(self) -> None:
        if math.isnan(self.credit):
            self.credit = self.burst

    def spend(self, now_s: float) -> None:
        """A tick starts at ``now_s``."""
        if self.at_s is not None:
            self.credit = min(self.burst, self.credit + (now_s - self.at_s) * self.rate_hz)
        self.credit -= 1.0
        self.at_s = now_s

    def ready_s(self) -> float:
        """The earliest time a tick may start (``-inf`` before the first)."""
        if self.at_s is None:
            return -math.inf
        return self.at_s + max(0.0, 1.0 - self.credit) / self.rate_hz


async def _relay(stop: asyncio.Event, wake: asyncio.Event) -> None:
    await stop.wait()
    wake.set()


async def _sleep_unless(stop: asyncio.Event | None, seconds: float) -> None:
    """Sleep ``seconds``, or less if ``stop`` is set meanwhile."""
    if stop is None:
        await asyncio.sleep(seconds)
        return
    with contextlib.suppress(TimeoutError):
        await asyncio.wait_for(stop.wait(), seconds)


def _set_woken_by_timer(wake: asyncio.Event) -> None:
    wake.set()


class GcMonitor:
    """Every garbage collection of the process, timed, and whether it ran inside a tick.

    Installed with :meth:`install` (``gc.callbacks``; removed by :meth:`remove`).
    ``in_tick`` / ``outside`` hold ``[count, total_s, max_s]`` per generation; a
    collection "in a tick" is one that started while ``stats.in_tick`` was set.
    """

    def __init__(self, stats: LoopStats, clock: Callable[[], float] = time.perf_counter) -> None:
        self.stats = stats
        self.clock = clock
        self.in_tick: dict[int, list[float]] = {g: [0, 0.0, 0.0] for g in range(3)}
        self.outside: dict[int, list[float]] = {g: [0, 0.0, 0.0] for g in range(3)}
        self._started: tuple[float, bool] | None = None

    def install(self) -> GcMonitor:
        if self._callback not in gc.callbacks:
            gc.callbacks.append(self._callback)
        return self

    def remove(self) -> None:
        if self._callback in gc.callbacks:
            gc.callbacks.remove(self._callback)

    def _callback(self, phase: str, info: dict[str, int]) -> None:
        if phase == "start":
            self._started = (self.clock(), self.stats.in_tick)
            return
        if self._started is None:
            return
        t0, in_tick = self._started
        self._started = None
        took = self.clock() - t0
        row = (self.in_tick if in_tick else self.outside)[int(info.get("generation", 0))]
        row[0] += 1
        row[1] += took
        row[2] = max(row[2], took)

    def figures(self) -> dict[str, dict[str, float]]:
        """``{"in_tick"|"outside": {"gen<g>_count", "gen<g>_max_ms", "total_ms"}}``."""
        out: dict[str, dict[str, float]] = {}
        for name, table in (("in_tick", self.in_tick), ("outside", self.outside)):
            row: dict[str, float] = {}
            for g, (count, _total, longest) in table.items():
                row[f"gen{g}_count"] = int(count)
                row[f"gen{g}_max_ms"] = round(longest * 1000.0, 3)
            row["total_ms"] = round(sum(r[1] for r in table.values()) * 1000.0, 3)
            out[name] = row
        return out


BUDGET_OF_LAST = 3
""":class:`TickGc` budgets a collection by the fastest of this many last ones of its
generation: one slowed by the machine does not lock out the next (its docstring)."""
OVERDUE_AFTER = 2.0
"""A full collection that has not fitted for this many ``full_every_s`` is forced."""


class TickGc:
    """Garbage collection moved out of the ticks (the loop's own latency source).

    CPython's collector runs whenever allocations exceed a threshold, so a
    collection (a full one takes milliseconds with a city mesh and a route
    planner in memory) can land in the middle of a tick. :meth:`start`
    collects once, freezes everything alive (``gc.freeze()``: the room, the
    city, the planner, the imported modules are never scanned again) and turns
    automatic collection off; :meth:`after_tick`, called between ticks with the
    time left before the next deadline, collects instead: the young generation
    once it holds ``young_threshold`` objects, generation 1 every
    ``gen1_every_s`` and a full collection every ``full_every_s``.

    Each collection runs only when the time left covers it: at least
    ``min_slack_s`` plus twice the fastest of the last :data:`BUDGET_OF_LAST`
    collections of that generation (:attr:`last_s` is the last one; the first
    full one needs ``4 * min_slack_s``). A late tick, or one followed by too
    little time, skips housekeeping; it runs after a later one. A full
    collection that has not fitted for ``OVERDUE_AFTER * full_every_s`` runs at
    the next tick with ``min_slack_s`` left (:attr:`forced`): memory is bounded
    even if a full collection outgrows the period. :meth:`stop` turns automatic
    collection back on.

    Why the fastest of the last three, and why twice the interval (session 9):
    budgeted by the last collection alone, one full collection slowed past
    about 4.2 ms (half a tick's slack, less ``min_slack_s``) by a loaded
    machine locked every later one out until forced, 5 minutes later; the
    garbage of those 5 minutes grew the 30-minute soak's process by 59.5 MB
    and made the forced collection long enough to be an overrun. A quiet
    4-minute soak's full collections take about 2.5 ms.

    Reference counting frees almost everything a tick allocates; the collector
    only finds cycles, so collecting young objects between ticks is enough.
    What a full collection scans is what was created after :meth:`start` and
    survived; modules imported after it (:meth:`late_imports`) are the usual
    bulk of that (an import inside a session: ``ahg bench loop`` lists them).
    """

    def __init__(
        self,
        *,
        young_threshold: int = 700,
        gen1_every_s: float = 1.0,
        full_every_s: float = 60.0,
        min_slack_s: float = 0.002,
        clock: Callable[[], float] = time.monotonic,
        timer: Callable[[], float] = time.perf_counter,
    ) -> None:
        self.young_threshold = young_threshold
        self.gen1_every_s = gen1_every_s
        self.full_every_s = full_every_s
        self.min_slack_s = min_slack_s
        self.clock = clock
        self.timer = timer
        self.collections = [0, 0, 0]
        self.last_s = [0.0, 0.0, 1.5 * min_slack_s]
        """How long the last collection of each generation took (s)."""
        self._recent: list[deque[float]] = [deque(maxlen=BUDGET_OF_LAST) for _ in range(3)]
        """The last :data:`BUDGET_OF_LAST` durations by generation (s); empty: budget by
        :attr:`last_s`."""
        self.deferred = [0, 0, 0]
        """Collections that were due but put off for lack of time, by generation."""
        self.unreachable = [0, 0, 0]
        """Unreachable objects the collections found, by generation (the cyclic garbage
        the process makes)."""
        self.forced = 0
        self._was_enabled = True
        self._last_gen1 = 0.0
        self._last_full = 0.0
        self._modules: frozenset[str] = frozenset()
        self.frozen = 0

    def start(self) -> TickGc:
        self._was_enabled = gc.isenabled()
        gc.collect()
        gc.freeze()
        self.frozen = gc.get_freeze_count()
        self._modules = frozenset(sys.modules)
        gc.disable()
        now = self.clock()
        self._last_gen1 = self._last_full = now
        return self

    def _fits(self, generation: int, slack_s: float) -> bool:
        recent = self._recent[generation]
        estimate = min(recent) if recent else self.last_s[generation]
        if slack_s >= self.min_slack_s + 2.0 * estimate:
            return True
        self.deferred[generation] += 1
        return False

    def _collect(self, generation: int) -> None:
        t0 = self.timer()
        self.unreachable[generation] += gc.collect(generation)
        took = self.timer() - t0
        self.last_s[generation] = took
        self._recent[generation].append(took)
        self.collections[generation] += 1

    def after_tick(self, slack_s: float) -> None:
        if slack_s < self.min_slack_s:
            return
        now = self.clock()
        if now - self._last_full >= self.full_every_s:
            overdue = now - self._last_full >= OVERDUE_AFTER * self.full_every_s
            if overdue or self._fits(2, slack_s):
                if overdue and not self._fits(2, slack_s):
                    self.forced += 1
                self._last_full = self._last_gen1 = now
                self._collect(2)
                return
        if now - self._last_gen1 >= self.gen1_every_s:
            if self._fits(1, slack_s):
                self._last_gen1 = now
                self._collect(1)
        elif gc.get_count()[0] >= self.young_threshold and self._fits(0, slack_s):
            self._collect(0)

    def late_imports(self) -> list[str]:
        """Modules imported since :meth:`start` (sorted): objects a full collection scans."""
        return sorted(set(sys.modules) - self._modules) if self._modules else []

    def counts(self) -> dict[str, Any]:
        """``collections``, ``deferred``, ``unreachable`` and ``last_ms`` by generation
        and ``forced``: the cheap part of :meth:`figures`."""
        return {
            "collections": list(self.collections),
            "deferred": list(self.deferred),
            "unreachable": list(self.unreachable),
            "last_ms": [round(1000.0 * t, 3) for t in self.last_s],
            "forced": self.forced,
        }

    def state_figures(self) -> dict[str, float]:
        """``gc_*`` for ``state.loop`` (its values are numbers): full collections run,
        put off and forced, the last one's duration (ms) and the unreachable objects
        all collections found."""
        return {
            "gc_full_collections": float(self.collections[2]),
            "gc_full_deferred": float(self.deferred[2]),
            "gc_full_forced": float(self.forced),
            "gc_full_last_ms": 1000.0 * self.last_s[2],
            "gc_unreachable": float(sum(self.unreachable)),
        }

    def figures(self) -> dict[str, Any]:
        """:meth:`counts` and ``late_imports`` (how many; the first ten in
        ``late_imports_first``)."""
        late = self.late_imports()
        return {
            **self.counts(),
            "late_imports": len(late),
            "late_imports_first": late[:10],
        }

    def stop(self) -> None:
        if self._was_enabled:
            gc.enable()
