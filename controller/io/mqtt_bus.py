"""The MQTT backend of :class:`~controller.io.bus.Bus`, on aiomqtt (``>=2.5.1,<3``).

aiomqtt does not reconnect by itself (docs/architecture.md, "Threads"), so :meth:`MqttBus.run` is
one supervisor that reuses a single ``aiomqtt.Client`` in a retry loop with
capped exponential backoff and, after each connection, subscribes again and
runs the ``on_connect`` hooks. Each connection lives in one ``TaskGroup``
with two named tasks: the reader (``async for`` over the client's messages,
dispatching to handlers) and the writer (draining the outgoing queues).

The socket gets ``TCP_NODELAY``: without it Nagle plus delayed ACK gave
40-80 ms stalls on loopback. Publishing only enqueues (see the rules in
:mod:`controller.io.bus`), and the blocking part of connecting runs in
aiomqtt's executor thread, so a broker outage never stalls the 90 Hz loop:
during it, latest-only topics keep just their newest message and reliable
ones wait in a bounded FIFO.

aiomqtt and paho exceptions stay inside this module: :meth:`MqttBus.run`
only returns when ``stop`` is set; failures are logged, counted and shown in
:meth:`MqttBus.health`.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import random
import socket
import ssl
import threading
import urllib.parse
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import aiomqtt
from paho.mqtt.subscribeoptions import SubscribeOptions

from controller.core.errors import InputError
from controller.io.bus import (
    BusHealth,
    BusHooks,
    BusMessage,
    Handler,
    Subscriptions,
    ThreadSafeWake,
)

__all__ = ["BrokerConfig", "MqttBus"]

log = logging.getLogger("ahg.mqtt")

RELIABLE_QUEUE_LEN = 2048
"""Reliable messages (acks, events, status) kept during an outage before the oldest go."""


@dataclass(frozen=True, slots=True)
class BrokerConfig:
    """How to reach the broker.

    Build it with :meth:`from_url`: ``mqtt://[user[:password]@]host[:port]``
    (default port 1883) or ``mqtts://...`` (TLS, default port 8883). TLS
    verifies the broker against ``ca_file`` (or the system store); a client
    certificate is ``cert_file`` + ``key_file``. ``tls_insecure`` skips the
    host-name check (self-signed test brokers only). The defaults are the
    loopback broker without credentials.
    """

    host: str = "127.0.0.1"
    port: int = 1883
    username: str | None = None
    password: str | None = field(default=None, repr=False)
    tls: bool = False
    ca_file: str | None = None
    cert_file: str | None = None
    key_file: str | None = None
    tls_insecure: bool = False
    client_id: str | None = None
    keepalive_s: int = 10
    mqtt_v5: bool = True
    connect_timeout_s: float = 5.0
    backoff_initial_s: float = 0.1
    backoff_max_s: float = 5.0

    @staticmethod
    def from_url(url: str, **options: object) -> BrokerConfig:
        """Parse a broker URL; ``options`` override fields (credentials, TLS files...)."""
        parsed = urllib.parse.urlsplit(url if "://" in url else f"mqtt://{url}")
        if parsed.scheme not in ("mqtt", "mqtts", "tcp", "ssl"):
            raise InputError(f"broker URL {url!r}: scheme must be mqtt:// or mqtts://")
        tls = parsed.scheme in ("mqtts", "ssl")
        try:
            port = parsed.port
        except ValueError:
            raise InputError(f"broker URL {url!r}: the port must be a number 1-65535") from None
        if not parsed.hostname:
            raise InputError(f"broker URL {url!r}: no host name")
        if parsed.path not in ("", "/") or parsed.query:
            raise InputError(
                f"broker URL {url!r}: expected no path or query; the room is "
                "given separately (--room)"
            )
        config = BrokerConfig(
            host=parsed.hostname,
            port=port or (8883 if tls else 1883),
            username=urllib.parse.unquote(parsed.username) if parsed.username else None,
            password=urllib.parse.unquote(parsed.password) if parsed.password else None,
            tls=tls,
        )
        clean = {k: v for k, v in options.items() if v is not None}
        try:
            return replace(config, **clean)  # type: ignore[arg-type]
        except TypeError as exc:
            raise InputError(f"broker options: {exc}") from None

    @property
    def url(self) -> str:
        """The URL without credentials (for logs and ``state``)."""
        return f"{'mqtts' if self.tls else 'mqtt'}://{self.host}:{self.port}"

    def tls_context(self) -> ssl.SSLContext | None:
        if not self.tls:
            return None
        try:
            context = ssl.create_default_context(cafile=self.ca_file)
            if self.cert_file:
                context.load_cert_chain(self.cert_file, self.key_file)
        except (OSError, ssl.SSLError) as exc:
            raise InputError(f"broker TLS files: {exc}") from None
        if self.tls_insecure:
            context.check_hostname = False
        return context


class _Pending:
    """The two outgoing queues (see :mod:`controller.io.bus`), guarded by one lock."""

    def __init__(self, maxlen: int) -> None:
        self.lock = threading.Lock()
        self.latest: dict[str, tuple[bytes, int, bool]] = {}
        self.fifo: deque[tuple[str, bytes, int, bool]] = deque()
        self.maxlen = maxlen
        self.dropped = 0
        self.superseded = 0

    def put(self, topic: str, payload: bytes, qos: int, retain: bool, latest_only: bool) -> None:
        with self.lock:
            if latest_only:
                if topic in self.latest:
                    self.superseded += 1
                    del self.latest[topic]  # re-insert at the end: oldest topic first
                self.latest[topic] = (payload, qos, retain)
            else:
                if len(self.fifo) >= self.maxlen:
                    self.fifo.popleft()
                    self.dropped += 1
                self.fifo.append((topic, payload, qos, retain))

    def pop(self) -> tuple[str, bytes, int, bool, bool] | None:
        """The next message: reliable ones first (acks must not wait behind state)."""
        with self.lock:
            if self.fifo:
                return (*self.fifo.popleft(), False)
            if self.latest:
                topic = next(iter(self.latest))
                payload, qos, retain = self.latest.pop(topic)
                return (topic, payload, qos, retain, True)
            return None

    def push_front(self, item: tuple[str, bytes, int, bool, bool]) -> None:
        """Give an unsent message back (the connection dropped while sending it)."""
        topic, payload, qos, retain, latest_only = item
        with self.lock:
            if latest_only:
                self.latest.setdefault(topic, (payload, qos, retain))
            else:
                self.fifo.appendleft((topic, payload, qos, retain))

    def __len__(self) -> int:
        with self.lock:
            return len(self.fifo) + len(self.latest)


SHUTDOWN_FLUSH_S = 5.0
"""How long a stopping bus waits for its writer to send what is queued (the offline status)."""


class MqttBus:
    """A :class:`~controller.io.bus.Bus` on a real broker. Call :meth:`run` in a task.

    ``will`` is the Last Will (topic, payload), published retained by the
    broker when this client vanishes without disconnecting.
    """

    def __init__(
        self,
        config: BrokerConfig,
        *,
        will: tuple[str, bytes] | None = None,
        queue_len: int = RELIABLE_QUEUE_LEN,
    ) -> None:
        self.config = config
        self.will = will
        self._pending = _Pending(queue_len)
        self._subs = Subscriptions(log)
        self._hooks = BusHooks(log, "MQTT hook")
        self._wake: ThreadSafeWake | None = None
        self._connected = False
        self._connects = 0
        self._published = 0
        self._received = 0
        self._handler_errors = 0
        self._last_error = ""
        self._closing = False
        self._tls_context = config.tls_context()  # fail early on bad TLS files

    # --- Bus -------------------------------------------------------------------------
    def publish(
        self,
        topic: str,
        payload: bytes,
        *,
        qos: int = 0,
        retain: bool = False,
        latest_only: bool = False,
    ) -> None:
        self._pending.put(topic, bytes(payload), qos, retain, latest_only)
        self._kick()

    def _kick(self) -> None:
        # Already set: the writer has not cleared it yet, and it drains after clearing.
        if (wake := self._wake) is not None and not wake.event.is_set():
            wake.set()

    def subscribe(self, pattern: str, handler: Handler, *, qos: int = 0) -> None:
        """Register before :meth:`run`, or at any time: it takes effect on the next connect."""
        self._subs.add(pattern, handler, qos)

    def on_connect(self, hook: Callable[[], None]) -> None:
        self._hooks.connect.append(hook)

    def on_stop(self, hook: Callable[[], None]) -> None:
        self._hooks.stop.append(hook)

    @property
    def connected(self) -> bool:
        return self._connected

    def health(self) -> BusHealth:
        p = self._pending
        return BusHealth(
            "mqtt",
            self._connected,
            self._connects,
            self._published,
            self._received,
            p.dropped,
            p.superseded,
            len(p),
            self._handler_errors,
            self._last_error,
        )

    # --- the supervisor ----------------------------------------------------------------
    def _client(self) -> aiomqtt.Client:
        c = self.config
        will = None
        if self.will is not None:
            will = aiomqtt.Will(self.will[0], self.will[1], qos=1, retain=True)
        identifier = c.client_id or f"ahg-{os.getpid()}-{random.getrandbits(24):06x}"
        return aiomqtt.Client(
            c.host,
            c.port,
            username=c.username,
            password=c.password,
            identifier=identifier,
            will=will,
            keepalive=c.keepalive_s,
            timeout=c.connect_timeout_s,
            tls_context=self._tls_context,
            tls_insecure=c.tls_insecure if c.tls else None,
            socket_options=[(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)],
            protocol=aiomqtt.ProtocolVersion.V5 if c.mqtt_v5 else aiomqtt.ProtocolVersion.V311,
            clean_session=None if c.mqtt_v5 else True,
        )

    async def run(self, stop: asyncio.Event) -> None:
        """Keep one client connected until ``stop`` is set; reconnect with capped backoff."""
        self._wake = ThreadSafeWake()
        self._wake.bind(asyncio.get_running_loop())
        if len(self._pending):
            self._wake.set()
        client = self._client()
        c = self.config
        backoff = c.backoff_initial_s
        try:
            while not stop.is_set():
                try:
                    await self._session(client, stop)
                    backoff = c.backoff_initial_s
                except* aiomqtt.MqttError as group:
                    self._note_failure(group.exceptions[0])
                except* OSError as group:
                    self._note_failure(group.exceptions[0])
                finally:
                    self._connected = False
                if stop.is_set():
                    break
                delay = backoff * random.uniform(0.8, 1.2)
                backoff = min(c.backoff_max_s, backoff * 2.0)
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(stop.wait(), delay)
        finally:
            self._connected = False
            self._wake = None

    def _note_failure(self, exc: BaseException) -> None:
        message = str(exc) or type(exc).__name__
        if message != self._last_error:
            log.warning("MQTT %s: %s; retrying", self.config.url, message)
        self._last_error = message

    async def _session(self, client: aiomqtt.Client, stop: asyncio.Event) -> None:
        """One connection: subscribe, hooks, then reader and writer until it ends."""
        async with client:
            self._closing = False
            self._connected = True
            self._connects += 1
            if self._last_error or self._connects > 1:
                log.info("MQTT connected to %s (connection %d)", self.config.url, self._connects)
            self._last_error = ""
            for pattern, qos in self._subs.patterns():
                if self.config.mqtt_v5:
                    await client.subscribe(
                        pattern, options=SubscribeOptions(qos=qos, retainAsPublished=True)
                    )
                else:
                    await client.subscribe(pattern, qos=qos)
            self._hooks.run(self._hooks.connect)
            async with asyncio.TaskGroup() as tg:
                reader = tg.create_task(self._reader(client), name="mqtt-reader")
                writer = tg.create_task(self._writer(client), name="mqtt-writer")
                await stop.wait()
                # Shutdown: queue the last words, let the writer send what is queued and
                # leave its loop (not only cancellation: Python 3.11's wait_for, used inside
                # aiomqtt, can swallow a cancel that races a completed publish).
                self._hooks.run(self._hooks.stop)
                self._closing = True
                assert self._wake is not None
                self._wake.set()
                # The last words are QoS 1 (the retained offline status): up to 5 s for
                # their PUBACK, which a loaded machine can take well over 1 s to see.
                done, _ = await asyncio.wait({writer}, timeout=SHUTDOWN_FLUSH_S)
                if not done:
                    log.warning(
                        "MQTT %s: the last messages were not sent within %.0f s of the stop",
                        self.config.url,
                        SHUTDOWN_FLUSH_S,
                    )
                writer.cancel()
                reader.cancel()

    async def _reader(self, client: aiomqtt.Client) -> None:
        async for message in client.messages:
            self._received += 1
            payload = message.payload
            if isinstance(payload, str):
                payload = payload.encode()
            elif not isinstance(payload, bytes | bytearray):
                payload = b"" if payload is None else str(payload).encode()
            msg = BusMessage(message.topic.value, bytes(payload), message.qos, bool(message.retain))
            self._handler_errors += self._subs.dispatch(msg)

    async def _writer(self, client: aiomqtt.Client) -> None:
        assert self._wake is not None
        wake = self._wake.event
        while not self._closing:
            await wake.wait()
            wake.clear()
            await self._send_pending(client)

    async def _send_pending(self, client: aiomqtt.Client) -> None:
        while (item := self._pending.pop()) is not None:
            topic, payload, qos, retain, _latest = item
            try:
                await client.publish(topic, payload, qos=qos, retain=retain)
            except BaseException:
                self._pending.push_front(item)
                raise
            self._published += 1
