"""Real-time scheduling of the loop's thread (controller.runtime.realtime) and its GIL interval.

Each test runs in a thread of its own, so pytest's main thread is never left real-time.
Where the machine does not permit SCHED_FIFO (not root, no CAP_SYS_NICE, no rtprio
limit) the tests check the fallback instead: normal scheduling, and why.
"""

import asyncio
import os
import sys
import threading

import pytest

from controller.runtime.realtime import (
    HELPER_PRIORITY,
    MAX_PRIORITY,
    SWITCH_INTERVAL_S,
    RealtimeThread,
    Scheduling,
)

linux = pytest.mark.skipif(not hasattr(os, "sched_getscheduler"), reason="Linux scheduling API")


def in_thread(fn):
    """Run ``fn()`` in a fresh thread and return what it returned (or raise what it raised)."""
    out = {}

    def body():
        try:
            out["value"] = fn()
        except BaseException as exc:  # re-raised below, in the test's thread
            out["error"] = exc

    t = threading.Thread(target=body)
    t.start()
    t.join(30.0)
    assert not t.is_alive(), "the thread did not finish"
    if "error" in out:
        raise out["error"]
    return out["value"]


def fifo_permitted() -> bool:
    def probe():
        with RealtimeThread(1, None) as scheduling:
            return scheduling.realtime

    return in_thread(probe)


def test_priority_zero_changes_nothing_but_the_switch_interval():
    before = sys.getswitchinterval()

    def body():
        policy = os.sched_getscheduler(0) if hasattr(os, "sched_getscheduler") else None
        with RealtimeThread(0) as scheduling:
            inside = (
                os.sched_getscheduler(0) if policy is not None else None,
                sys.getswitchinterval(),
            )
        return policy, scheduling, inside

    policy, scheduling, (policy_inside, interval_inside) = in_thread(body)
    assert scheduling == Scheduling("SCHED_OTHER", 0, pytest.approx(SWITCH_INTERVAL_S))
    assert scheduling.describe() == "SCHED_OTHER" and not scheduling.realtime
    assert policy_inside == policy
    assert interval_inside == pytest.approx(SWITCH_INTERVAL_S)
    assert sys.getswitchinterval() == before  # restored on the way out


@pytest.mark.parametrize("bad", [-1, MAX_PRIORITY + 1])
def test_priority_out_of_range_is_refused(bad):
    with pytest.raises(ValueError, match=r"realtime priority must be in \[0, 49\]"):
        RealtimeThread(bad)


@linux
def test_fifo_for_the_calling_thread_only_and_restored_after():
    def body():
        before = os.sched_getscheduler(0)
        with RealtimeThread(7) as scheduling:
            inside = os.sched_getscheduler(0) & ~getattr(os, "SCHED_RESET_ON_FORK", 0)
            priority = os.sched_getparam(0).sched_priority
            child = {}
            t = threading.Thread(target=lambda: child.update(policy=os.sched_getscheduler(0)))
            t.start()
            t.join(10.0)
        return before, scheduling, inside, priority, child["policy"], os.sched_getscheduler(0)

    before, scheduling, inside, priority, child_policy, after = in_thread(body)
    if scheduling.realtime:
        assert scheduling.describe() == "SCHED_FIFO 7"
        assert inside == os.SCHED_FIFO and priority == 7
        assert child_policy == os.SCHED_OTHER  # SCHED_RESET_ON_FORK: normal until adopted
    else:
        assert "SCHED_FIFO" in scheduling.detail
        assert scheduling.describe().startswith("SCHED_OTHER (")
        assert inside == before
    assert after == before


def _policy_of(thread: threading.Thread) -> tuple[int, int]:
    tid = thread.native_id
    policy = os.sched_getscheduler(tid) & ~getattr(os, "SCHED_RESET_ON_FORK", 0)
    return policy, os.sched_getparam(tid).sched_priority


@linux
def test_the_other_threads_run_real_time_below_the_loop_and_are_restored_after():
    release = threading.Event()
    started = threading.Event()
    before_loop = threading.Thread(target=release.wait, args=(30.0,), daemon=True)
    before_loop.start()

    def body():
        rt = RealtimeThread(10)
        with rt as scheduling:
            existing = _policy_of(before_loop)
            later = threading.Thread(target=lambda: (started.set(), release.wait(30.0)))
            later.start()
            started.wait(10.0)
            not_yet = _policy_of(later)
            count = rt.adopt_threads()
            again = rt.adopt_threads()
            adopted = _policy_of(later)
        after = (_policy_of(before_loop), _policy_of(later))
        release.set()
        later.join(10.0)
        return scheduling, existing, not_yet, count, again, adopted, after

    normal = (os.SCHED_OTHER, 0)
    scheduling, existing, not_yet, count, again, adopted, after = in_thread(body)
    if scheduling.realtime:
        helper = (os.SCHED_FIFO, HELPER_PRIORITY)
        assert existing == helper  # adopted on entry
        assert not_yet == normal  # started from the loop: SCHED_RESET_ON_FORK
        assert count >= 1 and again == 0 and adopted == helper
    else:
        assert existing == not_yet == adopted == normal and count == again == 0
    assert after == (normal, normal)  # as they were before


@linux
def test_controller_run_reports_its_scheduling_in_state():
    from controller.core.city import load_city
    from controller.core.room import load_room
    from controller.runtime.lab import simulated_controller
    from controller.sim.session import SessionConfig

    controller, lab = simulated_controller(
        SessionConfig(), room=load_room("lab-4x4"), city=load_city("city")
    )
    controller.realtime_priority = 5
    controller.switch_interval_s = 0.001
    seen = {}

    def body():
        async def main():
            stop = asyncio.Event()

            def sink(out, snap):
                seen.setdefault("policy", os.sched_getscheduler(0))
                seen["interval"] = sys.getswitchinterval()
                if controller.loop_stats.ticks >= 5:
                    stop.set()

            controller.sinks.append(sink)
            await asyncio.wait_for(controller.run(stop), 20.0)

        asyncio.run(main())
        return os.sched_getscheduler(0)

    expected = "SCHED_FIFO 5" if fifo_permitted() else None
    after = in_thread(body)
    lab.close()
    loop = controller.snapshot().loop
    assert seen["interval"] == pytest.approx(0.001)
    if expected is not None:
        assert controller.scheduling.describe() == expected
        assert loop["realtime_priority"] == 5
        assert seen["policy"] & ~getattr(os, "SCHED_RESET_ON_FORK", 0) == os.SCHED_FIFO
    else:
        assert controller.scheduling.describe().startswith("SCHED_OTHER (SCHED_FIFO not")
        assert loop["realtime_priority"] == 0
    assert after == os.SCHED_OTHER  # the thread is normal again once run returns
    assert sys.getswitchinterval() != pytest.approx(0.001)


@linux
def test_without_the_privilege_the_loop_runs_normally_and_says_why(monkeypatch):
    from controller.runtime import realtime

    def refuse(*_args):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(realtime.os, "sched_setscheduler", refuse)

    def body():
        before = os.sched_getscheduler(0)
        with RealtimeThread(10) as scheduling:
            inside = os.sched_getscheduler(0)
        return before, scheduling, inside

    before, scheduling, inside = in_thread(body)
    assert inside == before
    assert not scheduling.realtime and scheduling.priority == 0
    assert scheduling.describe() == (
        "SCHED_OTHER (SCHED_FIFO not permitted: run as root, grant CAP_SYS_NICE or an rtprio limit)"
    )
