"""``ahg bench mqtt --mqtt URL``: broker round trip and pose-to-command latency (JSON).

One process, one asyncio loop, three broker connections:

- the *tracker* publishes ``tracking/hmd``, ``leash`` and ``robot`` at
  ``--rate-hz`` (QoS 0, stamped with ``time.time()`` just before publishing),
  and half a period later a probe on ``ahg/<room>/bench/probe``;
- the *probe receiver* subscribes to the probe: ``broker_rtt_ms`` is publish
  -> receive through the broker (one hop out and back into this process,
  the path a pose takes);
- the *controller* (an ``ahg run`` live rig on its own connection, a session
  running, a recording robot link) ticks when a fresh HMD pose arrives:
  ``pose_to_command_ms`` is from a pose's timestamp until the controller
  hands the first drive command computed from that pose to the robot link.

The goal is ``pose_to_command_ms_p99 <= broker_rtt_ms_p99 + 2``: the
controller adds at most 2 ms to what the broker costs anyway. The first
``--warmup-s`` seconds are not counted, nor the time until the pipeline runs end
to end (a fresh pose has reached a drive command and a probe has come back; on a
loaded machine the controller's connect can take longer than the warm-up): the
``--seconds`` window starts then (``warmup_s`` in the report says when).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import dataclasses
import json
import math
import struct
import time
from typing import Any

from controller.commands.arguments import nonneg_float, positive_float
from controller.commands.mqtt_options import add_broker_options, broker_options
from controller.core import metrics
from controller.core.errors import InputError
from controller.core.frames import Pose2
from controller.io.payloads import Topics, encode_pose
from controller.ports.link import LinkHealth


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = sub.add_parser("mqtt", help="broker round trip and pose-to-command latency (JSON)")
    add_broker_options(parser, default_room="bench")
    parser.add_argument(
        "--seconds",
        type=positive_float,
        default=20.0,
        help="measured duration after the warm-up (default 20)",
    )
    parser.add_argument("--warmup-s", type=nonneg_float, default=1.0)
    parser.add_argument(
        "--rate-hz", type=positive_float, default=90.0, help="tracking rate (default 90)"
    )
    parser.add_argument("--json", action="store_true", help="accepted; output is always JSON")
    parser.set_defaults(func=run)


def percentile(values: list[float], q: float) -> float:
    """:func:`controller.core.metrics.percentile`, with ``nan`` for no values."""
    value = metrics.percentile(values, q)
    return math.nan if value is None else value


STARTUP_DEADLINE_S = 60.0
"""The window opens after ``warmup_s`` once a fresh pose has reached a drive command and a
probe has come back (the controller and the probe's receiver are subscribed), or after
this long regardless (a broker that never answers still gets a report, with no samples)."""


class _TimingLink:
    """A robot link recording when each fresh HMD pose's first drive command arrives."""

    def __init__(self, source: Any) -> None:
        self.source = source
        self.samples_ms: list[float] = []
        self.recording = False
        self.warm = False
        """A fresh HMD pose has reached a drive command: the pipeline runs end to end."""
        self._last_t: float | None = None

    def send(self, left_mps: float, right_mps: float) -> None:
        now = time.time()
        t = self.source.last_hmd_t_unix_s
        if t is None or t == self._last_t:
            return
        self._last_t = t
        self.warm = True
        if self.recording:
            self.samples_ms.append((now - t) * 1000.0)

    def stop(self) -> None:
        pass

    def health(self) -> LinkHealth:
        return LinkHealth(connected=True, detail="bench timing link")

    def close(self) -> None:
        pass


def run(args: argparse.Namespace) -> int:
    if not args.mqtt:
        raise InputError("--mqtt URL is required (the broker to measure)")
    result = asyncio.run(
        measure(
            args.mqtt,
            args.mqtt_room,
            seconds=args.seconds,
            warmup_s=args.warmup_s,
            rate_hz=args.rate_hz,
            options=broker_options(args),
        )
    )
    print(json.dumps(result))
    return 0


async def measure(
    url: str, room: str, *, seconds: float, warmup_s: float, rate_hz: float, options: dict[str, Any]
) -> dict[str, Any]:
    import aiomqtt

    from controller.commands.run import LiveRig
    from controller.io.mqtt_bus import BrokerConfig
    from controller.ports.control import Command
    from controller.runtime.labfile import lab_from_dict

    config = BrokerConfig.from_url(url, **options)
    topics = Topics(room)
    lab = lab_from_dict({"room": "lab-4x4", "mqtt": {"url": url, "room": room}})
    lab = dataclasses.replace(lab, broker_options=dict(options))
    rig = LiveRig(lab)
    link = _TimingLink(rig.source)
    rig.controller.link = link
    rig.link = None
    rig.controller.submit(
        Command(
            "session",
            {"action": "start", "participant": "bench", "condition": "haptics"},
            who="bench",
        )
    )
    probe_topic = f"{topics.prefix}bench/probe"
    rtt_ms: list[float] = []
    recording = False
    probed = False  # a probe has come back: the receiver is subscribed
    window_start = math.inf

    def client(name: str) -> aiomqtt.Client:
        import socket

        return aiomqtt.Client(
            config.host,
            config.port,
            username=config.username,
            password=config.password,
            identifier=f"ahg-bench-{name}-{time.monotonic_ns() % 10**9}",
            tls_context=config.tls_context(),
            socket_options=[(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)],
        )

    stop = asyncio.Event()
    period = 1.0 / rate_hz
    async with client("tracker") as tracker, client("probe") as receiver:
        await receiver.subscribe(probe_topic)

        async def receive() -> None:
            nonlocal probed
            async for message in receiver.messages:
                now = time.perf_counter()
                payload = message.payload
                if not isinstance(payload, bytes | bytearray) or len(payload) != 8:
                    continue
                probed = True
                if recording:
                    rtt_ms.append((now - struct.unpack("<d", payload)[0]) * 1000.0)

        async def publish() -> None:
            nonlocal recording, window_start
            start = time.perf_counter()
            next_t = start
            while not stop.is_set():
                elapsed = time.perf_counter() - start
                ready = (link.warm and probed) or elapsed >= STARTUP_DEADLINE_S
                if elapsed >= warmup_s and not recording and ready:
                    recording = True
                    link.recording = True
                    window_start = elapsed
                if elapsed >= window_start + seconds:
                    stop.set()
                    break
                wall = time.time()
                await tracker.publish(
                    topics.tracking("robot"), encode_pose(wall, Pose2(3.0, 2.4, 0.5))
                )
                await tracker.publish(
                    topics.tracking("leash"), encode_pose(wall, Pose2(2.3, 1.8, 0.0), 1.0)
                )
                await tracker.publish(
                    topics.tracking("hmd"), encode_pose(time.time(), Pose2(2.0, 2.0, 0.0), 1.7)
                )
                await asyncio.sleep(max(0.0, next_t + 0.5 * period - time.perf_counter()))
                await tracker.publish(probe_topic, struct.pack("<d", time.perf_counter()))
                next_t += period
                await asyncio.sleep(max(0.0, next_t - time.perf_counter()))

        async with asyncio.TaskGroup() as tg:
            rx = tg.create_task(receive(), name="bench-probe-receiver")
            tg.create_task(rig.run(stop), name="bench-controller")
            await tg.create_task(publish(), name="bench-tracker")
            await asyncio.sleep(0.2)
            rx.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await rx

    poses = link.samples_ms
    rtt_p99 = percentile(rtt_ms, 0.99)
    pose_p99 = percentile(poses, 0.99)
    snap = rig.controller.snapshot()
    return {
        "broker": config.url,
        "broker_rtt_ms_p50": round(percentile(rtt_ms, 0.5), 3),
        "broker_rtt_ms_p99": round(rtt_p99, 3),
        "pose_to_command_ms_p50": round(percentile(poses, 0.5), 3),
        "pose_to_command_ms_p99": round(pose_p99, 3),
        "pose_to_command_ms_max": round(max(poses), 3) if poses else None,
        "overhead_p99_ms": round(pose_p99 - rtt_p99, 3),
        "goal_met": bool(pose_p99 <= rtt_p99 + 2.0),
        "rtt_samples": len(rtt_ms),
        "pose_samples": len(poses),
        "rate_hz": rate_hz,
        "seconds": seconds,
        "warmup_s": round(window_start, 3),
        "loop_ticks": snap.loop["ticks"],
        "loop_overruns": snap.loop["overruns"],
        "loop_max_tick_ms": round(snap.loop["max_tick_ms"], 3),
    }
