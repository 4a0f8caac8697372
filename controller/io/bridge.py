"""The bridge between a controller and a bus (MQTT or in-process).

It sees the controller only through
:class:`~controller.ports.control.ControllerPort`, which the runtime's
:class:`~controller.runtime.app.Controller` implements (docs/architecture.md, "Layers").

Topics (``ahg/<room>/...``; the full reference is ``docs/mqtt.md``):

- in, QoS 0: ``tracking/hmd``, ``tracking/leash``, ``tracking/robot`` feed
  :class:`BusTrackingSource`, the controller's tracking source;
- in, QoS 1: ``cmd/reset``, ``cmd/estop``, ``cmd/params``, ``cmd/session``,
  forwarded with :meth:`ControllerPort.submit` and answered on ``cmd/ack``;
- out: ``vr/redirection`` and ``vr/dog`` every tick (90 Hz, QoS 0, newest
  wins), and with several users each user's ``vr/others`` (the other users and
  their robots as the shared VE shows them to that user, the same way),
  ``state`` at most ``state_rate_hz`` (30 Hz, QoS 0, newest wins),
  ``events`` (QoS 1, in order, with sequence numbers), ``status`` (retained,
  QoS 1; the Last Will says ``offline``); with :class:`BusRobotLink`,
  ``robot/drive`` (the wheel commands, for a simulated or bridged robot).

A refused message (bad JSON, schema, non-finite number, stale or future
timestamp, oversize, retained command, unknown command) is dropped, counted
in ``state.mqtt.rejected`` (total and by topic) and reported as an ``error``
event naming the topic and the problem (at most one event per topic per
second; the count is exact). A refused command is also answered on
``cmd/ack`` with ``ok: false`` and the reason, with its id when it had a
readable one (else ``id: null``).

Several users (docs/mqtt.md, "Several users"): each user's tracking comes in on
``ahg/<room>/<user>/tracking/*`` and their ``vr/redirection``, ``vr/dog`` go out
on ``ahg/<room>/<user>/vr/*``; ``ahg/<room>/<user>/cmd/reset`` resets that user
and ``.../<user>/cmd/estop`` is the room's e-stop (every robot). The first
user's topics keep their room-level names too (``tracking/hmd`` is ``u1``'s),
so a single-user setup is unchanged. ``state`` and ``events`` stay room-level;
``state.users`` lists every user.
"""

from __future__ import annotations

import asyncio
import logging
import math
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from controller.core.events import EV_ERROR, Event
from controller.core.frames import Pose2
from controller.core.room import room_outline
from controller.core.step import Outputs
from controller.core.tracking import TrackingSample
from controller.io.bus import Bus, BusMessage, ThreadSafeWake, bus_wants
from controller.io.payloads import (
    TRACKED_BODIES,
    PayloadError,
    SharedViews,
    Topics,
    dumps,
    encode_ack,
    encode_dog,
    encode_event,
    encode_others,
    encode_params,
    encode_redirection,
    encode_state,
    encode_status,
    parse_command,
    parse_pose,
)
from controller.ports.control import Command, ControllerPort, Snapshot
from controller.ports.link import LinkHealth

__all__ = ["BusRobotLink", "BusTrackingSource", "ControllerBridge", "attach_mqtt", "make_bus"]

log = logging.getLogger("ahg.bridge")

ERROR_EVENT_INTERVAL_S = 1.0
"""At most one ``error`` event per topic per this interval (a bad tracker sends at 90 Hz)."""


class BusTrackingSource:
    """A :class:`~controller.ports.control.TrackingSource` fed by ``tracking/*`` messages.

    Keeps the newest pose of each body with its receive time. The age the
    controller checks is the time since receipt plus the transit time the
    pose's own timestamp shows (``wall_now - t`` at receipt, never negative),
    so a pose that was already old when it arrived counts as old. ``wake``
    (if given) is set for each fresh HMD pose, which starts a tick of the
    paced loop at once. Thread-safe.
    """

    def __init__(
        self,
        *,
        clock: Callable[[], float] = time.monotonic,
        wall: Callable[[], float] = time.time,
        wake: ThreadSafeWake | None = None,
    ) -> None:
        self.clock = clock
        self.wall = wall
        self.wake = wake
        self._lock = threading.Lock()
        self._latest: dict[str, tuple[Pose2, float, float]] = {}
        self.received: dict[str, int] = dict.fromkeys(TRACKED_BODIES, 0)
        self.last_hmd_t_unix_s: float | None = None

    def offer(self, body: str, pose: Pose2, t_unix_s: float) -> None:
        """Store a validated pose of ``body`` (``hmd``, ``leash`` or ``robot``)."""
        recv = self.clock()
        transit = max(0.0, self.wall() - t_unix_s)
        with self._lock:
            self._latest[body] = (pose, recv - transit, t_unix_s)
            self.received[body] += 1
        if body == "hmd" and self.wake is not None:
            self.wake.set()

    def sample(self, now_s: float, previous: Outputs | None) -> TrackingSample:
        with self._lock:
            latest = dict(self._latest)
        poses: list[Pose2 | None] = []
        ages: list[float] = []
        for body in TRACKED_BODIES:
            item = latest.get(body)
            if item is None:
                poses.append(None)
                ages.append(math.inf)
            else:
                poses.append(item[0])
                ages.append(max(0.0, now_s - item[1]))
        hmd = latest.get("hmd")
        self.last_hmd_t_unix_s = None if hmd is None else hmd[2]
        return TrackingSample(poses[0], poses[1], poses[2], ages[0], ages[1], ages[2])


class BusRobotLink:
    """A :class:`~controller.ports.link.RobotLink` that publishes wheel commands on ``robot/drive``.

    For a robot reached through the bus: ``ahg track-sim``'s simulated car,
    or a lab's own robot bridge. Payload ``{"t", "seq", "left_mps",
    "right_mps", "stop"}``; QoS 0, newest wins (a robot wants the latest
    command, never a backlog). The receiver must stop its motors when
    commands stop arriving (the firmware's 250 ms watchdog).
    """

    def __init__(
        self,
        bus: Bus,
        topics: Topics,
        *,
        wall: Callable[[], float] = time.time,
        aliases: Sequence[Topics] = (),
    ) -> None:
        """``aliases``: more topic sets to publish the same command on (the first user's
        ``ahg/<room>/u1/robot/drive`` beside ``ahg/<room>/robot/drive``)."""
        self.bus = bus
        self.topic = topics.robot_drive
        self.topics_out = (self.topic, *(t.robot_drive for t in aliases))
        self.wall = wall
        self.seq = 0
        self._closed = False

    def _publish(self, left: float, right: float, stop: bool) -> None:
        if self._closed:
            return
        self.seq = (self.seq + 1) % (1 << 31)
        payload = dumps(
            {
                "t": round(self.wall(), 6),
                "seq": self.seq,
                "left_mps": left,
                "right_mps": right,
                "stop": stop,
            }
        )
        for topic in self.topics_out:
            self.bus.publish(topic, payload, latest_only=True)

    def send(self, left_mps: float, right_mps: float) -> None:
        if not (math.isfinite(left_mps) and math.isfinite(right_mps)):
            self._publish(0.0, 0.0, True)
        else:
            self._publish(left_mps, right_mps, False)

    def stop(self) -> None:
        self._publish(0.0, 0.0, True)

    def health(self) -> LinkHealth:
        return LinkHealth(
            connected=self.bus.connected and not self._closed, detail=f"bus: {self.topic}"
        )

    def close(self) -> None:
        self.stop()
        self._closed = True


class ControllerBridge:
    """Joins a controller to a bus: subscriptions, the output sink, acks, status.

    ``source`` is the tracking source to feed from ``tracking/*`` (``None``
    when the controller has its own, as the simulated demo does); ``sources``
    (instead) maps each user id to theirs.
    ``not_from_bus`` names bodies another adapter feeds (``ahg run --tracking
    xr``: ``hmd`` comes from the participant pages); their ``tracking/*``
    messages, every user's, are refused as errors naming where that pose comes from.
    """

    def __init__(
        self,
        controller: ControllerPort,
        bus: Bus,
        room: str,
        *,
        source: BusTrackingSource | None = None,
        state_rate_hz: float = 30.0,
        wall: Callable[[], float] = time.time,
        not_from_bus: tuple[str, ...] = (),
        sources: Mapping[str, BusTrackingSource] | None = None,
    ) -> None:
        self.controller = controller
        self.not_from_bus = not_from_bus
        self.bus = bus
        self.topics = Topics(room)
        self.user_ids: tuple[str, ...] = tuple(getattr(controller, "user_ids", ("u1",)))
        self.user_topics = {uid: self.topics.for_user(uid) for uid in self.user_ids}
        if sources is None:
            sources = {} if source is None else {self.user_ids[0]: source}
        unknown = [u for u in sources if u not in self.user_ids]
        if unknown:
            raise ValueError(f"sources for unknown users {unknown}; users: {self.user_ids}")
        self.sources: dict[str, BusTrackingSource] = dict(sources)
        self.source = self.sources.get(self.user_ids[0])
        self.state_period_s = 1.0 / state_rate_hz
        self.wall = wall
        self.rejected = 0
        self.rejected_by_topic: dict[str, int] = {}
        self._last_error_event: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}
        self._last_state_s = -math.inf
        self._event_seq = 0
        self._shared_views = SharedViews()
        self._lock = threading.Lock()
        self._attached = False
        self._params_sent: object = None
        self.state_extras: dict[str, Callable[[], Any]] = {}
        """Extra top-level ``state`` keys: name -> a cheap getter called on the loop thread."""
        self.command_handlers: dict[str, Callable[[BusMessage], None]] = {}
        """``cmd/<kind>`` handled outside the controller (e.g. ``questionnaire``): kind ->
        handler, called on the bus's thread; it must only enqueue, and acknowledge."""

    # --- wiring ----------------------------------------------------------------------
    def attach(self) -> ControllerBridge:
        """Subscribe, register the sink and the status hooks. Call once, before running."""
        if self._attached:
            return self
        self._attached = True
        t = self.topics
        if self.sources:
            self.bus.subscribe(t.tracking_all, self._on_tracking, qos=0)
            self.bus.subscribe(t.users_tracking_all, self._on_tracking, qos=0)
        self.bus.subscribe(t.commands_all, self._on_command, qos=1)
        self.bus.subscribe(t.users_commands_all, self._on_user_command, qos=1)
        self.bus.on_connect(self._online)
        self.bus.on_stop(self._offline)
        self.controller.sinks.append(self.sink)
        self._event_seq = self.controller.snapshot().event_seq
        return self

    def _online(self) -> None:
        world = self.controller.world
        city = world.city
        self.bus.publish(
            self.topics.status,
            encode_status(
                "online",
                self.wall(),
                room=self.topics.room,
                rate_hz=self.controller.rate_hz,
                room_outline=room_outline(world.room),
                city=getattr(city, "name", None),
                city_source=getattr(city, "source", None),
            ),
            qos=1,
            retain=True,
        )
        self._publish_params(self.controller.snapshot().params)

    def _publish_params(self, params: Any) -> None:
        self._params_sent = params
        self.bus.publish(
            self.topics.params, encode_params(params.as_dict(), self.wall()), qos=1, retain=True
        )

    def _offline(self) -> None:
        self.bus.publish(
            self.topics.status,
            encode_status("offline", self.wall(), reason="shutdown"),
            qos=1,
            retain=True,
        )

    def last_will(self) -> tuple[str, bytes]:
        """The Last Will for the bus connection: retained ``offline`` on ``status``."""
        return (self.topics.status, encode_status("offline", reason="connection lost"))

    # --- incoming --------------------------------------------------------------------
    def _on_tracking(self, message: BusMessage) -> None:
        topic = message.topic
        body = topic.rsplit("/", 1)[-1]
        if message.retain and not message.payload:
            return  # a retained pose being cleared
        user = self.topics.user_of(topic) or self.user_ids[0]
        try:
            source = self.sources.get(user)
            if source is None:
                raise PayloadError(
                    topic,
                    f"unknown user {user!r}; this controller's users are {list(self.user_ids)}"
                    if user not in self.user_ids
                    else f"{user}'s poses do not come from MQTT",
                )
            if body not in TRACKED_BODIES:
                raise PayloadError(
                    topic, f"unknown tracked body {body!r}; expected one of {list(TRACKED_BODIES)}"
                )
            if body in self.not_from_bus:  # every user's (each has their own page)
                raise PayloadError(
                    topic,
                    f"{body} poses come from the participant page (--tracking xr), not from MQTT",
                )
            pose = parse_pose(topic, message.payload, self.wall())
        except PayloadError as exc:
            self.reject(exc)
            return
        source.offer(body, pose.pose2(), pose.t_unix_s)

    def _on_user_command(self, message: BusMessage) -> None:
        """``ahg/<room>/<user>/cmd/<kind>``: ``reset`` resets that user; ``estop`` is the
        room's e-stop; the room-wide commands are refused here with where to send them."""
        topic = message.topic
        kind = topic.rsplit("/", 1)[-1]
        user = self.topics.user_of(topic)
        if kind == "ack" or user is None:
            return
        if message.retain and not message.payload:
            return
        try:
            if user not in self.user_ids:
                raise PayloadError(
                    topic,
                    f"unknown user {user!r}; this controller's users are {list(self.user_ids)}",
                )
            if kind not in ("reset", "estop"):
                raise PayloadError(
                    topic,
                    f"cmd/{kind} is for the whole room: publish it on {self.topics.command(kind)}"
                    " (a user's own topics take cmd/reset and cmd/estop)",
                )
            command = parse_command(topic, kind, message.payload, retained=message.retain)
        except PayloadError as exc:
            self.reject(exc)
            self._ack({"id": exc.command_id, "kind": kind, "ok": False, "reason": str(exc)})
            return
        payload = dict(command.payload)
        if kind == "reset":
            payload["user"] = user
        self.controller.submit(
            Command(kind, payload, who=_origin(command.who), id=command.id, reply=self._ack)
        )

    def _on_command(self, message: BusMessage) -> None:
        topic = message.topic
        kind = topic.rsplit("/", 1)[-1]
        if kind == "ack":
            return  # our own answers come back through the cmd/+ subscription
        handler = self.command_handlers.get(kind)
        if handler is not None:
            handler(message)
            return
        if message.retain and not message.payload:
            return  # someone cleared a retained message: nothing to do
        try:
            command = parse_command(topic, kind, message.payload, retained=message.retain)
        except PayloadError as exc:
            self.reject(exc)
            self._ack({"id": exc.command_id, "kind": kind, "ok": False, "reason": str(exc)})
            return
        self.controller.submit(
            Command(
                command.kind,
                command.payload,
                who=_origin(command.who),
                id=command.id,
                reply=self._ack,
            )
        )

    def _ack(self, result: dict[str, Any]) -> None:
        self.bus.publish(self.topics.ack, encode_ack(result, self.wall()), qos=1)

    def ack(self, result: dict[str, Any]) -> None:
        """Answer a command on ``cmd/ack`` (any thread)."""
        self._ack(result)

    def announce(self) -> None:
        """Publish the retained ``online`` status and ``params`` now (what a bus does on
        connect; for an in-process bus that is never run)."""
        self._online()

    def reject(self, exc: PayloadError) -> None:
        """Count a refused message and report it (rate-limited per topic)."""
        rel = self.topics.relative(exc.topic)
        now = time.monotonic()
        with self._lock:
            self.rejected += 1
            self.rejected_by_topic[rel] = self.rejected_by_topic.get(rel, 0) + 1
            last = self._last_error_event.get(rel, -math.inf)
            if now - last < ERROR_EVENT_INTERVAL_S:
                self._suppressed[rel] = self._suppressed.get(rel, 0) + 1
                return
            self._last_error_event[rel] = now
            suppressed = self._suppressed.pop(rel, 0)
        log.warning("refused %s", exc)
        data: dict[str, Any] = {"source": "mqtt", "topic": exc.topic, "problem": exc.problem}
        if suppressed:
            data["suppressed"] = suppressed
        self.controller.log_external(Event(EV_ERROR, self.controller.snapshot().t_s, data))

    # --- outgoing (the controller's sink: runs on the loop thread, only enqueues) -------
    def sink(self, out: Outputs, snapshot: Snapshot) -> None:
        wall = self.wall()
        bus = self.bus
        t = self.topics
        users = snapshot.users
        several = len(self.user_ids) > 1
        for k, uid in enumerate(self.user_ids):
            user_out = users[k].outputs if k < len(users) else (out if k == 0 else None)
            if user_out is None:
                continue
            ut = self.user_topics[uid]
            # The first user's go out under the room-level names (today's topics), and
            # under their own only when there are several (one user's traffic unchanged).
            # A local socket without a renderer attached has nobody to read these: skip
            # the JSON.
            for topics_of, encode in ((_redirection, encode_redirection), (_dog, encode_dog)):
                names = [topics_of(t)] if k == 0 else []
                if several:
                    names.append(topics_of(ut))
                wanted = [n for n in names if bus_wants(bus, n)]
                if wanted:
                    payload = encode(user_out, wall)
                    for name in wanted:
                        bus.publish(name, payload, latest_only=True)
            if several and bus_wants(bus, ut.others):
                shown = self._shared_views.of(snapshot).get(uid, ())
                bus.publish(ut.others, encode_others(shown, wall), latest_only=True)
        if snapshot.event_seq > self._event_seq:
            for seq, event in self.controller.events_since(self._event_seq):
                bus.publish(t.events, encode_event(seq, event, wall), qos=1)
                self._event_seq = seq
        if snapshot.params is not self._params_sent:
            self._publish_params(snapshot.params)
        if snapshot.t_s - self._last_state_s >= self.state_period_s - 1e-4 and bus_wants(
            bus, t.state
        ):
            self._last_state_s = snapshot.t_s
            extra = {name: get() for name, get in self.state_extras.items()}
            bus.publish(
                t.state, encode_state(snapshot, wall, self.figures(), extra), latest_only=True
            )

    def figures(self) -> dict[str, Any]:
        """The bridge's and the bus's counters (``state.mqtt``)."""
        with self._lock:
            by_topic = dict(self.rejected_by_topic)
        figures: dict[str, Any] = {
            "rejected": self.rejected,
            "rejected_by_topic": by_topic,
            "bus": self.bus.health().as_dict(),
        }
        if self.source is not None:
            figures["tracking_received"] = dict(self.source.received)
        if len(self.sources) > 1:
            figures["tracking_received_by_user"] = {
                uid: dict(src.received) for uid, src in self.sources.items()
            }
        return figures


def _redirection(topics: Topics) -> str:
    return topics.redirection


def _dog(topics: Topics) -> str:
    return topics.dog


def _origin(who: str) -> str:
    """``who`` as logged: an operator console's own ``console:<client>`` is kept (it
    says which browser), anything else is marked as having come over the bus."""
    return who if who.startswith("console:") else f"mqtt:{who}"


def make_bus(
    url: str | None, *, will: tuple[str, bytes] | None = None, **broker_options: Any
) -> Bus:
    """An :class:`~controller.io.mqtt_bus.MqttBus` for ``url``, or the in-process bus."""
    if url is None:
        from controller.io.bus import InProcessBus

        return InProcessBus()
    from controller.io.mqtt_bus import BrokerConfig, MqttBus

    return MqttBus(BrokerConfig.from_url(url, **broker_options), will=will)


def attach_mqtt(
    controller: ControllerPort,
    url: str | None,
    room: str,
    *,
    source: BusTrackingSource | None = None,
    **broker_options: Any,
) -> tuple[ControllerBridge, Bus]:
    """Attach the controller to the broker at ``url`` (``None``: in-process) as room ``room``.

    What ``ahg demo --mqtt URL --room NAME`` calls: the controller keeps its
    own tracking source and link (``source=None``), publishes its outputs and
    obeys ``cmd/*``. Run ``bus.run(stop)`` next to ``controller.run(stop)``.
    """
    topics = Topics(room)
    will = (topics.status, encode_status("offline", reason="connection lost"))
    bus = make_bus(url, will=will, **broker_options)
    bridge = ControllerBridge(controller, bus, room, source=source).attach()
    return bridge, bus


async def run_live(
    controller: ControllerPort, bus: Bus, stop: asyncio.Event, wake: ThreadSafeWake | None = None
) -> None:
    """Run the controller and the bus together until ``stop``; the bus shuts down last."""
    if wake is not None:
        wake.bind(asyncio.get_running_loop())
    bus_stop = asyncio.Event()
    async with asyncio.TaskGroup() as tg:
        bus_task = tg.create_task(bus.run(bus_stop), name="bus")
        try:
            await controller.run(stop, wake=None if wake is None else wake.event)
        finally:
            bus_stop.set()
        await bus_task


def broker_status_line(bus: Bus, url: str) -> Callable[[], str]:
    """The console's Health line for a broker: its URL and whether it is connected."""

    def line() -> str:
        health = bus.health()
        state = "connected" if health.connected else "reconnecting"
        return f"{url} ({state}, {health.connects} connects)"

    return line
