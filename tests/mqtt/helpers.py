"""Peers for the broker tests: a live controller rig, an aiomqtt listener, CLI clients."""

from __future__ import annotations

import asyncio
import contextlib
import json
import time

import aiomqtt

from controller.commands.run import LiveRig
from controller.core.frames import Pose2
from controller.io.mqtt_bus import BrokerConfig, MqttBus
from controller.io.payloads import Topics, encode_pose, encode_status
from controller.ports.link import LinkHealth
from controller.runtime.labfile import lab_from_dict
from tests.waiting import DEADLINE_S, AsyncSignal


class RecordingLink:
    """A robot link that records what the controller commands."""

    def __init__(self):
        self.sent = []
        self.stops = 0

    def send(self, left, right):
        self.sent.append((time.monotonic(), left, right))

    def stop(self):
        self.stops += 1

    def health(self):
        return LinkHealth(connected=True, detail="recording")

    def close(self):
        pass


def make_rig(url, room, assets, *, mqtt=None, link="record", robot_port=None, bus_options=None):
    """A live rig on ``url``; ``link="record"`` records drive commands, ``None`` opens the
    lab file's robot port."""
    data = {"room": "lab-4x4", "mqtt": {"url": url, "room": room, **(mqtt or {})}}
    if robot_port:
        data["robot"] = {"port": robot_port}
    lab = lab_from_dict(data)
    bus = None
    if bus_options:
        topics = Topics(room)
        will = (topics.status, encode_status("offline", reason="connection lost"))
        bus = MqttBus(BrokerConfig.from_url(url, **lab.broker_options, **bus_options), will=will)
    return LiveRig(
        lab,
        room=assets[0],
        city=assets[1],
        bus=bus,
        link=RecordingLink() if link == "record" else link,
    )


@contextlib.asynccontextmanager
async def running(rig):
    """Run a rig in a task; stop it on exit."""
    stop = asyncio.Event()
    ready = asyncio.Event()
    # The bus runs its connect hooks after every subscription is acknowledged (SUBACK).
    rig.bus.on_connect(ready.set)
    task = asyncio.create_task(rig.run(stop))
    try:
        waiter = asyncio.create_task(ready.wait())
        await asyncio.wait({task, waiter}, timeout=60, return_when=asyncio.FIRST_COMPLETED)
        waiter.cancel()
        if task.done():
            task.result()  # the rig failed to start: its error, not a hang
        assert ready.is_set(), "the rig's bus did not connect and subscribe within 60 s"
        yield rig
    finally:
        stop.set()
        await asyncio.wait_for(task, 10)


class Listener:
    """An aiomqtt client collecting every message under a filter; :meth:`wait_for`
    re-checks a condition on every message it receives."""

    def __init__(self, port, pattern, **client_options):
        self.port = port
        self.pattern = pattern
        self.options = client_options
        self.messages = []
        self._task = None
        self._ready = asyncio.Event()
        self.changed = AsyncSignal()
        self.client = None

    async def __aenter__(self):
        self._task = asyncio.create_task(self._run())
        await asyncio.wait_for(self._ready.wait(), DEADLINE_S)
        return self

    async def _run(self):
        async with aiomqtt.Client("127.0.0.1", self.port, **self.options) as client:
            self.client = client
            await client.subscribe(self.pattern, qos=1)
            self._ready.set()
            async for message in client.messages:
                self.messages.append(
                    (message.topic.value, bytes(message.payload), bool(message.retain))
                )
                self.changed.notify()

    async def __aexit__(self, *exc):
        self._task.cancel()
        with contextlib.suppress(asyncio.CancelledError, aiomqtt.MqttError):
            await self._task

    def bodies(self, topic):
        out = []
        for t, payload, _retain in self.messages:
            if t == topic:
                try:
                    out.append(json.loads(payload))
                except ValueError:
                    out.append(payload)
        return out

    async def wait_for(self, predicate, timeout_s=DEADLINE_S, what=""):
        """``predicate()``'s first truthy value, re-checked on every message received; fail
        after ``timeout_s``. A predicate on a live rig's own state is re-checked as often
        (the rig publishes every tick)."""
        return await self.changed.wait(predicate, timeout_s, what)


async def publish_poses(client, topics: Topics, stop: asyncio.Event, rate_hz=90.0):
    """Publish a standing participant and a nearby robot until ``stop``."""
    period = 1.0 / rate_hz
    while not stop.is_set():
        now = time.time()
        for body, pose, z in (
            ("hmd", Pose2(2.0, 2.0, 0.0), 1.7),
            ("leash", Pose2(2.3, 1.8, 0.0), 1.0),
            ("robot", Pose2(3.0, 2.4, 0.5), 0.0),
        ):
            with contextlib.suppress(aiomqtt.MqttError):
                await client.publish(topics.tracking(body), encode_pose(now, pose, z))
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(stop.wait(), period)


async def cli(*args, timeout_s=10.0):
    """Run a command-line client; return (returncode, stdout, stderr)."""
    proc = await asyncio.create_subprocess_exec(
        *args, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE
    )
    try:
        out, err = await asyncio.wait_for(proc.communicate(), timeout_s)
    except TimeoutError:
        proc.kill()
        out, err = await proc.communicate()
    return proc.returncode, out.decode(), err.decode()


class SyncPeer:
    """A blocking MQTT peer (paho, its own network thread) for tests of subprocesses.

    Keeps every message under ``ahg/<room>/#`` by relative topic; :meth:`wait`
    blocks on a condition with a timeout (no sleeping to synchronise).
    """

    def __init__(self, port, room, client_id="test-peer"):
        import threading

        import paho.mqtt.client as mqtt

        self.topics = Topics(room)
        self.cond = threading.Condition()
        self.messages: dict[str, list] = {}
        self.client = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id=client_id)
        self.client.on_message = self._on_message
        subscribed = threading.Event()
        self.client.on_subscribe = lambda *args: subscribed.set()
        self.client.connect("127.0.0.1", port)
        self.client.subscribe(f"{self.topics.prefix}#", qos=1)
        self.client.loop_start()
        if not subscribed.wait(30.0):
            raise AssertionError("the broker did not acknowledge the subscription in 30 s")

    def _on_message(self, _client, _userdata, message):
        try:
            body = json.loads(message.payload) if message.payload else None
        except ValueError:
            body = message.payload
        with self.cond:
            self.messages.setdefault(self.topics.relative(message.topic), []).append(body)
            self.cond.notify_all()

    def bodies(self, topic):
        with self.cond:
            return list(self.messages.get(topic, []))

    def wait(self, predicate, timeout_s, what):
        with self.cond:
            if not self.cond.wait_for(predicate, timeout_s):
                raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
            return predicate()

    def command(self, kind, body, timeout_s=30.0):
        """Publish ``cmd/<kind>`` and wait for its ack."""
        self.client.publish(self.topics.command(kind), json.dumps(body), qos=1)

        def ack():
            return next(
                (a for a in self.messages.get("cmd/ack", []) if a.get("id") == body["id"]), None
            )

        return self.wait(ack, timeout_s, f"the ack of {body['id']}")

    def close(self):
        self.client.loop_stop()
        self.client.disconnect()
