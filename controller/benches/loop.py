"""``ahg bench loop``: the demo's 90 Hz loop with and without browsers on its console.

Runs what ``ahg demo`` runs (simulated participant, dog, robot, the
controller loop in this process's asyncio loop, every session recorded
unless ``--no-record``) with its console as a separate process on the
local socket (``ahg console --local``), and measures, after ``--warmup-s``:

1. ``--baseline-seconds`` with no browser connected;
2. ``--seconds`` with ``--clients`` headless Chromium windows connected to
   the console (Playwright in a child process, niced by ``--browser-nice``
   and pinned by ``--browser-cpus``).

``--legacy`` measures the loop as it was before the console had its own
process: the console in this process (viser's threads and its render
thread), the sinks (MQTT-message JSON, recording) inside the tick and the
garbage collector left to run whenever it likes.

Figures per phase:

- ``period_jitter_ms_p99``: 99th percentile of |tick start - deadline|;
- ``overruns``: ticks whose work ended after the next deadline;
- ``console_cpu_pct``: CPU of the console in % of one core: the console
  process (its whole tree) or, with ``--legacy``, every thread of this
  process but the loop's;
- ``tick_ms_p99``: the tick itself (sample, step, robot command, snapshot);
  ``after_ms_p99``: the work after it (sinks, garbage collection);
- ``cpu_steal_pct``: CPU time the hypervisor withheld from this (virtual)
  machine during the phase, in % of one CPU (``/proc/stat``; absent where
  there is no such figure): late ticks while it is high are the host's, not
  the loop's.

The loop runs as ``ahg demo`` runs it: its thread under ``SCHED_FIFO`` where
permitted (``--realtime-priority``, 0: normally scheduled) and a 0.5 ms GIL
switch interval (``--switch-interval-ms``, 0: the interpreter's 5 ms);
``scheduling`` says what was granted (docs/architecture.md, "Loop timing").

Whole run: ``gc`` (collections inside / outside ticks, by generation, with
the longest pause), ``gc_policy`` (what ``TickGc`` ran, put off and how long
each generation last took; modules imported after its start-up freeze) and
``sinks_us`` (mean and longest call of each sink: the bridge's JSON encoding,
the recorder, the simulated lab). The
top-level keys are the with-browsers phase; ``no_browser`` the baseline.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import dataclasses
import json
import math
import os
import subprocess
import sys
import time
from typing import Any

from controller.commands.arguments import (
    add_realtime_option,
    apply_realtime_option,
    nonneg_float,
    nonneg_int,
    positive_float,
    render_hz,
)
from controller.commands.sim import add_session_options, config_from_args
from controller.runtime.loop import LoopStats

CLK_TCK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = sub.add_parser(
        "loop",
        help="90 Hz loop jitter, overruns and console CPU with headless browsers connected (JSON)",
    )
    add_session_options(parser)
    parser.set_defaults(task="explore", duration_s=7200.0)
    parser.add_argument("--clients", type=nonneg_int, default=3, help="browsers (default 3)")
    parser.add_argument(
        "--seconds",
        type=positive_float,
        default=60.0,
        help="measured seconds with the browsers connected (default 60)",
    )
    parser.add_argument(
        "--baseline-seconds",
        type=positive_float,
        default=None,
        help="measured seconds without browsers (default: --seconds)",
    )
    parser.add_argument("--warmup-s", type=nonneg_float, default=3.0)
    parser.add_argument(
        "--settle-s",
        type=nonneg_float,
        default=5.0,
        help="wait after the browsers connect before measuring (default 5)",
    )
    parser.add_argument("--render-hz", type=render_hz, default=20.0)
    parser.add_argument(
        "--browser-nice",
        type=nonneg_int,
        default=10,
        help="niceness of the browser process (default 10; 0: none)",
    )
    parser.add_argument(
        "--browser-cpus",
        default="last",
        help="CPUs the browser process may use: 'last' (default: the last "
        "CPU, when there are two or more), 'all', or a list such as 2,3",
    )
    parser.add_argument("--viewport", default="1280x800")
    parser.add_argument(
        "--legacy",
        action="store_true",
        help="the loop as before: console threads in this process, sinks in the tick, "
        "automatic garbage collection (the 'before' figures)",
    )
    parser.add_argument("--no-record", action="store_true", help="do not record the session")
    add_realtime_option(parser)
    parser.add_argument(
        "--switch-interval-ms",
        type=nonneg_float,
        default=None,
        help="GIL switch interval while the loop runs (default: ahg demo's, "
        "controller.runtime.realtime.SWITCH_INTERVAL_S; 0: the interpreter's 5 ms)",
    )
    parser.add_argument("--json", action="store_true", help="accepted; output is always JSON")
    parser.set_defaults(func=run)


def _thread_cpu_s() -> dict[int, float]:
    """CPU seconds (user + system) of each thread of this process, by native id."""
    result: dict[int, float] = {}
    for tid in os.listdir("/proc/self/task"):
        try:
            with open(f"/proc/self/task/{tid}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        result[int(tid)] = (int(fields[11]) + int(fields[12])) / CLK_TCK
    return result


def _tree_cpu_s(pid: int) -> float:
    """CPU seconds of a process and all its descendants (the browsers)."""
    children: dict[int, list[int]] = {}
    stats: dict[int, float] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        children.setdefault(int(fields[1]), []).append(int(entry))
        stats[int(entry)] = (int(fields[11]) + int(fields[12])) / CLK_TCK
    total, todo = 0.0, [pid]
    while todo:
        p = todo.pop()
        total += stats.get(p, 0.0)
        todo.extend(children.get(p, []))
    return total


def _p(sorted_values: list[float], q: float) -> float:
    if not sorted_values:
        return math.nan
    return sorted_values[min(len(sorted_values) - 1, max(0, math.ceil(q * len(sorted_values)) - 1))]


@dataclasses.dataclass
class _Mark:
    t: float
    tick: int
    overruns: int
    threads: dict[int, float]
    browsers_s: float = 0.0
    console_s: float = 0.0
    steal_s: float = math.nan


def steal_s(proc_stat: str) -> float:
    """CPU seconds stolen from this machine by its hypervisor, all CPUs together: the
    ``steal`` column (the 8th value) of ``/proc/stat``'s ``cpu`` line; nan when absent.

    On a virtual machine a vCPU that wants to run but is not given a host CPU counts
    here; neither ``SCHED_FIFO`` nor ``nice`` inside the guest can win that time back,
    so a phase with steal explains late ticks that the loop itself did not cause."""
    for line in proc_stat.splitlines():
        fields = line.split()
        if fields and fields[0] == "cpu":
            return int(fields[8]) / CLK_TCK if len(fields) > 8 else math.nan
    return math.nan


def _read_steal_s() -> float:
    try:
        with open("/proc/stat") as f:
            return steal_s(f.read())
    except OSError:
        return math.nan


class _Phase:
    """One measured phase. The CPU figures read ``/proc`` (every process, for the
    browsers' tree: milliseconds on a busy machine), so :meth:`begin` and
    :meth:`finish` read them in a worker thread, not in the loop's."""

    def __init__(
        self, stats: LoopStats, browsers_pid: int | None = None, console_pid: int | None = None
    ) -> None:
        self.stats = stats
        self.browsers_pid = browsers_pid
        self.console_pid = console_pid
        self.start = _Mark(0.0, 0, 0, {})

    @classmethod
    async def begin(
        cls, stats: LoopStats, browsers_pid: int | None = None, console_pid: int | None = None
    ) -> _Phase:
        phase = cls(stats, browsers_pid, console_pid)
        phase.start = await phase._mark()
        return phase

    async def _mark(self) -> _Mark:
        cpu = await asyncio.to_thread(self._cpu)
        return _Mark(time.monotonic(), self.stats.ticks, self.stats.overruns, *cpu)

    def _cpu(self) -> tuple[dict[int, float], float, float, float]:
        return (
            _thread_cpu_s(),
            _tree_cpu_s(self.browsers_pid) if self.browsers_pid else 0.0,
            _tree_cpu_s(self.console_pid) if self.console_pid else 0.0,
            _read_steal_s(),
        )

    async def finish(self) -> dict[str, Any]:
        end = await self._mark()
        wall = end.t - self.start.t
        n = end.tick - self.start.tick
        errors = sorted(
            abs(e) * 1000.0 for e in self.stats.period_errors_s[self.start.tick : end.tick]
        )
        ticks_ms = sorted(
            1000.0 * d for d in self.stats.tick_durations_s[self.start.tick : end.tick]
        )
        after_ms = sorted(
            1000.0 * d for d in self.stats.after_durations_s[self.start.tick : end.tick]
        )
        main_tid = os.getpid()
        others = sum(
            end.threads.get(t, 0.0) - self.start.threads.get(t, 0.0)
            for t in end.threads
            if t != main_tid
        )
        loop_cpu = end.threads.get(main_tid, 0.0) - self.start.threads.get(main_tid, 0.0)
        console_s = end.console_s - self.start.console_s if self.console_pid else others
        result = {
            "period_jitter_ms_p99": round(_p(errors, 0.99), 3),
            "overruns": end.overruns - self.start.overruns,
            "console_cpu_pct": round(100.0 * console_s / wall, 2),
            "period_jitter_ms_p50": round(_p(errors, 0.50), 3),
            "period_jitter_ms_max": round(errors[-1], 3) if errors else None,
            "tick_ms_p50": round(_p(ticks_ms, 0.50), 3),
            "tick_ms_p99": round(_p(ticks_ms, 0.99), 3),
            "after_ms_p99": round(_p(after_ms, 0.99), 3),
            "ticks": n,
            "measured_rate_hz": round(n / wall, 2),
            "loop_thread_cpu_pct": round(100.0 * loop_cpu / wall, 2),
            "controller_other_threads_cpu_pct": round(100.0 * others / wall, 2),
            "seconds": round(wall, 1),
        }
        stolen = end.steal_s - self.start.steal_s
        if math.isfinite(stolen):  # % of one CPU, as the other CPU figures
            result["cpu_steal_pct"] = round(100.0 * stolen / wall, 2)
        if self.browsers_pid:
            result["browsers_cpu_pct"] = round(
                100.0 * (end.browsers_s - self.start.browsers_s) / wall, 1
            )
        return result


def run(args: argparse.Namespace) -> int:
    import tempfile

    from controller.ports.control import Command
    from controller.runtime.lab import simulated_controller

    baseline_s = args.seconds if args.baseline_seconds is None else args.baseline_seconds
    config = config_from_args(args)
    controller, lab = simulated_controller(config)
    ticks_expected = round((args.warmup_s + baseline_s + args.seconds + 300.0) * 90.0)
    controller.loop_stats = LoopStats(controller.rate_hz, window=ticks_expected)
    controller.quiet_gc = not args.legacy
    controller.sinks_after_tick = not args.legacy
    if not args.legacy:
        apply_realtime_option(controller, args)
    result: dict[str, Any] = {}
    tmp = tempfile.TemporaryDirectory(prefix="ahg-bench-loop-")
    recorder = None
    if not args.no_record:
        from controller.runtime.session_recorder import ControllerRecorder

        recorder = ControllerRecorder(
            tmp.name, room=lab.room, city=lab.city.name, source="demo"
        ).attach(controller)

    async def bench() -> None:
        stop = asyncio.Event()
        with contextlib.ExitStack() as stack:
            local: Any = None
            child: Any = None
            console: Any = None
            if args.legacy:
                from console import serve

                console = stack.enter_context(
                    serve(controller, "127.0.0.1", 0, render_hz=args.render_hz)
                )
                url = console.url
            else:
                from controller.commands.console import ConsoleProcess
                from controller.io.bridge import ControllerBridge
                from controller.io.local_bus import LocalBusServer

                local = LocalBusServer.private("bench")
                ControllerBridge(controller, local, "bench").attach()
            loop_task = asyncio.create_task(
                _run_loop(controller, local, stop), name="controller-loop"
            )
            try:
                if not args.legacy:
                    child = ConsoleProcess(
                        local.path, "bench", port=0, render_hz=args.render_hz, out=sys.stderr
                    )
                    await asyncio.to_thread(child.start)
                    url = child.url
                controller.submit(
                    Command(
                        "session",
                        {"action": "start", "participant": "bench", "condition": args.condition},
                        who="bench",
                    )
                )
                await asyncio.sleep(args.warmup_s)
                console_pid = None if child is None else child.pid
                phase = await _Phase.begin(controller.loop_stats, console_pid=console_pid)
                await asyncio.sleep(baseline_s)
                result["no_browser"] = await phase.finish()
                browsers = await _start_browsers(url, args)
                try:
                    await asyncio.sleep(args.settle_s)
                    phase = await _Phase.begin(
                        controller.loop_stats, browsers.pid, console_pid=console_pid
                    )
                    await asyncio.sleep(args.seconds)
                    with_browsers = await phase.finish()
                    if console is not None:
                        with_browsers["clients_connected"] = len(console.server.get_clients())
                    else:
                        with_browsers["clients_connected"] = args.clients  # "ready" said so
                finally:
                    if browsers.stdin is not None:
                        browsers.stdin.close()
                    try:
                        await asyncio.wait_for(asyncio.to_thread(browsers.wait), 20.0)
                    except TimeoutError:
                        browsers.kill()
                result.update(with_browsers)
            finally:
                if child is not None:
                    await asyncio.to_thread(child.stop)
                stop.set()
                await loop_task

    try:
        asyncio.run(bench())
    finally:
        lab.close()
        if recorder is not None:
            recorder.close()
        tmp.cleanup()
    ordered = {k: result.pop(k) for k in ("period_jitter_ms_p99", "overruns", "console_cpu_pct")}
    ordered["console_cpu_basis"] = (
        "this process's threads but the loop's (viser, render): % of one core"
        if args.legacy
        else "the console process and its children: % of one core"
    )
    ordered["no_browser"] = result.pop("no_browser")
    ordered.update(
        architecture="legacy: console threads in the controller process, sinks in the "
        "tick, automatic GC"
        if args.legacy
        else "console process on the local socket, sinks after the tick, GC between ticks",
        recording=not args.no_record,
        rate_hz=controller.rate_hz,
        clients=args.clients,
        render_hz=args.render_hz,
        browser_nice=args.browser_nice,
        viewport=args.viewport,
        browser_cpus=sorted(_browser_cpus(args.browser_cpus) or []) or "all",
        wake_early_ms=controller.wake_early_s * 1000.0,
        scheduling=controller.scheduling.describe(),
        switch_interval_ms=round(controller.scheduling.switch_interval_s * 1000.0, 3),
        cpus=os.cpu_count(),
        load_average=[round(x, 2) for x in os.getloadavg()],
        gc=controller.gc_monitor.figures(),
        gc_policy=controller.tick_gc_figures,
        sinks_us={
            name: {"mean": round(1e6 * total / max(1.0, n), 1), "max": round(1e6 * longest, 1)}
            for name, (n, total, longest) in controller.sink_seconds.items()
        },
    )
    ordered.update(result)
    print(json.dumps(ordered))
    return 0


async def _run_loop(controller: Any, local: Any, stop: asyncio.Event) -> None:
    if local is None:
        await controller.run(stop)
        return
    from controller.io.bridge import run_live

    await run_live(controller, local, stop)


def _browser_cpus(spec: str) -> set[int] | None:
    cpus = sorted(os.sched_getaffinity(0))
    if spec == "all" or (spec == "last" and len(cpus) < 2):
        return None
    if spec == "last":
        return {cpus[-1]}
    return {int(c) for c in spec.split(",")}


async def _start_browsers(url: str, args: argparse.Namespace) -> subprocess.Popen[str]:
    nice = args.browser_nice
    cpus = _browser_cpus(args.browser_cpus)

    # The child lowers its own priority and pins itself (no preexec_fn: this process has threads).
    command = [
        sys.executable,
        "-m",
        "controller.benches.browsers",
        url,
        str(args.clients),
        "--viewport",
        args.viewport,
        "--nice",
        str(nice),
    ]
    if cpus:
        command += ["--cpus", ",".join(str(c) for c in sorted(cpus))]
    proc = subprocess.Popen(command, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    line = await asyncio.wait_for(asyncio.to_thread(proc.stdout.readline), 180.0)
    if line.strip() != "ready":
        proc.kill()
        raise RuntimeError(f"browsers failed to start (said {line!r})")
    return proc
