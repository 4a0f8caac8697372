import asyncio
import bisect
import math
import random
import selectors

import pytest

from controller.runtime.loop import LoopStats, run_fixed_rate
from tests.waiting import AsyncSignal


class VirtualClock:
    """A clock that only advances when the runner sleeps or a tick 'works'."""

    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now

    async def sleep(self, seconds):
        self.now += max(0.0, seconds)
        await asyncio.sleep(0)


async def test_ticks_on_absolute_deadlines_without_drift():
    clock = VirtualClock()
    starts = []

    def tick(now):
        starts.append(now)
        clock.now += 0.004  # each tick works 4 ms of an 11.1 ms period

    stats = await run_fixed_rate(tick, 90.0, clock=clock, sleep=clock.sleep, max_ticks=900)
    assert stats.ticks == 900
    assert stats.overruns == 0
    # Tick k starts exactly at t0 + k / 90: no accumulated drift after 10 s.
    assert starts[-1] - starts[0] == pytest.approx(899 / 90, abs=1e-9)


async def test_overruns_are_counted_and_missed_deadlines_skipped():
    clock = VirtualClock()
    count = 0

    def tick(now):
        nonlocal count
        count += 1
        clock.now += 0.030 if count == 10 else 0.001  # one 30 ms tick

    stats = LoopStats(90.0)
    await run_fixed_rate(tick, 90.0, stats=stats, clock=clock, sleep=clock.sleep, max_ticks=50)
    assert stats.overruns == 1
    # 30 ms spans two deadlines: the older is skipped, the newer runs late once.
    assert stats.skipped_deadlines == 1
    assert stats.max_tick_s == pytest.approx(0.030)


async def test_stop_event_ends_the_loop():
    clock = VirtualClock()
    stop = asyncio.Event()

    def tick(now):
        if now - 100.0 > 0.5:
            stop.set()

    stats = await run_fixed_rate(tick, 90.0, clock=clock, sleep=clock.sleep, stop=stop)
    assert 45 <= stats.ticks <= 47


async def test_rejects_bad_rate():
    with pytest.raises(ValueError, match="rate_hz"):
        await run_fixed_rate(lambda now: None, 0.0, max_ticks=1)


async def test_overruns_in_the_first_second_are_warmup():
    clock = VirtualClock()
    count = 0

    def tick(now):
        nonlocal count
        count += 1
        clock.now += 0.030 if count in (5, 200) else 0.001  # one slow tick at 0.05 s, one at 2.2 s

    stats = LoopStats(90.0)
    await run_fixed_rate(tick, 90.0, stats=stats, clock=clock, sleep=clock.sleep, max_ticks=300)
    assert stats.overruns == 2
    assert stats.overruns_after_warmup == 1


def test_whole_run_jitter_histogram():
    stats = LoopStats(90.0, window=10)
    for _ in range(990):
        stats.record_error(0.0001)  # 0.1 ms: the third 50 µs bin
    for _ in range(10):
        stats.record_error(-0.0042)  # 4.2 ms early or late counts the same
    assert sum(stats.error_histogram) == 1000
    assert len(stats.period_errors_s) == 10
    assert stats.jitter_p99_total_ms() == pytest.approx(0.15)
    stats.record_error(1.0)  # beyond the last bin: the overflow bin
    assert stats.error_histogram[-1] == 1
    assert LoopStats(90.0).jitter_p99_total_ms() == 0.0


class EpollLikeClock(VirtualClock):
    """Async sleeps wake late like asyncio's epoll: the timeout is rounded up to whole ms."""

    def __init__(self):
        super().__init__()
        self.awaited = []
        self.blocked = []

    async def sleep(self, seconds):
        self.awaited.append(seconds)
        self.now += math.ceil(max(0.0, seconds) * 1000.0 - 1e-9) / 1000.0 + 0.00005
        await asyncio.sleep(0)

    def final_wait(self, seconds):
        self.blocked.append(seconds)
        self.now += seconds


async def test_final_wait_lands_on_the_deadline_despite_a_late_await():
    late = EpollLikeClock()
    plain = await run_fixed_rate(
        lambda now: None, 90.0, clock=late, sleep=late.sleep, max_ticks=200
    )
    assert max(abs(e) for e in plain.period_errors_s) > 0.0005  # the problem being fixed

    clock = EpollLikeClock()
    stats = await run_fixed_rate(
        lambda now: None,
        90.0,
        clock=clock,
        sleep=clock.sleep,
        max_ticks=200,
        wake_early_s=0.002,
        final_wait=clock.final_wait,
    )
    assert stats.overruns == 0
    assert max(abs(e) for e in stats.period_errors_s[1:]) < 1e-9  # the first tick is 'late'
    # The await stops 2 ms short of each deadline and the block covers at most that.
    assert all(0.0 <= b <= 0.002 for b in clock.blocked)
    assert len(clock.blocked) >= 150
    assert all(a == pytest.approx(1 / 90 - 0.002) for a in clock.awaited[2:])


async def test_wake_early_must_be_shorter_than_the_period():
    with pytest.raises(ValueError, match="wake_early_s"):
        await run_fixed_rate(lambda now: None, 90.0, max_ticks=1, wake_early_s=0.02)


async def test_after_runs_outside_the_tick_with_the_slack_and_counts_toward_overruns():
    clock = VirtualClock()
    slacks = []

    def tick(now):
        clock.now += 0.002  # 2 ms of the 11.1 ms period

    def after(slack_s):
        slacks.append(slack_s)
        clock.now += 0.003 if len(slacks) < 20 else 0.015  # the 20th overruns

    stats = LoopStats(90.0)
    await run_fixed_rate(
        tick, 90.0, stats=stats, clock=clock, sleep=clock.sleep, max_ticks=20, after=after
    )
    assert len(slacks) == 20
    assert slacks[0] == pytest.approx(1 / 90 - 0.002)
    # The tick's own duration excludes the work after it; the overrun still counts.
    assert stats.max_tick_s == pytest.approx(0.002)
    assert max(stats.after_durations_s) == pytest.approx(0.015)
    assert stats.overruns == 1


def test_tick_gc_collects_between_ticks_only():
    import gc

    from controller.runtime.loop import GcMonitor, TickGc

    stats = LoopStats(90.0)
    monitor = GcMonitor(stats).install()
    t = {"now": 0.0}
    policy = TickGc(young_threshold=50, gen1_every_s=1.0, full_every_s=5.0, clock=lambda: t["now"])
    was_enabled = gc.isenabled()
    try:
        policy.start()
        assert not gc.isenabled()
        for i in range(90 * 6):  # six seconds of ticks that each make cyclic garbage
            t["now"] = i / 90
            stats.in_tick = True
            for _ in range(20):
                a: list[object] = []
                a.append(a)
            stats.in_tick = False
            policy.after_tick(0.008)
        policy.after_tick(0.0001)  # no time left: nothing is collected
    finally:
        policy.stop()
        monitor.remove()
    assert gc.isenabled() == was_enabled
    assert policy.collections[0] > 0 and policy.collections[1] >= 4
    assert policy.collections[2] >= 1
    # 20 self-referencing lists a tick, for six seconds: all found by the collections.
    assert sum(policy.unreachable) >= 20 * 90 * 6 - 20 * 60
    assert policy.counts() == {
        "collections": policy.collections,
        "deferred": policy.deferred,
        "unreachable": policy.unreachable,
        "last_ms": [round(1000.0 * t, 3) for t in policy.last_s],
        "forced": policy.forced,
    }
    assert policy.state_figures() == {
        "gc_full_collections": float(policy.collections[2]),
        "gc_full_deferred": float(policy.deferred[2]),
        "gc_full_forced": float(policy.forced),
        "gc_full_last_ms": pytest.approx(1000.0 * policy.last_s[2]),
        "gc_unreachable": float(sum(policy.unreachable)),
    }
    figures = monitor.figures()
    assert sum(figures["in_tick"][f"gen{g}_count"] for g in range(3)) == 0
    assert sum(figures["outside"][f"gen{g}_count"] for g in range(3)) >= sum(policy.collections)


def test_tick_gc_budgets_each_collection_by_its_last_duration():
    import gc

    from controller.runtime.loop import TickGc

    t = {"now": 0.0, "perf": 0.0, "took": 0.0}

    def timer():  # each collection "takes" t["took"] seconds
        t["perf"] += t["took"]
        return t["perf"]

    policy = TickGc(
        gen1_every_s=1.0,
        full_every_s=1000.0,
        min_slack_s=0.002,
        clock=lambda: t["now"],
        timer=timer,
    )
    try:
        policy.start()
        t["now"], t["took"] = 1.0, 0.004  # a generation-1 collection that took 4 ms
        policy.after_tick(0.008)
        assert policy.collections[1] == 1 and policy.last_s[1] == pytest.approx(0.004)
        t["now"] = 2.0  # due again: needs 2 ms + 2 x 4 ms = 10 ms
        policy.after_tick(0.009)
        assert policy.collections[1] == 1 and policy.deferred[1] == 1
        policy.after_tick(0.0101)
        assert policy.collections[1] == 2
    finally:
        policy.stop()
    assert gc.isenabled()


def test_tick_gc_forces_a_full_collection_that_never_fits():
    from controller.runtime.loop import OVERDUE_AFTER, TickGc

    t = {"now": 0.0}
    policy = TickGc(full_every_s=10.0, min_slack_s=0.002, clock=lambda: t["now"])
    try:
        policy.start()
        policy.last_s[2] = 0.050  # a full collection longer than a period
        for second in range(1, int(10 * OVERDUE_AFTER)):
            t["now"] = float(second)
            policy.after_tick(0.009)
        assert policy.collections[2] == 0 and policy.deferred[2] > 0
        t["now"] = 10.0 * OVERDUE_AFTER  # that many intervals without one: it runs anyway
        policy.after_tick(0.009)
        assert policy.collections[2] == 1 and policy.forced == 1
    finally:
        policy.stop()


def test_tick_gc_one_slow_collection_does_not_lock_out_the_next():
    from controller.runtime.loop import TickGc

    t = {"now": 0.0, "perf": 0.0, "took": 0.0}

    def timer():
        t["perf"] += t["took"]
        return t["perf"]

    policy = TickGc(full_every_s=10.0, min_slack_s=0.002, clock=lambda: t["now"], timer=timer)
    try:
        policy.start()
        for k, took in enumerate((0.0025, 0.006)):  # a usual full collection, then a slow one
            t["now"], t["took"] = 10.0 * (k + 1), took
            policy.after_tick(0.009)
        assert policy.collections[2] == 2 and policy.last_s[2] == pytest.approx(0.006)
        # Budgeted by the last alone it would need 2 + 12 ms; by the faster of the last
        # ones, 2 + 5 ms: the next fits in the 9 ms a tick leaves.
        t["now"], t["took"] = 30.0, 0.0025
        policy.after_tick(0.009)
        assert policy.collections[2] == 3 and policy.forced == 0 and policy.deferred[2] == 0
    finally:
        policy.stop()


def test_tick_gc_lists_modules_imported_after_its_start():
    import sys
    import types

    from controller.runtime.loop import TickGc

    policy = TickGc().start()
    try:
        sys.modules["_ahg_late_import_probe"] = types.ModuleType("_ahg_late_import_probe")
        assert "_ahg_late_import_probe" in policy.late_imports()
        assert policy.figures()["late_imports"] >= 1
    finally:
        del sys.modules["_ahg_late_import_probe"]
        policy.stop()


async def test_paced_loop_stops_at_once_while_waiting():
    """``stop`` ends a paced wait (the next deadline, or the burst guard after a woken tick)
    at once, not a period later: with a 100 s period the loop would otherwise hang."""
    from controller.runtime.loop import run_paced

    for wake_once in (False, True):
        wake = asyncio.Event()
        stop = asyncio.Event()
        ticks = []
        ticked = AsyncSignal()

        def tick(now_s, ticks=ticks, ticked=ticked):
            ticks.append(now_s)
            ticked.notify()

        task = asyncio.create_task(run_paced(tick, 0.01, wake, stop=stop))
        await ticked.wait(lambda ticks=ticks: ticks, what="the first tick")
        if wake_once:  # a woken tick: the loop then sits in the 50 s burst guard
            wake.set()
            await ticked.wait(lambda ticks=ticks: len(ticks) >= 2, what="the woken tick")
        stop.set()
        stats = await asyncio.wait_for(task, 10.0)
        assert stats.ticks == len(ticks) == (2 if wake_once else 1)


class _JumpingSelector(selectors.DefaultSelector):
    """Polls without blocking and, when nothing is ready, jumps the loop's clock over the
    timeout instead of waiting it out."""

    loop: "VirtualTimeLoop"

    def select(self, timeout=None):
        events = super().select(0)
        if not events:
            if timeout is None:
                raise RuntimeError("the virtual loop would wait forever")
            self.loop.virtual_s += max(0.0, timeout)
        return events


class VirtualTimeLoop(asyncio.SelectorEventLoop):
    """An event loop on a virtual clock: timers fire in order at their exact times and no
    time passes in between, so a test of the paced loop asserts times exactly."""

    def __init__(self):
        self.virtual_s = 100.0
        selector = _JumpingSelector()
        selector.loop = self
        super().__init__(selector)

    def time(self):
        return self.virtual_s


def _paced(poses_s: dict[str, list[float]], seconds: float, rate_hz: float = 90.0):
    """Run :func:`run_paced` for ``seconds`` of virtual time with each user's poses arriving
    at the given times; returns the ticks as (time, each user's newest pose time)."""
    from controller.runtime.loop import run_paced

    loop = VirtualTimeLoop()

    async def main():
        wake = asyncio.Event()
        stop = asyncio.Event()
        newest: dict[str, float] = {}
        ticks: list[tuple[float, dict[str, float]]] = []
        t0 = loop.time()

        def pose(user, t_s):
            newest[user] = t_s
            wake.set()

        for user, times in poses_s.items():
            for t_s in times:
                loop.call_at(t0 + t_s, pose, user, t_s)
        loop.call_at(t0 + seconds, stop.set)
        await run_paced(
            lambda now: ticks.append((now - t0, dict(newest))),
            rate_hz,
            wake,
            clock=loop.time,
            stop=stop,
        )
        return ticks

    try:
        return loop.run_until_complete(main())
    finally:
        loop.close()


def _tracker(rate_hz, offset_s, seconds, jitter_s, seed):
    rng = random.Random(seed)
    n = int((seconds - offset_s) * rate_hz)
    return [offset_s + k / rate_hz + rng.uniform(-jitter_s, jitter_s) for k in range(1, n)]


def test_paced_loop_ticks_at_most_rate_hz_with_trackers_out_of_step():
    """Three users' 90 Hz trackers a third of a period out of step wake the loop 270 times
    a second; it ticks at 90 Hz at most (at most 90 W + 2 ticks in any W seconds; the old
    half-period burst guard let it tick 135 times a second), each tick takes the newest
    pose of every user, and no pose waits more than a period for its tick."""
    rate_hz, seconds = 90.0, 10.0
    period = 1.0 / rate_hz
    poses = {
        f"u{k + 1}": _tracker(rate_hz, k * period / 3, seconds, 0.001, seed=k) for k in range(3)
    }
    ticks = _paced(poses, seconds, rate_hz)
    times = [t for t, _ in ticks]
    assert len(times) <= rate_hz * seconds + 2
    assert len(times) >= 0.95 * rate_hz * seconds
    for window_s in (period, 0.1, 1.0):
        for i, start in enumerate(times):
            inside = bisect.bisect_right(times, start + window_s - 1e-12) - i
            assert inside <= rate_hz * window_s + 2
    for user, arrivals in poses.items():
        for t_s in arrivals[:-2]:
            k = bisect.bisect_left(times, t_s)
            assert times[k] - t_s <= period + 1e-9, f"{user}'s pose at {t_s} waited too long"
            assert ticks[k][1][user] >= t_s  # that tick took this pose or a newer one


def test_paced_loop_ticks_on_each_pose_of_a_single_tracker():
    """One user's 90 Hz tracker with 2.5 ms of jitter either way: every pose starts its own
    tick the moment it arrives (pose-to-tick 0 on the virtual clock) and no deadline tick
    comes between them."""
    rate_hz, seconds = 90.0, 10.0
    arrivals = _tracker(rate_hz, 0.0, seconds, 0.0025, seed=7)
    ticks = _paced({"u1": arrivals}, seconds, rate_hz)
    times = [t for t, _ in ticks]
    assert times[0] == 0.0  # the first tick runs at once, before any pose
    assert times[1:] == pytest.approx(arrivals, abs=1e-9)
