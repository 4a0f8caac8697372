"""A local transport for the bus: the same topics and payload bytes as MQTT over a Unix socket.

Without a broker (``ahg demo``'s embedded default, ``ahg run``'s own console)
the console still runs in a process of its own and talks to the controller
exactly as it would over MQTT: it subscribes to ``state``, ``events``,
``cmd/ack``, ``status`` and ``params`` and publishes ``cmd/*``. Only the
transport differs. :class:`LocalBusServer` (in the controller) and
:class:`LocalBusClient` (in the console) are both :class:`~controller.io.bus.Bus`
backends, so the bridge and the console cannot tell them from MQTT.

Why a Unix stream socket (and not a ``multiprocessing`` pipe or shared
memory): a pipe's ``send`` blocks when the reader stops reading, so a
console hung by SIGSTOP would stall the loop; a socket can be written
without blocking and its backlog bounded here. The server never waits for a
client: each client has its own outbox (newest-wins topics keep one message,
reliable ones a bounded FIFO that drops oldest, counted), and nothing more is
written to a client whose unsent bytes exceed :data:`HIGH_WATER_BYTES`. A
killed client is a closed socket; a stopped one only loses its own
messages. The socket file is created mode 0600 in a private directory (the
console commands the robot), and it works whether the console is a child
process or attached later with ``ahg console --local PATH``.

Wire format (:func:`encode_frame` / :func:`decode_frames`, no I/O), one frame
per message::

    u8 kind (1 publish, 2 subscribe) | u8 flags (bit 0 retain, bits 1-2 QoS)
    | u16 topic length | u32 payload length | topic (UTF-8) | payload

A subscribe frame carries the topic filter and an empty payload. Retained
messages are kept by the server and sent to each new matching subscription,
as a broker does.

The server runs in the controller's asyncio loop (the loop's own thread):
``publish`` from the tick only appends to the outboxes and schedules one
flush, which runs after the tick, between ticks.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import struct
import tempfile
import threading
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

from controller.io.bus import (
    BusHealth,
    BusHooks,
    BusMessage,
    Handler,
    Subscriptions,
    ThreadSafeWake,
)
from controller.io.payloads import topic_matches

__all__ = [
    "HIGH_WATER_BYTES",
    "KIND_PUBLISH",
    "KIND_SUBSCRIBE",
    "MAX_PAYLOAD_BYTES",
    "Frame",
    "FrameError",
    "LocalBusClient",
    "LocalBusServer",
    "decode_frames",
    "default_socket_path",
    "encode_frame",
]

log = logging.getLogger("ahg.localbus")

KIND_PUBLISH = 1
KIND_SUBSCRIBE = 2
_HEADER = struct.Struct("!BBHI")
MAX_PAYLOAD_BYTES = 1 << 20
"""Largest frame payload (1 MiB); the largest real message, ``state``, is ~3 KB."""

HIGH_WATER_BYTES = 256 * 1024
"""Unsent bytes above which the server stops writing to a client (it is not reading)."""

RELIABLE_QUEUE_LEN = 1024
"""Reliable messages (acks, events, status) kept per client before the oldest go."""


class FrameError(ValueError):
    """A malformed frame on the local socket (the connection is closed)."""


class Frame(NamedTuple):
    kind: int
    topic: str
    payload: bytes
    qos: int = 0
    retain: bool = False


def encode_frame(
    kind: int, topic: str, payload: bytes = b"", *, qos: int = 0, retain: bool = False
) -> bytes:
    """One frame (see the module docstring)."""
    raw_topic = topic.encode()
    if len(raw_topic) > 0xFFFF:
        raise FrameError(f"topic of {len(raw_topic)} bytes is too long")
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise FrameError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD_BYTES}")
    flags = (1 if retain else 0) | ((qos & 3) << 1)
    return _HEADER.pack(kind, flags, len(raw_topic), len(payload)) + raw_topic + bytes(payload)


def decode_frames(buffer: bytearray) -> list[Frame]:
    """Every complete frame at the start of ``buffer``, removed from it. Raises
    :class:`FrameError` on a frame that cannot be valid (unknown kind, oversize,
    topic not UTF-8)."""
    frames = []
    offset = 0
    n = len(buffer)
    while n - offset >= _HEADER.size:
        kind, flags, topic_len, payload_len = _HEADER.unpack_from(buffer, offset)
        if kind not in (KIND_PUBLISH, KIND_SUBSCRIBE):
            raise FrameError(f"unknown frame kind {kind}")
        if payload_len > MAX_PAYLOAD_BYTES:
            raise FrameError(f"frame payload of {payload_len} bytes exceeds {MAX_PAYLOAD_BYTES}")
        end = offset + _HEADER.size + topic_len + payload_len
        if end > n:
            break
        start = offset + _HEADER.size
        try:
            topic = bytes(buffer[start : start + topic_len]).decode()
        except UnicodeDecodeError:
            raise FrameError("frame topic is not UTF-8") from None
        payload = bytes(buffer[start + topic_len : end])
        frames.append(Frame(kind, topic, payload, (flags >> 1) & 3, bool(flags & 1)))
        offset = end
    del buffer[:offset]
    return frames


def default_socket_path(room: str) -> Path:
    """A fresh private path for the controller's socket (``$XDG_RUNTIME_DIR`` or /tmp)."""
    base = os.environ.get("XDG_RUNTIME_DIR") or None
    folder = Path(tempfile.mkdtemp(prefix="ahg-", dir=base))
    folder.chmod(0o700)
    return folder / f"{room}.sock"


class _Outbox:
    """Outgoing frames of one connection: newest-wins by topic plus a bounded FIFO."""

    def __init__(self, maxlen: int = RELIABLE_QUEUE_LEN) -> None:
        self.lock = threading.Lock()
        self.latest: dict[str, bytes] = {}
        self.fifo: deque[bytes] = deque()
        self.maxlen = maxlen
        self.dropped = 0
        self.superseded = 0

    def put(self, topic: str, frame: bytes, latest_only: bool) -> None:
        with self.lock:
            if latest_only:
                if self.latest.pop(topic, None) is not None:
                    self.superseded += 1
                self.latest[topic] = frame
            else:
                if len(self.fifo) >= self.maxlen:
                    self.fifo.popleft()
                    self.dropped += 1
                self.fifo.append(frame)

    def take(self) -> bytes:
        """Everything queued, reliable first (acks must not wait behind state)."""
        with self.lock:
            if not self.fifo and not self.latest:
                return b""
            data = b"".join(self.fifo) + b"".join(self.latest.values())
            self.fifo.clear()
            self.latest.clear()
            return data

    def __len__(self) -> int:
        with self.lock:
            return len(self.fifo) + len(self.latest)


class _Connection(asyncio.Protocol):
    """One console attached to the server."""

    def __init__(self, server: LocalBusServer) -> None:
        self.server = server
        self.transport: asyncio.Transport | None = None
        self.buffer = bytearray()
        self.filters: list[str] = []
        self.outbox = _Outbox()

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        assert isinstance(transport, asyncio.Transport)
        self.transport = transport
        self.server._attach(self)

    def connection_lost(self, exc: Exception | None) -> None:
        self.server._detach(self)
        self.transport = None

    def data_received(self, data: bytes) -> None:
        self.buffer += data
        try:
            frames = decode_frames(self.buffer)
        except FrameError as exc:
            log.warning("local bus: %s; closing that connection", exc)
            if self.transport is not None:
                self.transport.close()
            return
        for frame in frames:
            self.server._from_client(self, frame)

    def wants(self, topic: str) -> bool:
        return any(topic_matches(f, topic) for f in self.filters)

    def flush(self) -> None:
        transport = self.transport
        if transport is None or transport.is_closing():
            return
        if transport.get_write_buffer_size() > HIGH_WATER_BYTES:
            return  # not reading (stopped, hung): keep only what the outbox bounds
        data = self.outbox.take()
        if data:
            transport.write(data)


class LocalBusServer:
    """The controller's end: a :class:`~controller.io.bus.Bus` served on a Unix socket.

    Local handlers (the bridge's ``cmd/+``) receive what clients publish;
    clients receive what is published here and by other clients, per their
    subscriptions. See the module docstring for the rules.
    """

    def __init__(self, path: str | os.PathLike[str], *, remove_dir: bool = False) -> None:
        self.path = Path(path)
        self.remove_dir = remove_dir
        self._subs = Subscriptions(log)
        self._retained: dict[str, bytes] = {}
        self._clients: list[_Connection] = []
        self._hooks = BusHooks(log)
        self._lock = threading.Lock()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._loop_thread: int | None = None
        self._flush_scheduled = False
        self._server: asyncio.AbstractServer | None = None
        self._serving = False
        self._accepted = 0
        self._published = 0
        self._received = 0
        self._handler_errors = 0
        self._gone_dropped = 0
        self._gone_superseded = 0

    # --- Bus -----------------------------------------------------------------------
    def publish(
        self,
        topic: str,
        payload: bytes,
        *,
        qos: int = 0,
        retain: bool = False,
        latest_only: bool = False,
    ) -> None:
        frame = encode_frame(KIND_PUBLISH, topic, payload, qos=qos, retain=retain)
        with self._lock:
            self._published += 1
            if retain:
                if payload:
                    self._retained[topic] = frame
                else:
                    self._retained.pop(topic, None)
            clients = list(self._clients)
        for client in clients:
            if client.wants(topic):
                client.outbox.put(topic, frame, latest_only)
        if clients:
            self._schedule_flush()

    def subscribe(self, pattern: str, handler: Handler, *, qos: int = 0) -> None:
        self._subs.add(pattern, handler, qos)

    def on_connect(self, hook: Callable[[], None]) -> None:
        self._hooks.connect.append(hook)
        if self._serving:
            hook()

    def on_stop(self, hook: Callable[[], None]) -> None:
        self._hooks.stop.append(hook)

    @property
    def connected(self) -> bool:
        return self._serving

    def wants(self, topic: str) -> bool:
        """Whether any attached client subscribes to ``topic`` (publishers may skip
        encoding a message nobody reads)."""
        with self._lock:
            clients = list(self._clients)
        return any(c.wants(topic) for c in clients)

    @property
    def clients(self) -> int:
        """Consoles attached now."""
        with self._lock:
            return len(self._clients)

    def health(self) -> BusHealth:
        with self._lock:
            clients = list(self._clients)
            dropped = self._gone_dropped + sum(c.outbox.dropped for c in clients)
            superseded = self._gone_superseded + sum(c.outbox.superseded for c in clients)
            queued = sum(len(c.outbox) for c in clients)
            return BusHealth(
                "local",
                self._serving,
                self._accepted,
                self._published,
                self._received,
                dropped,
                superseded,
                queued,
                self._handler_errors,
            )

    async def run(self, stop: asyncio.Event) -> None:
        """Serve on :attr:`path` until ``stop``; the socket file is removed on the way out."""
        self._loop = asyncio.get_running_loop()
        self._loop_thread = threading.get_ident()
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()
        old_umask = os.umask(0o177)
        try:
            self._server = await self._loop.create_unix_server(
                lambda: _Connection(self), str(self.path)
            )
        finally:
            os.umask(old_umask)
        self._serving = True
        self._hooks.run(self._hooks.connect)
        try:
            await stop.wait()
        finally:
            self._hooks.run(self._hooks.stop)
            self._flush()  # the last words (retained offline status) go out now
            self._serving = False
            self._server.close()
            with self._lock:
                clients = list(self._clients)
            for client in clients:
                if client.transport is not None:
                    client.transport.close()
            with contextlib.suppress(Exception):
                await asyncio.wait_for(self._server.wait_closed(), 1.0)
            with contextlib.suppress(FileNotFoundError):
                self.path.unlink()
            if self.remove_dir:
                with contextlib.suppress(OSError):
                    self.path.parent.rmdir()

    @classmethod
    def private(cls, room: str) -> LocalBusServer:
        """A server on a fresh private path (:func:`default_socket_path`), whose
        directory is removed when it stops."""
        return cls(default_socket_path(room), remove_dir=True)

    # --- internals (the asyncio loop's thread) ---------------------------------------
    def _schedule_flush(self) -> None:
        if self._flush_scheduled or self._loop is None:
            return
        self._flush_scheduled = True
        if threading.get_ident() == self._loop_thread:
            self._loop.call_soon(self._flush)
        else:
            try:
                self._loop.call_soon_threadsafe(self._flush)
            except RuntimeError:  # loop closed
                self._flush_scheduled = False

    def _flush(self) -> None:
        self._flush_scheduled = False
        with self._lock:
            clients = list(self._clients)
        for client in clients:
            client.flush()

    def _attach(self, client: _Connection) -> None:
        with self._lock:
            self._clients.append(client)
            self._accepted += 1

    def _detach(self, client: _Connection) -> None:
        with self._lock:
            if client in self._clients:
                self._clients.remove(client)
                self._gone_dropped += client.outbox.dropped
                self._gone_superseded += client.outbox.superseded

    def _from_client(self, client: _Connection, frame: Frame) -> None:
        if frame.kind == KIND_SUBSCRIBE:
            client.filters.append(frame.topic)
            with self._lock:
                retained = [(t, f) for t, f in self._retained.items()]
            for topic, raw in retained:
                if topic_matches(frame.topic, topic):
                    client.outbox.put(topic, raw, False)
            self._schedule_flush()
            return
        with self._lock:
            self._received += 1
            if frame.retain:
                raw = encode_frame(KIND_PUBLISH, frame.topic, frame.payload, retain=True)
                if frame.payload:
                    self._retained[frame.topic] = raw
                else:
                    self._retained.pop(frame.topic, None)
            others = [c for c in self._clients if c is not client]
        message = BusMessage(frame.topic, frame.payload, frame.qos, frame.retain)
        errors = self._subs.dispatch(message)
        if errors:
            with self._lock:
                self._handler_errors += errors
        raw_frame = encode_frame(
            KIND_PUBLISH, frame.topic, frame.payload, qos=frame.qos, retain=frame.retain
        )
        for other in others:
            if other.wants(frame.topic):
                other.outbox.put(frame.topic, raw_frame, False)
        if others:
            self._schedule_flush()


class LocalBusClient:
    """The console's end: a :class:`~controller.io.bus.Bus` attached to a :class:`LocalBusServer`.

    Reconnects on its own (0.1 s doubling to 2 s) and subscribes again after
    each connection; handlers run on this client's asyncio loop and must
    only enqueue.
    """

    def __init__(
        self, path: str | os.PathLike[str], *, backoff_s: float = 0.1, backoff_max_s: float = 2.0
    ) -> None:
        self.path = Path(path)
        self.backoff_s = backoff_s
        self.backoff_max_s = backoff_max_s
        self._subs = Subscriptions(log)
        self._hooks = BusHooks(log)
        self._outbox = _Outbox()
        self._wake: ThreadSafeWake | None = None
        self._connected = False
        self._connects = 0
        self._published = 0
        self._received = 0
        self._handler_errors = 0
        self._last_error = ""

    def publish(
        self,
        topic: str,
        payload: bytes,
        *,
        qos: int = 0,
        retain: bool = False,
        latest_only: bool = False,
    ) -> None:
        frame = encode_frame(KIND_PUBLISH, topic, payload, qos=qos, retain=retain)
        self._outbox.put(topic, frame, latest_only)
        self._published += 1
        self._kick()

    def _kick(self) -> None:
        if (wake := self._wake) is not None:
            wake.set()

    def subscribe(self, pattern: str, handler: Handler, *, qos: int = 0) -> None:
        """Register before :meth:`run` (or at any time: sent on the next connection)."""
        self._subs.add(pattern, handler, qos)

    def on_connect(self, hook: Callable[[], None]) -> None:
        self._hooks.connect.append(hook)

    def on_stop(self, hook: Callable[[], None]) -> None:
        self._hooks.stop.append(hook)

    @property
    def connected(self) -> bool:
        return self._connected

    def health(self) -> BusHealth:
        o = self._outbox
        return BusHealth(
            "local",
            self._connected,
            self._connects,
            self._published,
            self._received,
            o.dropped,
            o.superseded,
            len(o),
            self._handler_errors,
            self._last_error,
        )

    async def run(self, stop: asyncio.Event) -> None:
        self._wake = ThreadSafeWake()
        self._wake.bind(asyncio.get_running_loop())
        backoff = self.backoff_s
        try:
            while not stop.is_set():
                try:
                    reader, writer = await asyncio.open_unix_connection(str(self.path))
                except OSError as exc:
                    message = f"{self.path}: {exc.strerror or exc}"
                    if message != self._last_error:
                        log.warning("local bus %s; retrying", message)
                    self._last_error = message
                else:
                    backoff = self.backoff_s
                    await self._session(reader, writer, stop)
                if stop.is_set():
                    break
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(stop.wait(), backoff)
                backoff = min(self.backoff_max_s, backoff * 2.0)
        finally:
            self._connected = False
            self._wake = None

    async def _session(
        self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter, stop: asyncio.Event
    ) -> None:
        self._connected = True
        self._connects += 1
        self._last_error = ""
        assert self._wake is not None
        wake = self._wake.event
        try:
            for pattern, _qos in self._subs.patterns():
                writer.write(encode_frame(KIND_SUBSCRIBE, pattern))
            self._hooks.run(self._hooks.connect)
            wake.set()
            read_task = asyncio.create_task(self._read(reader), name="localbus-reader")
            stop_task = asyncio.create_task(stop.wait(), name="localbus-stop")
            try:
                while not read_task.done() and not stop.is_set():
                    wake_task = asyncio.create_task(wake.wait(), name="localbus-wake")
                    await asyncio.wait(
                        {read_task, stop_task, wake_task}, return_when=asyncio.FIRST_COMPLETED
                    )
                    wake_task.cancel()
                    wake.clear()
                    data = self._outbox.take()
                    if data:
                        writer.write(data)
                        await writer.drain()
                if stop.is_set():
                    self._hooks.run(self._hooks.stop)
                    data = self._outbox.take()
                    if data:
                        writer.write(data)
                        with contextlib.suppress(Exception):
                            await asyncio.wait_for(writer.drain(), 1.0)
            finally:
                read_task.cancel()
                stop_task.cancel()
                with contextlib.suppress(BaseException):
                    await read_task
        except (OSError, FrameError) as exc:
            self._last_error = str(exc)
            log.warning("local bus connection lost: %s", exc)
        finally:
            self._connected = False
            writer.close()
            with contextlib.suppress(Exception):
                await writer.wait_closed()

    async def _read(self, reader: asyncio.StreamReader) -> None:
        buffer = bytearray()
        while True:
            chunk = await reader.read(65536)
            if not chunk:
                return
            buffer += chunk
            for frame in decode_frames(buffer):
                if frame.kind != KIND_PUBLISH:
                    continue
                self._received += 1
                self._handler_errors += self._subs.dispatch(
                    BusMessage(frame.topic, frame.payload, frame.qos, frame.retain)
                )
