"""The participant page's server: HTTP for the page and the city, a WebSocket for poses and state.

One server per controller, in its own thread with its own asyncio loop (as
viser runs the console), so a browser never slows the 90 Hz loop: it reads
:meth:`~controller.ports.control.ControllerPort.snapshot` and feeds a
:class:`~controller.io.bridge.BusTrackingSource` (both thread-safe).

Routes: ``/`` the page (``index.html`` of ``static_dir``), ``/<file>`` the
page's other files (``static_dir`` only, no path outside it), ``/city.glb`` the
city in frame V (z up), ``/ws?user=u1`` the WebSocket, ``/clock`` a WebSocket
that answers ``sync`` only (the page's clock worker: its round trips do not
wait for the page's render loop). ``/<user>/`` (and
``/<user>/<file>``) is the same page for that user (``/u2/``: user ``u2``'s
city through ``u2``'s ``T_VP``, their dog, reset and notices; the poses it
sends are ``u2``'s); ``/`` is the first user's. The messages
(``docs/xr.md`` is the reference) are JSON objects with a ``type``:

- server -> page: ``hello`` once (room outline in P, city URL, navigation
  task, questionnaire items, whether tracking comes from the page); ``frame``
  after every new controller tick, at most ``send_rate_hz`` (the
  ``vr/redirection``, ``vr/dog`` and ``vr/others`` payloads of
  :mod:`controller.io.payloads` as they are, the user's pose in the
  ``tracking/hmd`` format, the session);
  ``sync`` (clock offset), ``saved`` / ``error`` answers.
- page -> server: ``pose`` (``{"poses": {"hmd": <tracking/hmd payload>,
  "left"?: ..., "right"?: ...}}``, one per XR frame, in frame P, stamped on the
  controller's clock via ``sync``), ``sync`` (``{"c": page time}``),
  ``questionnaire`` (ratings lists, stored through the questionnaire sink).

Every incoming message is validated as an MQTT payload is (size, JSON, and
each pose with :func:`~controller.io.payloads.parse_pose`); a refused one is
answered with ``error``, counted and logged as an ``error`` event (at most
one per second), and the connection stays open.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import mimetypes
import ssl
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlsplit

from websockets.asyncio.server import Server, ServerConnection, serve
from websockets.datastructures import Headers
from websockets.exceptions import ConnectionClosed
from websockets.http11 import Request, Response

from controller.core.events import EV_ERROR, Event
from controller.io.bridge import BusTrackingSource
from controller.io.payloads import (
    PayloadError,
    SharedViews,
    TrackedPose,
    dumps,
    encode_dog,
    encode_others,
    encode_pose,
    encode_redirection,
    parse_json,
    parse_pose,
)
from controller.ports.control import ControllerPort, Snapshot

__all__ = ["HANDS", "XrFigures", "XrServer"]

log = logging.getLogger("ahg.xr")

HANDS = ("left", "right")
"""Controller poses the page may send besides ``hmd`` (WebXR ``handedness``)."""

ERROR_EVENT_INTERVAL_S = 1.0
"""At most one ``error`` event per connection and this interval (a page sends at 72-120 Hz)."""

LATENCY_WINDOW = 4096
"""Receipt latencies kept for :meth:`XrServer.figures` (about 45 s of poses at 90 Hz)."""


@dataclass(frozen=True, slots=True)
class XrFigures:
    """Counters of the XR server. ``latency_s`` are ``receipt - t`` of recent poses
    (seconds; on one host the page's clock is the controller's, elsewhere it is
    synchronised through ``sync`` messages, so add its error)."""

    clients: int
    poses: Mapping[str, int]
    rejected: int
    latency_s: tuple[float, ...]


class XrServer:
    """Serve the participant page for ``controller`` on ``host:port``; see the module docstring.

    ``sources``: user id -> where that user's page poses go (``ahg run
    --tracking xr``): ``hmd`` always, the controller held in ``leash_hand``
    (``"left"`` / ``"right"``) as ``leash``; ``source`` is the same for the
    first user alone. Neither: the controller has its own tracking (the
    simulated demo); poses are still validated and counted but steer nothing.
    ``city_glb``: the city as GLB bytes in frame V, z up. ``hello``: the static
    part of the ``hello`` message. ``questionnaire``: a
    :class:`~controller.study.questionnaire.QuestionnaireSink` (or ``None``).
    ``ssl_context``: serve HTTPS/WSS (WebXR needs a secure context off
    localhost). ``users``: the user ids served (default: the controller's
    ``user_ids``, else ``("u1",)``).
    """

    def __init__(
        self,
        controller: ControllerPort,
        *,
        static_dir: Path,
        city_glb: bytes,
        hello: Mapping[str, Any],
        source: BusTrackingSource | None = None,
        sources: Mapping[str, BusTrackingSource] | None = None,
        leash_hand: str | None = None,
        questionnaire: Any = None,
        host: str = "127.0.0.1",
        port: int = 8090,
        ssl_context: ssl.SSLContext | None = None,
        send_rate_hz: float = 90.0,
        users: tuple[str, ...] | None = None,
        wall: Callable[[], float] = time.time,
    ) -> None:
        if leash_hand is not None and leash_hand not in HANDS:
            raise ValueError(f"leash_hand must be one of {list(HANDS)} or None, got {leash_hand!r}")
        if not send_rate_hz > 0:
            raise ValueError(f"send_rate_hz must be positive, got {send_rate_hz}")
        self.controller = controller
        self.static_dir = static_dir.resolve()
        self.city_glb = city_glb
        self.hello = dict(hello)
        if users is None:
            users = tuple(getattr(controller, "user_ids", ("u1",)))
        if not users:
            raise ValueError("users: at least one user id")
        if sources is None:
            sources = {} if source is None else {users[0]: source}
        unknown = [u for u in sources if u not in users]
        if unknown:
            raise ValueError(f"sources for unknown users {unknown}; users: {list(users)}")
        self.sources: dict[str, BusTrackingSource] = dict(sources)
        self.source = self.sources.get(users[0])
        self.leash_hand = leash_hand
        self.questionnaire = questionnaire
        self.host = host
        self.requested_port = port
        self.ssl_context = ssl_context
        self.period_s = 1.0 / send_rate_hz
        self.users: tuple[str, ...] = tuple(users)
        self.wall = wall
        self.poses: dict[str, int] = dict.fromkeys(("hmd", *HANDS), 0)
        """Poses received per body, every user's together."""
        self.poses_by_user: dict[str, dict[str, int]] = {
            u: dict.fromkeys(("hmd", *HANDS), 0) for u in self.users
        }
        self.latest_by_user: dict[str, dict[str, TrackedPose]] = {u: {} for u in self.users}
        """Each user's newest pose per body."""
        self.latest: dict[str, TrackedPose] = self.latest_by_user[self.users[0]]
        """The first user's newest pose per body."""
        self.rejected = 0
        self._latency: deque[float] = deque(maxlen=LATENCY_WINDOW)
        self._clients: set[ServerConnection] = set()
        self._lock = threading.Lock()
        self._frame_cache: dict[str, tuple[Snapshot | None, str]] = {}
        self._shared_views = SharedViews()
        self._thread: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._server: Server | None = None
        self.port = 0

    # --- lifecycle -------------------------------------------------------------------
    def start(self) -> XrServer:
        """Bind and start serving (in a thread); raises ``OSError`` if the port cannot be bound."""
        if self._thread is not None:
            return self
        self._thread = threading.Thread(target=self._run, name="ahg-xr-server", daemon=True)
        self._thread.start()
        self._ready.wait(10.0)
        if self._error is not None:
            self._thread.join(5.0)
            raise self._error
        if not self._ready.is_set():
            raise OSError(f"XR server on {self.host}:{self.requested_port} did not start in 10 s")
        return self

    def stop(self) -> None:
        """Close every connection and the port (free when this returns)."""
        loop, stop = self._loop, self._stop
        if loop is not None and stop is not None:
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(stop.set)
        if self._thread is not None:
            self._thread.join(10.0)

    def __enter__(self) -> XrServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def url(self) -> str:
        """The page's URL (``http://HOST:PORT/``, or ``https://`` with TLS): the first user's."""
        shown = "127.0.0.1" if self.host in ("", "0.0.0.0") else self.host
        if ":" in shown:
            shown = f"[{shown}]"
        scheme = "https" if self.ssl_context is not None else "http"
        return f"{scheme}://{shown}:{self.port}/"

    def user_url(self, user: str) -> str:
        """User ``user``'s page (``http://HOST:PORT/<user>/``)."""
        if user not in self.users:
            raise ValueError(f"unknown user {user!r}; this server serves {list(self.users)}")
        if not self._user_route(user):
            return f"{self.url}?user={user}"
        return f"{self.url}{user}/"

    def _user_route(self, head: str) -> bool:
        """Is ``/<head>/`` a user's page? (A user id that names one of the page's own files
        or folders, such as ``vendor``, keeps ``/?user=<id>`` instead.)"""
        return (
            head in self.users
            and head not in ("ws", "city.glb")
            and not (self.static_dir / head).exists()
        )

    def figures(self) -> XrFigures:
        with self._lock:
            return XrFigures(
                len(self._clients), dict(self.poses), self.rejected, tuple(self._latency)
            )

    def _run(self) -> None:
        try:
            asyncio.run(self._main())
        except BaseException as exc:  # reported by start() if it happens while binding
            if not self._ready.is_set():
                self._error = exc
                self._ready.set()
            else:
                log.exception("XR server stopped")

    async def _main(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        async with serve(
            self._handle,
            self.host,
            self.requested_port,
            process_request=self._process_request,
            ssl=self.ssl_context,
            compression=None,  # small frames at 90 Hz: deflate costs more than it saves
            max_size=64 * 1024,
            ping_interval=5.0,
            ping_timeout=10.0,
            logger=logging.getLogger("ahg.xr.websockets"),
        ) as server:
            self._server = server
            self.port = next(iter(server.sockets)).getsockname()[1]
            self._ready.set()
            await self._stop.wait()
            server.close()
            await server.wait_closed()

    # --- HTTP --------------------------------------------------------------------------
    def _process_request(self, connection: ServerConnection, request: Request) -> Response | None:
        path = urlsplit(request.path).path
        if path in ("/ws", "/clock"):
            return None  # the WebSocket handshake goes on
        head, sep, rest = path.lstrip("/").partition("/")
        if self._user_route(head):  # /<user>/...: that user's page, the same files
            if not sep:
                return _redirect(f"/{head}/")
            path = "/" + rest
        if path == "/city.glb":
            return _response(200, self.city_glb, "model/gltf-binary")
        if path == "/":
            path = "/index.html"
        target = (self.static_dir / path.lstrip("/")).resolve()
        if not target.is_relative_to(self.static_dir) or not target.is_file():
            return _response(404, f"not found: {path}\n".encode(), "text/plain; charset=utf-8")
        kind = mimetypes.guess_type(target.name)[0] or "application/octet-stream"
        if kind in ("text/javascript", "application/javascript"):
            kind = "text/javascript; charset=utf-8"
        elif kind.startswith("text/"):
            kind += "; charset=utf-8"
        return _response(200, target.read_bytes(), kind)

    # --- WebSocket ---------------------------------------------------------------------
    async def _handle(self, ws: ServerConnection) -> None:
        target = urlsplit(ws.request.path if ws.request else "")
        if target.path == "/clock":
            await self._clock(ws)
            return
        query = parse_qs(target.query)
        user = (query.get("user") or [self.users[0]])[0]
        if user not in self.users:
            await ws.close(1008, f"unknown user {user[:40]!r}; this controller serves {self.users}")
            return
        with self._lock:
            self._clients.add(ws)
        sender = asyncio.create_task(self._send_frames(ws, user), name="xr-send")
        last_error = [-math.inf]
        try:
            hello = {"type": "hello", "user": user, "users": list(self.users), **self.hello}
            await ws.send(dumps(hello).decode())
            async for message in ws:
                reply = await self._on_message(user, message, last_error)
                if reply is not None:
                    await ws.send(reply)
        except ConnectionClosed:
            pass
        finally:
            sender.cancel()
            with contextlib.suppress(asyncio.CancelledError, ConnectionClosed):
                await sender
            with self._lock:
                self._clients.discard(ws)

    async def _clock(self, ws: ServerConnection) -> None:
        """``/clock``: answer each ``sync`` at once, nothing else (no frames to queue behind)."""
        last_error = [-math.inf]
        try:
            async for message in ws:
                raw = message.encode() if isinstance(message, str) else message
                try:
                    obj = parse_json("xr/clock", raw)
                    if obj.get("type") != "sync":
                        raise PayloadError("xr/clock", "only 'sync' messages are answered here")
                    reply = self._sync_reply("xr/clock", obj)
                except PayloadError as exc:
                    self._reject(exc, last_error)
                    reply = dumps({"type": "error", "problem": str(exc)}).decode()
                await ws.send(reply)
        except ConnectionClosed:
            pass

    def _sync_reply(self, topic: str, obj: Mapping[str, Any]) -> str:
        c = obj.get("c")
        if isinstance(c, bool) or not isinstance(c, int | float):
            raise PayloadError(topic, "sync: 'c' must be a number (the page's clock, s)")
        return dumps({"type": "sync", "c": c, "s": self.wall()}).decode()

    async def _send_frames(self, ws: ServerConnection, user: str) -> None:
        """Send ``user``'s frame of the newest tick at most every ``period_s`` (skipping
        stale ticks)."""
        last: Snapshot | None = None
        loop = asyncio.get_running_loop()
        next_s = loop.time()
        while True:
            snap = self.controller.snapshot()
            if snap is not last:
                last = snap
                await ws.send(self._frame(snap, user))
            next_s = max(next_s + self.period_s, loop.time())
            await asyncio.sleep(next_s - loop.time())

    def _frame(self, snap: Snapshot, user: str | None = None) -> str:
        """``user``'s ``frame`` message of ``snap`` (the first user's by default): their
        outputs, tracking and participant id; the session and the e-stop are the room's."""
        user = self.users[0] if user is None else user
        cached_snap, text = self._frame_cache.get(user, (None, ""))
        if cached_snap is snap:
            return text
        wall = self.wall()
        mine = next((u for u in snap.users if u.user_id == user), None)
        out = snap.outputs if mine is None else mine.outputs
        tracking_ok = snap.tracking_ok if mine is None else mine.tracking_ok
        session = snap.session
        participant = session.participant
        if mine is not None and mine.participant:
            participant = mine.participant
        head = {
            "type": "frame",
            "t_s": snap.t_s,
            "session": {
                "running": session.running,
                "participant": participant,
                "condition": session.condition,
                "elapsed_s": session.elapsed_s,
                "completed": session.completed,
                "number": session.number,
            },
            "estop": snap.estop,
            "tracking_ok": tracking_ok,
        }
        parts = [dumps(head).decode()[:-1]]
        if out is None:
            parts.append(',"redirection":null,"dog":null,"hmd":null,"others":null}')
        else:
            user_P = out.user_P
            hmd = "null" if user_P is None else encode_pose(wall, user_P).decode()
            shown = self._shared_views.of(snap).get(user, ())
            parts.append(
                f',"redirection":{encode_redirection(out, wall).decode()}'
                f',"dog":{encode_dog(out, wall).decode()},"hmd":{hmd}'
                f',"others":{encode_others(shown, wall).decode()}}}'
            )
        text = "".join(parts)
        self._frame_cache[user] = (snap, text)
        return text

    async def _on_message(
        self, user: str, message: str | bytes, last_error: list[float]
    ) -> str | None:
        topic = f"xr/{user}"
        raw = message.encode() if isinstance(message, str) else message
        try:
            obj = parse_json(topic, raw)
            kind = obj.get("type")
            if kind == "pose":
                self._on_poses(user, topic, obj)
                return None
            if kind == "sync":
                return self._sync_reply(topic, obj)
            if kind == "questionnaire":
                return await self._on_questionnaire(user, topic, obj)
            raise PayloadError(
                topic,
                f"unknown message type {str(kind)[:40]!r}; expected 'pose', 'sync' or "
                "'questionnaire'",
            )
        except PayloadError as exc:
            self._reject(exc, last_error)
            return dumps({"type": "error", "problem": str(exc)}).decode()

    def _on_poses(self, user: str, topic: str, obj: Mapping[str, Any]) -> None:
        poses = obj.get("poses")
        if not isinstance(poses, dict) or not poses:
            raise PayloadError(topic, "pose: 'poses' must be a non-empty object {body: pose}")
        wall = self.wall()
        parsed: list[tuple[str, TrackedPose]] = []
        for name, payload in poses.items():
            if name not in self.poses:
                raise PayloadError(
                    topic, f"pose: unknown body {str(name)[:40]!r}; expected 'hmd', 'left', 'right'"
                )
            parsed.append((name, parse_pose(f"{topic}/{name}", dumps(payload), wall)))
        received = self.wall()
        counts = self.poses_by_user[user]
        latest = self.latest_by_user[user]
        with self._lock:
            for name, pose in parsed:
                self.poses[name] += 1
                counts[name] += 1
                latest[name] = pose
                if name == "hmd":
                    self._latency.append(received - pose.t_unix_s)
        source = self.sources.get(user)
        if source is None:
            return
        for name, pose in parsed:
            if name == "hmd":
                source.offer("hmd", pose.pose2(), pose.t_unix_s)
            elif name == self.leash_hand:
                source.offer("leash", pose.pose2(), pose.t_unix_s)

    async def _on_questionnaire(self, user: str, topic: str, obj: Mapping[str, Any]) -> str:
        from controller.core.errors import InputError

        sink = self.questionnaire
        target = None
        if sink is not None:
            # A recorder of several users keeps each one's questionnaire in their own file.
            per_user = getattr(sink, "questionnaire_target_for", None)
            target = per_user(user) if per_user is not None else sink.questionnaire_target()
        if sink is None or target is None:
            return dumps(
                {
                    "type": "saved",
                    "ok": False,
                    "reason": "no recording: the controller is not recording sessions "
                    "(start it with --record DIR), or no session has run yet",
                }
            ).decode()
        ratings = {k: obj[k] for k in ("presence", "ssq_pre", "ssq_post") if obj.get(k) is not None}
        unknown = [k for k in obj if k not in ("type", "presence", "ssq_pre", "ssq_post")]
        if unknown:
            raise PayloadError(topic, f"questionnaire: unknown keys {unknown[:5]}")
        loop = asyncio.get_running_loop()
        try:
            # A finished recording is rewritten: off this thread's loop.
            entries = await loop.run_in_executor(
                None,
                lambda: sink.save_questionnaire(target, who=f"participant:{user}", **ratings),
            )
        except InputError as exc:
            return dumps({"type": "saved", "ok": False, "reason": str(exc)}).decode()
        log.info("questionnaire from participant:%s stored in %s", user, target.path)
        return dumps(
            {
                "type": "saved",
                "ok": True,
                "participant": target.participant_id,
                "file": Path(target.path).name,
                "kinds": [e.kind for e in entries],
            }
        ).decode()

    def _reject(self, exc: PayloadError, last_error: list[float]) -> None:
        now = time.monotonic()
        with self._lock:
            self.rejected += 1
        if now - last_error[0] < ERROR_EVENT_INTERVAL_S:
            return
        last_error[0] = now
        log.warning("refused %s", exc)
        self.controller.log_external(
            Event(
                EV_ERROR,
                self.controller.snapshot().t_s,
                {"source": "xr", "topic": exc.topic, "problem": exc.problem},
            )
        )


def _response(
    status: int, body: bytes, content_type: str, extra: tuple[tuple[str, str], ...] = ()
) -> Response:
    reason = {200: "OK", 301: "Moved Permanently", 404: "Not Found"}.get(status, "")
    headers = Headers(
        [
            ("Content-Type", content_type),
            ("Content-Length", str(len(body))),
            ("Cache-Control", "no-cache"),
            *extra,
        ]
    )
    return Response(status, reason, headers, body)


def _redirect(location: str) -> Response:
    """``/u2`` -> ``/u2/`` (the page's files are relative to its folder)."""
    return _response(
        301, f"see {location}\n".encode(), "text/plain; charset=utf-8", (("Location", location),)
    )
