"""`SerialRobotLink`: the robot over a serial line, opened by URL.

The driver only moves bytes; framing is :mod:`controller.io.protocol`. It
opens ``url`` with :func:`serial.serial_for_url` (``/dev/rfcomm0``,
``/dev/ttyUSB0``, ``socket://host:port``, a pty path, ``loop://``) at 9600 8N1
by default and runs two threads:

- ``ahg-serial-tx`` owns the connection: opens the port (capped exponential
  backoff while it is missing), writes the newest command as soon as
  :meth:`send` hands it over, and reconnects after any error. Only the latest
  command is ever written; one not yet written when a newer one arrives is
  dropped. Writes have a timeout, so a stalled Bluetooth link cannot block
  anything but this thread.
- ``ahg-serial-rx`` (one per connection) reads status frames from the robot
  and updates :class:`~controller.ports.link.LinkHealth`.

Safety:

- A stop frame is sent on :meth:`stop`, on :meth:`close`, for any non-finite
  speed, as the first frame after every (re)connect, and instead of any
  command older than ``stale_command_s`` (a loop that stalls never has its
  last command replayed).
- The driver never repeats a command on its own: if the caller stops
  calling :meth:`send`, the robot's 250 ms watchdog stops the motors.
- No exception from pyserial or the OS escapes: errors become reconnects and
  the ``detail`` of the health.

Asyncio: ``async with SerialRobotLink(url) as link`` starts the threads and
closes (stop frame, join) on exit; :meth:`statuses` is an async iterator of
status frames bridged from the reader thread with
``loop.call_soon_threadsafe``. :meth:`send`, :meth:`stop` and :meth:`health`
are cheap, thread-safe and never block on I/O.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import socket
import threading
import time
from collections import deque
from collections.abc import AsyncIterator, Callable
from typing import Any

import serial

from controller.core.wheels import ELEGOO_V4, WheelMapping, mps_to_command
from controller.io.protocol import DriveFrame, Frame, StatusFrame, StopFrame, StreamDecoder, encode
from controller.ports.link import LinkHealth

__all__ = ["SerialRobotLink"]

SentCallback = Callable[[int, int, float, float], None]
"""``on_sent(seq, n_bytes, t_command_s, t_written_s)``, called from the tx thread."""
StatusCallback = Callable[[StatusFrame, float], None]
"""``on_status(frame, t_received_s)``, called from the rx thread."""

_STOP = "stop"


class SerialRobotLink:
    """A :class:`~controller.ports.link.RobotLink` over pyserial. See the module docstring."""

    def __init__(
        self,
        url: str,
        *,
        baudrate: int = 9600,
        mapping: WheelMapping = ELEGOO_V4,
        write_timeout_s: float = 0.05,
        stale_command_s: float = 0.2,
        reconnect_min_s: float = 0.05,
        reconnect_max_s: float = 0.5,
        clock: Callable[[], float] = time.monotonic,
        opener: Callable[..., Any] = serial.serial_for_url,
        on_sent: SentCallback | None = None,
        on_status: StatusCallback | None = None,
    ) -> None:
        if baudrate <= 0:
            raise ValueError(f"baudrate must be > 0, got {baudrate}")
        if not 0 < reconnect_min_s <= reconnect_max_s:
            raise ValueError("need 0 < reconnect_min_s <= reconnect_max_s")
        self.url = url
        self.baudrate = baudrate
        self.mapping = mapping
        self.write_timeout_s = write_timeout_s
        self.stale_command_s = stale_command_s
        self.reconnect_min_s = reconnect_min_s
        self.reconnect_max_s = reconnect_max_s
        self._clock = clock
        self._opener = opener
        self._on_sent = on_sent
        self._on_status = on_status

        self._cond = threading.Condition()
        # (kind, left_cmd, right_cmd, t_command): the newest command not yet written.
        self._pending: tuple[str, int, int, float] | None = None
        self._closing = False
        self._started = False
        self._tx_thread: threading.Thread | None = None

        self._connected = False
        self._ever_connected = False
        self._reconnects = 0
        self._seq = 0
        self._frames_sent = 0
        self._write_timeouts = 0
        self._tx_bytes = 0
        self._rx_bytes = 0
        self._host_crc_errors = 0
        self._host_frame_errors = 0
        self._robot_crc_errors = 0
        self._robot_rx_frames = 0
        self._last_status: StatusFrame | None = None
        self._last_status_t: float | None = None
        self._detail = "not started"
        self._rate_samples: deque[tuple[float, int, int]] = deque()

        self._loop: asyncio.AbstractEventLoop | None = None
        self._status_queue: asyncio.Queue[StatusFrame] | None = None

    # --- RobotLink -------------------------------------------------------------------------
    def send(self, left_mps: float, right_mps: float) -> None:
        """Queue wheel speeds (m/s) as the newest command; non-finite means stop."""
        now = self._clock()
        if not (math.isfinite(left_mps) and math.isfinite(right_mps)):
            self._put((_STOP, 0, 0, now))
            return
        left = mps_to_command(left_mps, self.mapping)
        right = mps_to_command(right_mps, self.mapping)
        self._put(("drive", left, right, now))

    def send_commands(self, left_cmd: int, right_cmd: int) -> None:
        """Queue raw wire commands (int, ±127), bypassing the m/s mapping (tools, tests)."""
        left = max(-127, min(127, int(left_cmd)))
        right = max(-127, min(127, int(right_cmd)))
        self._put(("drive", left, right, self._clock()))

    def stop(self) -> None:
        self._put((_STOP, 0, 0, self._clock()))

    def health(self) -> LinkHealth:
        now = self._clock()
        with self._cond:
            samples = self._rate_samples
            samples.append((now, self._tx_bytes, self._rx_bytes))
            while len(samples) > 2 and now - samples[1][0] >= 1.0:
                samples.popleft()
            t0, tx0, rx0 = samples[0]
            span = now - t0
            tx_rate = (self._tx_bytes - tx0) / span if span > 0.05 else 0.0
            rx_rate = (self._rx_bytes - rx0) / span if span > 0.05 else 0.0
            status = self._last_status
            age = None if self._last_status_t is None else now - self._last_status_t
            return LinkHealth(
                connected=self._connected,
                last_status_age_s=age,
                crc_errors=self._host_crc_errors,
                reconnects=self._reconnects,
                tx_bytes_per_s=tx_rate,
                rx_bytes_per_s=rx_rate,
                watchdog_tripped=bool(status and status.watchdog_tripped),
                detail=self._detail,
                frame_errors=self._host_frame_errors,
                robot_crc_errors=self._robot_crc_errors,
                robot_rx_frames=self._robot_rx_frames,
                frames_sent=self._frames_sent,
                write_timeouts=self._write_timeouts,
                battery_v=status.battery_v if status else None,
            )

    def close(self) -> None:
        """Send a stop frame (if connected), stop the threads and release the port."""
        with self._cond:
            self._closing = True
            self._cond.notify_all()
        thread = self._tx_thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=2.0)

    # --- lifecycle -------------------------------------------------------------------------
    def start(self) -> SerialRobotLink:
        """Start the I/O threads (idempotent). The port is opened in the background."""
        with self._cond:
            if self._started:
                return self
            self._started = True
            self._detail = "connecting"
        self._tx_thread = threading.Thread(target=self._tx_main, name="ahg-serial-tx", daemon=True)
        self._tx_thread.start()
        return self

    def __enter__(self) -> SerialRobotLink:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    async def __aenter__(self) -> SerialRobotLink:
        self._loop = asyncio.get_running_loop()
        self._status_queue = asyncio.Queue(maxsize=32)
        return self.start()

    async def __aexit__(self, *exc: object) -> None:
        await asyncio.to_thread(self.close)

    async def statuses(self) -> AsyncIterator[StatusFrame]:
        """Status frames from the robot as they arrive (inside ``async with`` only)."""
        if self._status_queue is None:
            raise RuntimeError("statuses() needs `async with SerialRobotLink(...)`")
        while True:
            yield await self._status_queue.get()

    async def wait_connected(self, timeout_s: float) -> bool:
        """Wait until the port is open; False on timeout (or once the link is closed)."""

        def wait() -> bool:
            with self._cond:
                self._cond.wait_for(lambda: self._connected or self._closing, timeout_s)
                return self._connected

        return await asyncio.to_thread(wait)

    @property
    def connected(self) -> bool:
        return self._connected

    @property
    def last_status(self) -> StatusFrame | None:
        return self._last_status

    # --- internals ---------------------------------------------------------------------------
    def _put(self, item: tuple[str, int, int, float]) -> None:
        with self._cond:
            self._pending = item
            self._cond.notify_all()

    def _open(self) -> Any:
        port = self._opener(
            self.url,
            baudrate=self.baudrate,
            bytesize=8,
            parity="N",
            stopbits=1,
            timeout=0.05,
            write_timeout=self.write_timeout_s,
        )
        sock = getattr(port, "_socket", None)
        if isinstance(sock, socket.socket):
            with contextlib.suppress(OSError):
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        with contextlib.suppress(Exception):
            port.reset_input_buffer()
        return port

    def _tx_main(self) -> None:
        backoff = self.reconnect_min_s
        while True:
            with self._cond:
                if self._closing:
                    self._detail = "closed"
                    return
            try:
                port = self._open()
            except Exception as exc:  # pyserial/OS errors, bad URLs: retry, never raise
                with self._cond:
                    self._detail = f"cannot open {self.url}: {exc}"
                    self._cond.wait_for(lambda: self._closing, timeout=backoff)
                backoff = min(backoff * 2.0, self.reconnect_max_s)
                continue
            backoff = self.reconnect_min_s
            with self._cond:
                if self._ever_connected:
                    self._reconnects += 1
                self._ever_connected = True
                self._connected = True
                self._rate_samples.append((self._clock(), self._tx_bytes, self._rx_bytes))
                self._detail = f"connected to {self.url}"
                self._cond.notify_all()  # wait_connected
            broken = threading.Event()
            rx = threading.Thread(
                target=self._rx_main, args=(port, broken), name="ahg-serial-rx", daemon=True
            )
            rx.start()
            try:
                self._serve(port, broken)
            finally:
                with self._cond:
                    self._connected = False
                broken.set()
                with contextlib.suppress(Exception):
                    port.close()
                rx.join(timeout=1.0)

    def _serve(self, port: Any, broken: threading.Event) -> None:
        """Write commands to an open port until it breaks or the link closes."""
        with self._cond:
            # After (re)connecting, a stop comes first unless a fresh command is waiting.
            if self._pending is None:
                self._pending = (_STOP, 0, 0, self._clock())
        while True:
            with self._cond:
                self._cond.wait_for(
                    lambda: self._pending is not None or self._closing or broken.is_set(),
                    timeout=0.1,
                )
                if broken.is_set():
                    return
                if self._closing:
                    item: tuple[str, int, int, float] | None = (_STOP, 0, 0, self._clock())
                else:
                    item = self._pending
                self._pending = None
            if item is None:
                continue
            kind, left, right, t_cmd = item
            now = self._clock()
            if kind != _STOP and now - t_cmd > self.stale_command_s:
                kind = _STOP
            seq = self._seq
            self._seq = (seq + 1) & 0xFF
            frame: Frame = StopFrame(seq) if kind == _STOP else DriveFrame(seq, left, right)
            data = encode(frame)
            try:
                written = port.write(data)
                if self._closing:
                    with contextlib.suppress(Exception):
                        port.flush()
            except serial.SerialTimeoutException:
                with self._cond:
                    self._write_timeouts += 1
                    self._detail = "write timeout"
                written = None
            except Exception as exc:  # port gone: reconnect; the robot's watchdog stops it
                with self._cond:
                    self._detail = f"write failed: {exc}"
                return
            if written:
                t_written = self._clock()
                with self._cond:
                    self._tx_bytes += len(data)
                    self._frames_sent += 1
                if self._on_sent is not None:
                    self._on_sent(seq, len(data), t_cmd, t_written)
            if self._closing:
                return

    def _rx_main(self, port: Any, broken: threading.Event) -> None:
        decoder = StreamDecoder()
        while not broken.is_set():
            try:
                waiting = port.in_waiting
                data = port.read(waiting if waiting > 0 else 1)
            except Exception as exc:  # port gone (EIO on a pty, EOF on a socket)
                with self._cond:
                    if not self._closing:
                        self._detail = f"read failed: {exc}"
                    broken.set()
                    self._cond.notify_all()
                return
            if not data:
                continue
            t_rx = self._clock()
            frames = decoder.feed(data)
            with self._cond:
                self._rx_bytes += len(data)
                self._host_crc_errors = decoder.crc_errors
                self._host_frame_errors = decoder.frame_errors
            for frame in frames:
                if isinstance(frame, StatusFrame):
                    self._handle_status(frame, t_rx)

    def _handle_status(self, frame: StatusFrame, t_rx: float) -> None:
        with self._cond:
            previous = self._last_status
            if previous is not None:
                self._robot_crc_errors += (frame.crc_errors - previous.crc_errors) & 0xFF
                self._robot_rx_frames += (frame.rx_frames - previous.rx_frames) & 0xFFFF
            else:
                self._robot_crc_errors += frame.crc_errors
                self._robot_rx_frames += frame.rx_frames
            self._last_status = frame
            self._last_status_t = t_rx
        if self._on_status is not None:
            self._on_status(frame, t_rx)
        loop, queue = self._loop, self._status_queue
        if loop is not None and queue is not None:
            with contextlib.suppress(RuntimeError):  # loop closed
                loop.call_soon_threadsafe(_put_latest, queue, frame)


def _put_latest(queue: asyncio.Queue[StatusFrame], frame: StatusFrame) -> None:
    if queue.full():
        queue.get_nowait()
    queue.put_nowait(frame)
