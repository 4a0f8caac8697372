"""``ahg bench core``: the pure step with the simulated participant.

Figures:
- ``step_us_p50`` / ``step_us_p99``: wall time of one simulated tick
  (participant update + ``step`` + metrics), over ``--timed-s`` of session;
- ``step_cpu_us_p50`` / ``step_cpu_us_p99``: the same ticks' CPU time on this
  thread (``time.thread_time_ns``). On a shared machine the wall figures
  include time the process waited for a core; the CPU figures do not, so
  compare these before and after a change;
- ``sim_speed_x``: simulated seconds per wall second over a ``--hour-s``
  (default one hour) explore session on one core, timed as a whole;
  ``sim_speed_x_cpu`` the same per CPU second of this thread;
- ``compiled``: whether the mypyc-compiled core ran (``pure_reason`` says why
  not; ``AHG_PURE=1`` forces the pure one; docs/architecture.md); ``sim``: the
  same two for the simulator (``controller.sim.build_info()``);
- ``distract_goal_us_p50`` / ``_p99``: the dog's distract-goal selection
  (paper fig. 4: snap search plus trimesh ray queries) against the shipped
  city, for users at random walkable places, headings and room positions.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

from controller.commands.arguments import positive_float
from controller.commands.sim import add_session_options, config_from_args
from controller.core.metrics import percentile
from controller.sim.session import SessionConfig, SimSession


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = sub.add_parser("core", help="step time and simulation speed (JSON)")
    _options(parser)
    parser.set_defaults(func=run)


def _options(parser: argparse.ArgumentParser) -> None:
    add_session_options(parser)
    parser.set_defaults(task="explore")
    parser.add_argument(
        "--timed-s",
        type=positive_float,
        default=300.0,
        help="simulated seconds timed tick by tick (default 300)",
    )
    parser.add_argument(
        "--hour-s",
        type=positive_float,
        default=3600.0,
        help="length of the session timed as a whole (default 3600)",
    )
    parser.add_argument("--json", action="store_true", help="accepted; output is always JSON")


def default_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    _options(parser)
    return parser.parse_args([])


def run(args: argparse.Namespace) -> int:
    from controller.core import build_info
    from controller.sim import build_info as sim_build_info

    base = config_from_args(args)
    timed = SimSession(_with_duration(base, args.timed_s))
    samples: list[float] = []
    cpu_samples: list[float] = []
    clock = time.perf_counter_ns
    cpu_clock = time.thread_time_ns
    while not timed.done:
        c0 = cpu_clock()
        t0 = clock()
        timed.tick()
        t1 = clock()
        c1 = cpu_clock()
        samples.append((t1 - t0) / 1000.0)
        cpu_samples.append((c1 - c0) / 1000.0)
    samples.sort()
    cpu_samples.sort()

    hour = SimSession(_with_duration(base, args.hour_s))
    cpu_start = time.thread_time()
    start = time.perf_counter()
    while not hour.done:
        hour.tick()
    wall = time.perf_counter() - start
    cpu = time.thread_time() - cpu_start
    goal_us = _distract_goal_samples(hour, args.seed)
    print(
        json.dumps(
            {
                "step_us_p50": _rounded(samples, 0.50, 2),
                "step_us_p99": _rounded(samples, 0.99, 2),
                "step_cpu_us_p50": _rounded(cpu_samples, 0.50, 2),
                "step_cpu_us_p99": _rounded(cpu_samples, 0.99, 2),
                "ticks_timed": len(samples),
                "sim_speed_x": round(hour.t_s / wall, 1),
                "sim_speed_x_cpu": round(hour.t_s / cpu, 1) if cpu > 0.0 else None,
                "sim_seconds": round(hour.t_s, 1),
                "wall_seconds": round(wall, 3),
                "cpu_seconds": round(cpu, 3),
                "bips_in_hour": hour.metrics.reset_count,
                "distract_goal_us_p50": _rounded(goal_us, 0.50, 1),
                "distract_goal_us_p99": _rounded(goal_us, 0.99, 1),
                "condition": base.params.condition,
                "guidance": args.guidance,
                **build_info(),
                "sim": sim_build_info(),
            }
        )
    )
    return 0


def _rounded(values: list[float], q: float, digits: int) -> float | None:
    value = percentile(values, q)
    return None if value is None else round(value, digits)


def _with_duration(config: SessionConfig, duration_s: float) -> SessionConfig:
    return dataclasses.replace(config, duration_s=duration_s)


def _distract_goal_samples(session: SimSession, seed: int, n: int = 1000) -> list[float]:
    import math
    import random

    from controller.core.companion import choose_distract_goal
    from controller.core.frames import Transform2

    rng = random.Random(seed)
    room = session.room
    planner = session.world.planner
    x0, y0, x1, y1 = room.bounds
    samples = []
    clock = time.perf_counter_ns
    params = session.params
    for _ in range(n):
        while True:
            ux, uy = rng.uniform(x0, x1), rng.uniform(y0, y1)
            if room.signed_distance(ux, uy) > 0.1:
                break
        assert planner is not None and session.city is not None
        near = session.city.task.start_xy if session.city.task else room.center_xy
        vx, vy = planner.random_free_point(rng, near, 0.0, 60.0)
        phi = rng.uniform(-math.pi, math.pi)
        c, s = math.cos(phi), math.sin(phi)
        T = Transform2(phi, vx - (c * ux - s * uy), vy - (s * ux + c * uy))
        t0 = clock()
        choose_distract_goal(session.city, T, (ux, uy), room.center_xy, params)
        samples.append((clock() - t0) / 1000.0)
    samples.sort()
    return samples
