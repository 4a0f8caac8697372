"""The integration bus interface and its in-process backend.

One interface, two backends (as python-can's ``BusABC`` with its
``VirtualBus``): :class:`InProcessBus` here is the embedded default, so
``ahg sim`` and the demo need no broker; :class:`controller.io.mqtt_bus.MqttBus`
talks to a real broker through aiomqtt. The MQTT bridge
(:mod:`controller.io.bridge`) only sees :class:`Bus`.

Rules every backend keeps:

- :meth:`Bus.publish` never blocks and may be called from any thread. A
  ``latest_only`` message (poses, redirection, state) replaces any unsent
  message on the same topic (drop-oldest with depth one per topic); other
  messages (acks, events, status) wait in a bounded FIFO and are dropped
  oldest-first only when it overflows, which is counted.
- Handlers get a :class:`BusMessage` on the bus's own thread (the asyncio
  loop for MQTT, the publisher's thread in-process) and must only enqueue.
  A handler that raises is logged and counted, never propagated.
- ``on_connect`` hooks run after every (re)connection, ``on_stop`` hooks just
  before a clean shutdown (to publish a retained ``offline`` status).
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple, Protocol

from controller.io.payloads import topic_matches

__all__ = [
    "Bus",
    "BusHealth",
    "BusHooks",
    "BusMessage",
    "FanoutBus",
    "Handler",
    "InProcessBus",
    "Subscriptions",
    "ThreadSafeWake",
    "bus_wants",
]

log = logging.getLogger("ahg.bus")


class BusMessage(NamedTuple):
    """A received message: topic, raw payload bytes, QoS and the retained flag."""

    topic: str
    payload: bytes
    qos: int = 0
    retain: bool = False


Handler = Callable[[BusMessage], None]


class Subscriptions:
    """The one subscription table every bus uses: ``(pattern, handler, qos)`` rows, MQTT
    filter matching (:func:`~controller.io.payloads.topic_matches`) and dispatch.

    The in-process bus, the local socket (both ends) and the MQTT bus keep their
    subscriptions here, so they match and deliver alike: every matching handler in
    subscription order; a handler that raises is logged and counted, and the others
    still get the message. Rows are only appended; reads take a copy (any thread).
    """

    def __init__(self, logger: logging.Logger | None = None) -> None:
        self._rows: list[tuple[str, Handler, int]] = []
        self._lock = threading.Lock()
        self._log = logger or log

    def add(self, pattern: str, handler: Handler, qos: int = 0) -> None:
        with self._lock:
            self._rows.append((pattern, handler, qos))

    def patterns(self) -> list[tuple[str, int]]:
        """``(pattern, qos)`` of every row, in order (to subscribe again on a connection)."""
        with self._lock:
            return [(p, q) for p, _h, q in self._rows]

    def matching(self, topic: str) -> list[Handler]:
        """The handlers whose pattern matches ``topic``, in subscription order."""
        with self._lock:
            rows = list(self._rows)
        return [h for p, h, _q in rows if topic_matches(p, topic)]

    def dispatch(self, message: BusMessage) -> int:
        """Deliver ``message`` to every matching handler; returns how many raised."""
        errors = 0
        for handler in self.matching(message.topic):
            try:
                handler(message)
            except Exception:
                errors += 1
                self._log.exception("bus handler for %s failed", message.topic)
        return errors

    def __len__(self) -> int:
        with self._lock:
            return len(self._rows)


class BusHooks:
    """A bus's ``on_connect`` and ``on_stop`` hooks (the broker's and the local socket's).

    :meth:`run` calls each hook of a list in order; one that raises is logged on
    ``log`` (``"<what> %r failed"``) and the rest still run, so a broken hook
    cannot keep a bus from connecting or from sending its last words.
    """

    def __init__(self, log: logging.Logger, what: str = "bus hook") -> None:
        self.connect: list[Callable[[], None]] = []
        self.stop: list[Callable[[], None]] = []
        self._log = log
        self._what = what

    def run(self, hooks: list[Callable[[], None]]) -> None:
        for hook in list(hooks):
            try:
                hook()
            except Exception:
                self._log.exception("%s %r failed", self._what, hook)


@dataclass(frozen=True, slots=True)
class BusHealth:
    """Figures shown in ``state`` under ``mqtt.bus``.

    ``dropped`` counts reliable messages lost to a full queue, ``superseded``
    latest-only messages replaced before they were sent (normal during an
    outage), ``handler_errors`` handlers that raised.
    """

    backend: str
    connected: bool
    connects: int = 0
    published: int = 0
    received: int = 0
    dropped: int = 0
    superseded: int = 0
    queued: int = 0
    handler_errors: int = 0
    last_error: str = ""

    def as_dict(self) -> dict[str, object]:
        return {
            "backend": self.backend,
            "connected": self.connected,
            "connects": self.connects,
            "published": self.published,
            "received": self.received,
            "dropped": self.dropped,
            "superseded": self.superseded,
            "queued": self.queued,
            "handler_errors": self.handler_errors,
            "last_error": self.last_error,
        }


class Bus(Protocol):
    """What the bridge needs from a bus. See the module docstring for the rules."""

    def publish(
        self,
        topic: str,
        payload: bytes,
        *,
        qos: int = 0,
        retain: bool = False,
        latest_only: bool = False,
    ) -> None:
        """Queue a message (never blocks; any thread)."""

    def subscribe(self, pattern: str, handler: Handler, *, qos: int = 0) -> None:
        """Deliver messages matching ``pattern`` to ``handler`` (renewed on reconnect)."""

    def on_connect(self, hook: Callable[[], None]) -> None:
        """Call ``hook`` after every (re)connection."""

    def on_stop(self, hook: Callable[[], None]) -> None:
        """Call ``hook`` once before a clean shutdown; what it publishes is still sent."""

    @property
    def connected(self) -> bool:
        """Whether messages currently reach the broker."""

    def health(self) -> BusHealth:
        """A snapshot of the bus figures."""

    async def run(self, stop: asyncio.Event) -> None:
        """Connect and keep connected until ``stop`` is set, then shut down cleanly."""


class ThreadSafeWake:
    """An ``asyncio.Event`` that may be set from any thread (wakes the paced loop)."""

    def __init__(self) -> None:
        self.event = asyncio.Event()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: int | None = None

    def bind(self, loop: asyncio.AbstractEventLoop) -> None:
        self._loop = loop
        self._thread = threading.get_ident()

    def set(self) -> None:
        if self._loop is None or threading.get_ident() == self._thread:
            self.event.set()
        else:
            with contextlib.suppress(RuntimeError):  # loop closed: nobody is waiting
                self._loop.call_soon_threadsafe(self.event.set)


class InProcessBus:
    """Delivers each message synchronously to the matching handlers; keeps retained ones.

    A subscription made after a retained publish gets the retained message at
    once (as a broker would). Nothing is ever queued, so nothing is dropped.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._subs = Subscriptions()
        self._retained: dict[str, BusMessage] = {}
        self._connect_hooks: list[Callable[[], None]] = []
        self._stop_hooks: list[Callable[[], None]] = []
        self._published = 0
        self._received = 0
        self._handler_errors = 0
        self._running = False

    def publish(
        self,
        topic: str,
        payload: bytes,
        *,
        qos: int = 0,
        retain: bool = False,
        latest_only: bool = False,
    ) -> None:
        message = BusMessage(topic, bytes(payload), qos, retain)
        with self._lock:
            self._published += 1
            if retain:
                if payload:
                    self._retained[topic] = message
                else:
                    self._retained.pop(topic, None)
        for handler in self._subs.matching(topic):
            self._deliver(handler, message)

    def _deliver(self, handler: Handler, message: BusMessage) -> None:
        with self._lock:
            self._received += 1
        try:
            handler(message)
        except Exception:
            with self._lock:
                self._handler_errors += 1
            log.exception("bus handler for %s failed", message.topic)

    def subscribe(self, pattern: str, handler: Handler, *, qos: int = 0) -> None:
        with self._lock:
            self._subs.add(pattern, handler, qos)
            retained = [m for t, m in self._retained.items() if topic_matches(pattern, t)]
        for message in retained:
            self._deliver(handler, message)

    def on_connect(self, hook: Callable[[], None]) -> None:
        self._connect_hooks.append(hook)
        if self._running:
            hook()

    def on_stop(self, hook: Callable[[], None]) -> None:
        self._stop_hooks.append(hook)

    @property
    def connected(self) -> bool:
        return True

    def health(self) -> BusHealth:
        with self._lock:
            return BusHealth(
                "in-process",
                True,
                1,
                self._published,
                self._received,
                handler_errors=self._handler_errors,
            )

    async def run(self, stop: asyncio.Event) -> None:
        self._running = True
        for hook in list(self._connect_hooks):
            hook()
        try:
            await stop.wait()
        finally:
            for hook in list(self._stop_hooks):
                hook()
            self._running = False


class FanoutBus:
    """Several buses as one: publish to all, receive from all (the broker and the local socket).

    ``ahg run`` and ``ahg demo --mqtt`` serve their own console on a
    :class:`~controller.io.local_bus.LocalBusServer` next to the broker, with
    one bridge: each message is encoded once and published to every bus.
    ``connected`` and ``health`` are the first (primary) bus's. Stop hooks
    run once, before any bus stops, so their last words reach every bus.
    """

    def __init__(self, primary: Bus, *others: Bus) -> None:
        self.buses: tuple[Bus, ...] = (primary, *others)
        self._stop_hooks: list[Callable[[], None]] = []
        self._only = threading.local()

    def publish(
        self,
        topic: str,
        payload: bytes,
        *,
        qos: int = 0,
        retain: bool = False,
        latest_only: bool = False,
    ) -> None:
        only = getattr(self._only, "bus", None)
        for bus in self.buses if only is None else (only,):
            bus.publish(topic, payload, qos=qos, retain=retain, latest_only=latest_only)

    def subscribe(self, pattern: str, handler: Handler, *, qos: int = 0) -> None:
        for bus in self.buses:
            bus.subscribe(pattern, handler, qos=qos)

    def on_connect(self, hook: Callable[[], None]) -> None:
        """``hook`` after each bus's (re)connection; what it publishes goes to that bus
        only (a broker reconnecting must not repeat the status on the local socket)."""
        for bus in self.buses:
            bus.on_connect(functools.partial(self._connected_hook, bus, hook))

    def _connected_hook(self, bus: Bus, hook: Callable[[], None]) -> None:
        self._only.bus = bus
        try:
            hook()
        finally:
            self._only.bus = None

    def on_stop(self, hook: Callable[[], None]) -> None:
        self._stop_hooks.append(hook)

    def wants(self, topic: str) -> bool:
        """Whether any bus may deliver ``topic`` (a bus without ``wants`` always may)."""
        return any(bus_wants(bus, topic) for bus in self.buses)

    @property
    def connected(self) -> bool:
        return self.buses[0].connected

    def health(self) -> BusHealth:
        return self.buses[0].health()

    async def run(self, stop: asyncio.Event) -> None:
        inner = asyncio.Event()
        async with asyncio.TaskGroup() as tg:
            for i, bus in enumerate(self.buses):
                tg.create_task(bus.run(inner), name=f"bus-{i}")
            try:
                await stop.wait()
            finally:
                for hook in list(self._stop_hooks):
                    try:
                        hook()
                    except Exception:
                        log.exception("bus stop hook %r failed", hook)
                inner.set()


def bus_wants(bus: Bus, topic: str) -> bool:
    """Whether ``bus`` may deliver ``topic`` to anyone: its ``wants(topic)`` if it has
    one (the local socket knows its subscribers), else ``True`` (a broker's are unknown)."""
    wants = getattr(bus, "wants", None)
    return True if wants is None else bool(wants(topic))
