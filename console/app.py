"""The operator console: a viser app over a controller it sees only through the bus.

The console talks to the controller with the messages of ``docs/mqtt.md``
through a :class:`~console.remote.ControllerLink`: it reads ``state``,
``events``, ``params``, ``status`` and ``cmd/ack`` and publishes ``cmd/*``.
``ahg demo`` and ``ahg run`` run it in a process of its own
(:mod:`console.process`), on the controller's local socket or the broker,
so nothing the console or its browsers do can make the control loop late;
``ahg console --mqtt URL --room NAME`` attaches one from any machine.
:func:`serve` runs it in-process over a controller on an in-process bus
(tests, scripts): the same messages, the same code.

Threads (docs/architecture.md, "Threads"):

- viser's server thread and its callback pool receive browser actions; every
  callback only publishes a command (``who = "console:<client id>"``).
  Nothing here ever waits for the controller.
- one render thread (``ahg-console-render``) polls the link at ``render_hz``
  (default 20, never above 30): replies, events and the newest decoded
  ``state``; it updates scene and GUI handles *in place*; nodes are created
  once at start-up. Panels, plots and slider sync run at a quarter of that.
  An exception in rendering is logged and the thread carries on.
- command answers (``cmd/ack``) are shown by the render thread (a
  notification to the browser that asked); a command unanswered for 5 s is
  shown as refused.

Several browsers share one GUI: viser mirrors a slider moved in one browser to
the others, and the render thread reconciles every slider with the
controller's parameters (so a change made over MQTT shows up too). In a shared
room each browser has its own "Follow user" (viser's per-client GUI): the
shared scene follows the first user, and a browser following another user (or
none) gets its own copy of the nodes that choice moves, drawn for it alone
(:class:`_Browser`), so its choice changes nothing another browser sees and
costs nothing while every browser follows the first user. The panels and
plots stay the room's (the first user's figures, every user's BiPs). Setting a
slider from Python fires its own ``on_update`` with ``event.client is None``;
those events are ignored, so syncing never echoes back as a command.

The e-stop has a keyboard shortcut, **E**, through viser's command palette
(``GuiApi.add_command(hotkey="E")``; Mantine's ``useHotkeys`` ignores keys
typed into text fields, so typing a participant id containing "e" is safe).
It latches in the controller until "Release e-stop" is pressed.
"""

from __future__ import annotations

import contextlib
import io
import logging
import math
import queue
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Mapping
from typing import TYPE_CHECKING, Any, Self

import viser

from console.geometry import TimeSeries
from console.questionnaire import PRESENCE_ITEMS, QuestionnaireForm
from console.remote import ControllerLink, LiveState, RemoteQuestionnaire, follow
from console.scene import TRAIL_EVERY, SceneRenderer, UserTrails
from console.view import PLOT_KEYS, frame_from_state, room_frame
from controller.core.city import City
from controller.core.events import Event
from controller.core.params import SCHEMA, Params, ParamSpec
from controller.core.room import Room
from controller.io.listen import check_listen
from controller.study.questionnaire import QuestionnaireSink

if TYPE_CHECKING:
    from controller.runtime.app import Controller

__all__ = ["MAIN_SLIDERS", "Console", "serve", "serve_link", "start_viser"]

log = logging.getLogger("ahg.console")

MAX_RENDER_HZ = 30.0
SWITCH_INTERVAL_S = 0.0005
"""The interpreter's GIL switch interval while the console runs (default 5 ms).

When the loop's thread wakes for a tick while a console thread runs Python
code, it waits for the GIL up to this long before forcing a switch; 5 ms
would be half a 90 Hz period."""

MAIN_SLIDERS = (
    "curvature_radius_m",
    "max_rotation_gain",
    "min_rotation_gain",
    "leash_slack_m",
    "tug_tension_n",
    "guidance_trigger_distance_m",
    "robot_max_speed_mps",
)
"""The parameters shown first, in the "Tuning" folder; the other live ones
follow in collapsed folders by group."""

BROKER_IN_PROCESS = "in-process"


@contextlib.contextmanager
def _quiet_stdout() -> Iterator[None]:
    """viser prints a banner (and "Server stopped") on stdout; ``ahg demo`` prints its own
    URL there, so viser's output goes to the log instead."""
    buffer = io.StringIO()
    with contextlib.redirect_stdout(buffer):
        yield
    text = buffer.getvalue().strip()
    if text:
        log.debug("viser: %s", text)


def start_viser(host: str, port: int, *, label: str | None) -> viser.ViserServer:
    """A ``viser.ViserServer`` on ``host:port``, checked first with
    :func:`~controller.io.listen.check_listen`.

    viser retries the next port on any ``OSError`` and then waits forever for a
    server that never started; the check turns every such case into a
    :class:`~controller.io.listen.ListenError` (one line naming host and port)
    before viser is asked, and gives viser a port it can bind.
    """
    free = check_listen(host, port)
    with _quiet_stdout():
        return viser.ViserServer(host=host, port=free, label=label, verbose=False)


class ServedApp:
    """What a console served by viser shares: a render thread, stop, port and URL.

    Subclasses set ``server`` (a ``viser.ViserServer``), ``_stop`` (an
    ``Event``), ``_thread = None`` and ``_thread_name``, and implement
    ``_render_loop``.
    """

    server: viser.ViserServer
    _stop: threading.Event
    _thread: threading.Thread | None
    _thread_name = "ahg-console-render"

    def _render_loop(self) -> None:
        raise NotImplementedError

    def start(self) -> Self:
        """Start the render thread (idempotent)."""
        if self._thread is None:
            self._thread = threading.Thread(
                target=self._render_loop, name=self._thread_name, daemon=True
            )
            self._thread.start()
        return self

    def stop_rendering(self) -> None:
        """Stop the render thread and keep serving (a caller then calls ``render_once``)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)

    def stop(self) -> None:
        """Stop rendering and the viser server; the port is free when this returns."""
        self.stop_rendering()
        with _quiet_stdout():
            self.server.stop()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def url(self) -> str:
        host = self.server.get_host()
        shown = "127.0.0.1" if host in ("", "0.0.0.0") else host
        if ":" in shown:
            shown = f"[{shown}]"
        return f"http://{shown}:{self.port}"


class Console(ServedApp):
    """Scene, panels and the render thread for one controller on one viser server.

    Build it with :func:`serve_link` (or :func:`serve`), which also starts the server;
    use it as a context manager or call :meth:`stop`. ``room`` and ``city`` are what
    the controller's ``status`` names (:mod:`console.process` loads them).
    """

    def __init__(
        self,
        link: ControllerLink,
        server: viser.ViserServer,
        room: Room,
        city: City | None,
        *,
        render_hz: float = 20.0,
        broker_status: Callable[[], str] | None = None,
        plot_window_s: float = 30.0,
        trail_points: int = 1200,
        questionnaire: QuestionnaireSink | None = None,
        presence_items: int = PRESENCE_ITEMS,
    ) -> None:
        if not 0.0 < render_hz <= MAX_RENDER_HZ:
            raise ValueError(f"render_hz must be in (0, {MAX_RENDER_HZ:g}], got {render_hz!r}")
        params = link.params
        if params is None:
            raise ValueError("the controller's parameters have not arrived (params topic)")
        self.link = link
        self.bridge: Any = None  # serve(): the in-process bridge, detached on stop
        self.server = server
        self.render_hz = render_hz
        self.broker_status = broker_status or (lambda: BROKER_IN_PROCESS)
        self.room: Room = room
        self.city: City | None = city
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._replies: queue.SimpleQueue[tuple[int | None, str, dict[str, Any]]] = (
            queue.SimpleQueue()
        )
        self._inflight: dict[str, int] = {}
        self._inflight_lock = threading.Lock()
        self._slider_seen: dict[str, Any] = {}  # each slider's value at the last sync pass
        self._last_snap: LiveState | None = None
        self._browsers: dict[int, _Browser] = {}
        """Each connected browser's choice of user (viser's threads add and drop them)."""
        self._browsers_lock = threading.Lock()
        self._user_ids: tuple[str, ...] = ()
        self._user_trails: dict[str, UserTrails] = {}
        """The trails of every user but the first (render thread)."""
        self._frame = 0
        self._session_number = -1
        self._event_seq = 0
        self._log_lines: deque[str] = deque(maxlen=14)
        self._rate_ref: tuple[float, int] | None = None
        self._measured_rate_hz = math.nan
        self._last_yaw: tuple[float, float] | None = None
        self._slow_texts: dict[str, str] = {}
        self.renders = 0
        self.render_hooks: list[Callable[[], None]] = []
        """Called on the render thread after every frame drawn (what its browsers are
        sent is then in place: tests wait on it instead of polling)."""
        self.render_errors = 0
        plot_capacity = max(2, round(plot_window_s * render_hz))
        self._series = TimeSeries(PLOT_KEYS, plot_capacity)
        server.gui.configure_theme(
            show_share_button=False, control_width="large", brand_color=(40, 90, 160)
        )
        p = params
        self.scene = SceneRenderer(
            server,
            self.room,
            self.city,
            trail_points=trail_points,
            zones=(p.reset_buffer_m, p.guidance_trigger_distance_m),
        )
        self._questionnaire_sink = questionnaire
        self._presence_items = presence_items
        self._build_gui()

    def stop(self) -> None:
        """Stop rendering and the viser server (and detach an in-process bridge)."""
        super().stop()
        bridge = self.bridge
        if bridge is not None:
            with contextlib.suppress(ValueError):
                bridge.controller.sinks.remove(bridge.sink)

    # --- commands ----------------------------------------------------------------------
    def _submit(
        self,
        kind: str,
        payload: dict[str, Any],
        client_id: int | None,
        what: str,
        param: str | None = None,
        user: str | None = None,
    ) -> None:
        who = f"console:{client_id}"
        log.info("%s by %s", what, who)
        if param is not None:
            with self._inflight_lock:
                self._inflight[param] = self._inflight.get(param, 0) + 1

        def reply(result: dict[str, Any]) -> None:  # on the loop's thread: enqueue only
            self._replies.put((client_id, what, result))
            if param is not None:
                with self._inflight_lock:
                    self._inflight[param] -= 1

        self.link.submit(kind, payload, who=who, reply=reply, user=user)

    def _show_replies(self) -> None:
        clients = None
        while True:
            try:
                client_id, what, result = self._replies.get_nowait()
            except queue.Empty:
                return
            if result.get("ok"):
                continue
            log.warning("%s refused: %s", what, result.get("reason"))
            if clients is None:
                clients = self.server.get_clients()
            client = clients.get(client_id) if client_id is not None else None
            if client is not None:
                client.add_notification(
                    f"{what}: refused",
                    str(result.get("reason", "")),
                    auto_close_seconds=6.0,
                    color="red",
                )

    # --- GUI ---------------------------------------------------------------------------
    def _build_gui(self) -> None:
        gui = self.server.gui
        p = self.link.params
        assert p is not None
        self.h_banner = gui.add_html(self._banner_html(False, False, False))
        self.b_estop = gui.add_button(
            "E-stop",
            color="red",
            icon=viser.Icon.HAND_STOP,
            hint="Stop the robot now; latches until released. Keyboard: E",
        )
        self.b_release = gui.add_button("Release e-stop", color="green", visible=False)
        self.b_reset = gui.add_button(
            "Manual reset",
            icon=viser.Icon.ROTATE_360,
            hint="Start a reset now (the participant turns back toward the room centre).",
        )
        self.b_estop.on_click(lambda e: self._estop(e.client_id, True, "E-stop button"))
        self.b_release.on_click(lambda e: self._estop(e.client_id, False, "Release e-stop"))
        self.b_reset.on_click(self._manual_reset)
        self.server.on_client_connect(self._client_connected)
        self.server.on_client_disconnect(self._client_disconnected)
        self.c_estop = gui.add_command(
            "E-stop",
            hotkey="E",
            icon=viser.Icon.HAND_STOP,
            description="Stop the robot now (latches)",
        )
        self.c_estop.on_trigger(lambda e: self._estop(e.client_id, True, "E-stop key"))

        with gui.add_folder("Session"):
            self.t_participant = gui.add_text("Participant", "P01")
            self.d_condition = gui.add_dropdown(
                "Condition",
                SCHEMA["condition"].choices,
                initial_value=p.condition,
                hint=SCHEMA["condition"].doc,
            )
            self.b_start = gui.add_button(
                "Start session", color="blue", icon=viser.Icon.PLAYER_PLAY
            )
            self.b_stop = gui.add_button("Stop session", icon=viser.Icon.PLAYER_STOP)
            self.m_session = gui.add_markdown("")
        self.b_start.on_click(self._start_session)
        self.b_stop.on_click(
            lambda e: self._submit("session", {"action": "stop"}, e.client_id, "Stop session")
        )

        self.sliders: dict[str, Any] = {}
        with gui.add_folder("Tuning"):
            for name in MAIN_SLIDERS:
                self._add_param(SCHEMA[name], p)
            others: dict[str, list[ParamSpec]] = {}
            for spec in SCHEMA.values():
                if spec.live and spec.name not in MAIN_SLIDERS:
                    others.setdefault(spec.group, []).append(spec)
            for group, specs in others.items():
                with gui.add_folder(f"More: {group}", expand_by_default=False):
                    for spec in specs:
                        self._add_param(spec, p)

        with gui.add_folder("Health"):
            self.m_health = gui.add_markdown("")
        with gui.add_folder("Record", expand_by_default=False):
            self.m_record = gui.add_markdown("")

        self.scene.add_plots_folder()
        self.questionnaire = QuestionnaireForm(
            self.server, self._questionnaire_sink, presence_items=self._presence_items
        )
        self.scene.add_view_folder()

        with gui.add_folder("Log", expand_by_default=False):
            self.m_log = gui.add_markdown("*no events yet*")

    def _add_param(self, spec: ParamSpec, p: Params) -> None:
        gui = self.server.gui
        value = p.value(spec.name)
        handle: Any
        hint = f"{spec.doc} ({spec.name})" if spec.doc else spec.name
        if spec.kind == "bool":
            handle = gui.add_checkbox(spec.label, bool(value), hint=hint)
        elif spec.kind in ("float", "int"):
            assert spec.lo is not None
            assert spec.hi is not None
            step = spec.step if spec.step is not None else (spec.hi - spec.lo) / 100.0
            handle = gui.add_slider(
                spec.label, min=spec.lo, max=spec.hi, step=step, initial_value=value, hint=hint
            )
        else:
            return
        handle.on_update(self._param_changed(spec.name, handle))
        self.sliders[spec.name] = handle

    def _param_changed(self, name: str, handle: Any) -> Callable[[Any], None]:
        def changed(event: Any) -> None:
            if event.client is None:  # set from Python (sync): not a person's change
                return
            value = handle.value
            params = self.link.params
            if params is not None and value == params.value(name):
                return
            self._submit(
                "params",
                {name: value},
                event.client_id,
                f"{SCHEMA[name].label} = {value:g}",
                param=name,
            )

        return changed

    def _estop(self, client_id: int | None, engage: bool, what: str) -> None:
        self._submit("estop", {"engage": engage}, client_id, what)

    def _start_session(self, event: Any) -> None:
        payload = {
            "action": "start",
            "participant": self.t_participant.value.strip(),
            "condition": self.d_condition.value,
        }
        self._submit(
            "session",
            payload,
            event.client_id,
            f"Start session ({payload['participant']}, {payload['condition']})",
        )

    # --- rendering ---------------------------------------------------------------------
    def _render_loop(self) -> None:
        period = 1.0 / self.render_hz
        next_t = time.monotonic()
        while not self._stop.is_set():
            try:
                self.render_once()
            except Exception:  # the console must never take the controller down
                self.render_errors += 1
                log.exception("console render failed")
            next_t += period
            now = time.monotonic()
            next_t = max(next_t, now)
            self._stop.wait(next_t - now)

    def render_once(self, *, panels: bool = False) -> None:
        """Draw the latest snapshot (the render thread calls this; tests may too).

        The panels (session, sliders, health) are redrawn every 4th frame, or on this
        one when ``panels`` is true.
        """
        raw = self.link.poll()
        self._show_replies()
        with self._browsers_lock:
            browsers = list(self._browsers.values())
        changed = [b for b in browsers if b.take_request(self._user_ids)]
        if raw is None or (raw is self._last_snap and not changed):
            return
        self._last_snap = raw
        slow = panels or self._frame % 4 == 0
        self._frame += 1
        if raw.user_ids != self._user_ids:
            self._set_users(raw.user_ids, browsers)
        frame = frame_from_state(raw)
        with self.server.atomic():
            self.scene.accumulate_trails(frame)
            self._accumulate_others_trails(raw)
            self.scene.draw(frame)
            trails = self._frame % TRAIL_EVERY == 0
            if trails:
                self.scene.send_trails()
            for browser in browsers:
                if browser.user is not None:
                    self._draw_for(browser, raw, trails or browser in changed)
                elif browser.overlay is not None:  # back to the shared scene
                    browser.overlay.remove()
                    browser.overlay = None
            self._sample_plots(raw)
            if slow:
                self._render_panels(raw)
        self.renders += 1
        for hook in list(self.render_hooks):
            hook()

    def _draw_for(self, browser: _Browser, raw: LiveState, trails: bool) -> None:
        """Draw one browser's own user (or none) over the shared scene, for it alone."""
        if browser.overlay is None:
            browser.overlay = SceneRenderer(
                browser.client,
                self.room,
                self.city,
                zones=(raw.params.reset_buffer_m, raw.params.guidance_trigger_distance_m),
                trail_points=self.scene.trail_p.capacity,
                overlay=self.scene.layer_on,
            )
        frame = frame_from_state(follow(raw, browser.user)) if browser.user else room_frame(raw)
        overlay = browser.overlay
        if browser.user:  # their trails so far, kept whoever was followed
            overlay.use_trails(self._trails_of(browser.user))
        else:
            overlay.accumulate_trails(frame)
        overlay.draw(frame)
        if trails:
            overlay.send_trails()

    def _trails_of(self, user: str) -> UserTrails:
        trails = self._user_trails.get(user)
        if trails is None:
            trails = self._user_trails[user] = UserTrails(self.scene.trail_p.capacity)
        return trails

    def _accumulate_others_trails(self, raw: LiveState) -> None:
        """Every user's trails but the first's (the shared scene's), whether or not a
        browser follows them, so a browser that switches to a user sees where they went."""
        for view in raw.users:
            if view.user == raw.user:
                continue
            out = view.outputs
            user_P = out.user_P if out is not None and out.user_P is not None else view.tracking.hmd
            user_V = out.user_V if out is not None else None
            self._trails_of(view.user).add(raw.session.number, user_P, user_V)

    def _set_users(self, user_ids: tuple[str, ...], browsers: list[_Browser]) -> None:
        """The controller's users changed (first state, or another controller)."""
        self._user_ids = user_ids
        for browser in browsers:
            browser.set_users(user_ids)

    def _client_connected(self, client: viser.ClientHandle) -> None:
        """On viser's thread: this browser's own "Follow user" (the first user at first)."""
        browser = _Browser(client, order=self.b_reset.order + 0.5)
        browser.set_users(self._user_ids or ("u1",))
        with self._browsers_lock:
            self._browsers[client.client_id] = browser

    def _client_disconnected(self, client: viser.ClientHandle) -> None:
        with self._browsers_lock:
            self._browsers.pop(client.client_id, None)

    def browser_user(self, client_id: int) -> str | None:
        """Whom a browser follows: a user id, ``""`` for none, ``None`` for the first."""
        browser = self._browsers.get(client_id)
        return None if browser is None else browser.user

    def _manual_reset(self, event: Any) -> None:
        user = self.browser_user(event.client_id)
        if user == "":
            if event.client is not None:
                event.client.add_notification(
                    "Manual reset", "Follow a user first: the reset is theirs.", color="red"
                )
            return
        what = "Manual reset" if user is None else f"Manual reset of {user}"
        self._submit("reset", {}, event.client_id, what, user=user)

    def _sample_plots(self, snap: LiveState) -> None:
        out = snap.outputs
        if snap.session.number != self._session_number:
            self._session_number = snap.session.number
            self._last_yaw = None
        if out is None:
            return
        rate_deg_s = math.nan
        yaw = out.T_VP.yaw_rad
        if self._last_yaw is not None and snap.t_s > self._last_yaw[0]:
            delta = math.remainder(yaw - self._last_yaw[1], math.tau)
            rate_deg_s = math.degrees(delta) / (snap.t_s - self._last_yaw[0])
        self._last_yaw = (snap.t_s, yaw)
        self._series.add(
            snap.t_s, (out.distance_to_boundary_m, out.rc_error_m, out.tension_n, rate_deg_s)
        )

    def _render_panels(self, snap: LiveState) -> None:
        session = snap.session
        self._set_text(
            "banner",
            self.h_banner,
            self._banner_html(
                snap.estop,
                session.running,
                snap.outputs is not None and snap.outputs.reset_active,
            ),
        )
        self.b_release.visible = snap.estop
        self.b_estop.disabled = snap.estop
        self.b_start.disabled = session.running
        self.b_stop.disabled = not session.running
        self.t_participant.disabled = session.running
        self.d_condition.disabled = session.running
        if session.running:  # show what the running session was started with
            self.d_condition.value = session.condition  # type: ignore[misc]
            self.t_participant.value = session.participant  # type: ignore[misc]
        self._set_text("session", self.m_session, self._session_md(snap))
        self._set_text("health", self.m_health, self._health_md(snap))
        self._set_text("record", self.m_record, self._record_md(snap))
        self._render_log()
        self._sync_params(snap.params)
        self.questionnaire.refresh()
        if len(self._series) >= 2:
            self.scene.set_plots({key: self._series.data(key, snap.t_s) for key in PLOT_KEYS})

    def _set_text(self, key: str, handle: Any, text: str) -> None:
        if self._slow_texts.get(key) != text:
            self._slow_texts[key] = text
            handle.content = text

    def _sync_params(self, params: Params) -> None:
        """Set every slider to the controller's value, except one a person is changing.

        viser sets a moved slider's value *before* it calls ``on_update``, so this
        thread can see the new value before the callback has counted its command as
        in flight. Overwriting it then would make the callback read the old value
        back and send nothing: the person's change would be lost. So a slider whose
        value changed since the previous pass is left alone for one pass (its
        callback is running); one refused by the loop is put back on the next.
        """
        with self._inflight_lock:
            busy = {name for name, n in self._inflight.items() if n > 0}
        for name, handle in self.sliders.items():
            current = handle.value
            seen = self._slider_seen.get(name, current)
            self._slider_seen[name] = current
            if name in busy:
                continue  # a change from this console is on its way to the loop
            value = params.value(name)
            if current != value and current == seen:
                handle.value = value  # fires on_update with client None: ignored
                self._slider_seen[name] = value

    # --- panel text --------------------------------------------------------------------
    @staticmethod
    def _banner_html(estop: bool, running: bool, resetting: bool) -> str:
        if estop:
            return (
                '<div style="background:#d32f2f;color:white;padding:10px;border-radius:6px;'
                'font-weight:700;font-size:1.1em;text-align:center" data-estop="latched">'
                'E-STOP LATCHED — robot stopped<br><span style="font-weight:400;'
                'font-size:0.8em">press "Release e-stop" to resume</span></div>'
            )
        state, color = (
            ("RESET IN PROGRESS", "#ef6c00")
            if resetting
            else ("SESSION RUNNING", "#2e7d32")
            if running
            else ("NO SESSION", "#616161")
        )
        return (
            f'<div style="background:{color};color:white;padding:6px;border-radius:6px;'
            f'text-align:center;font-weight:600" data-estop="released">{state}'
            '<span style="font-weight:400;font-size:0.8em"> · press E for e-stop</span>'
            "</div>"
        )

    @staticmethod
    def _session_md(snap: LiveState) -> str:
        s = snap.session
        elapsed = int(s.elapsed_s)
        lines = [
            f"**Session {s.number or '–'}**: {'running' if s.running else 'stopped'}"
            f" · participant **{s.participant or '–'}** · condition **{s.condition}**",
            f"Elapsed **{elapsed // 60:02d}:{elapsed % 60:02d}** · BiPs **{s.bips}**"
            f" · completed **{'yes' if s.completed else 'no'}**",
        ]
        if len(snap.users) > 1:
            lines.append(
                " · ".join(
                    f"{_bold(u.user, u.user == snap.user)}"
                    f" {u.participant or '–'}: BiPs {u.bips}"
                    f"{'' if u.tracking.ok else ' (tracking STALE)'}"
                    for u in snap.users
                )
            )
        out = snap.outputs
        if out is not None and out.dog is not None:
            goal = f" → {out.dog.goal_name}" if out.dog.goal_name else ""
            lines.append(
                f"Dog **{out.dog.mode}**{goal}{' · guidance active' if out.guidance_active else ''}"
            )
        # The figures are the first user's (controller/runtime/app.py).
        first = snap.users[0].user if len(snap.users) > 1 else ""
        lines.extend(_metrics_lines(snap.metrics, first))
        return "  \n".join(lines)

    @staticmethod
    def _record_md(snap: LiveState) -> str:
        """Every declared field of the followed user's tick (``state.record``), so a stage
        output added to :mod:`controller.core.record_fields` shows here with no edit."""
        if not snap.record:
            return "*no tick yet*"
        from controller.core.record_fields import field_units

        units = field_units()
        return "  \n".join(
            f"`{name}` {value:.4g} {units.get(name, '')}".rstrip()
            for name, value in snap.record.items()
        )

    def _health_md(self, snap: LiveState) -> str:
        tr = snap.tracking
        timeout = snap.params.tracking_timeout_s

        def age(pose: object, age_s: float) -> str:
            if pose is None or not math.isfinite(age_s):
                return "none"
            flag = "ok" if age_s <= timeout else "**STALE**"
            return f"{age_s * 1000:.0f} ms {flag}"

        link = snap.link
        if link is None:
            link_text = "none"
        else:
            parts = ["connected" if link.connected else "**disconnected**"]
            if link.detail:
                parts.append(link.detail)
            if link.last_status_age_s is not None:
                parts.append(f"status {link.last_status_age_s * 1000:.0f} ms")
            if link.crc_errors:
                parts.append(f"CRC errors {link.crc_errors}")
            if link.watchdog_tripped:
                parts.append("**watchdog tripped**")
            link_text = ", ".join(parts)
        loop = snap.loop
        ticks = int(loop.get("ticks", 0))
        if self._rate_ref is None or snap.t_s - self._rate_ref[0] >= 2.0:
            if self._rate_ref is not None and snap.t_s > self._rate_ref[0]:
                span_s = snap.t_s - self._rate_ref[0]
                self._measured_rate_hz = (ticks - self._rate_ref[1]) / span_s
            self._rate_ref = (snap.t_s, ticks)
        jitter = loop.get("jitter_p99_ms", 0.0)
        rate = f"{self._measured_rate_hz:.1f}" if math.isfinite(self._measured_rate_hz) else "…"
        c = snap.counters
        return "  \n".join(
            [
                f"Tracking: HMD {age(tr.hmd, tr.hmd_age_s)} · robot "
                f"{age(tr.robot, tr.robot_age_s)} · leash {age(tr.leash, tr.leash_age_s)}",
                f"Robot link: {link_text}",
                f"Broker: {self.broker_status()}",
                f"Loop: {rate} Hz of {loop.get('rate_hz', 0):g} · tick "
                f"{loop.get('last_tick_ms', 0):.2f} ms (max {loop.get('max_tick_ms', 0):.1f}) · "
                f"jitter p99 {jitter:.2f} ms · overruns **{int(loop.get('overruns', 0))}**",
                f"Commands {c.get('commands', 0)} (refused {c.get('refused', 0)}) · "
                f"errors {c.get('errors', 0)}",
            ]
        )

    def _render_log(self) -> None:
        events = self.link.events_since(self._event_seq)
        if not events:
            return
        self._event_seq = events[-1][0]
        for _, event, t_unix in events:
            line = _event_line(event)
            if line:
                stamp = time.strftime("%H:%M:%S", time.localtime(t_unix))
                self._log_lines.appendleft(f"`{stamp}` {line}")
        self._set_text("log", self.m_log, "  \n".join(self._log_lines) or "*no events yet*")


NO_USER = "none"
"""The "Follow user" choice of no user: every user drawn alike, no city under the room."""


class _Browser:
    """One browser's "Follow user": its dropdown (viser's per-client GUI) and, while it
    follows anyone but the first user, its own :class:`SceneRenderer` overlay.

    The dropdown's callback runs on viser's thread and only notes the choice;
    the render thread takes it (:meth:`take_request`) and owns ``overlay``.
    """

    def __init__(self, client: viser.ClientHandle, *, order: float) -> None:
        self.client = client
        self.user: str | None = None
        """A user id, ``""`` for none, ``None`` for the first user (the shared scene)."""
        self.overlay: SceneRenderer | None = None
        self._request: str | None = None
        self.dropdown = client.gui.add_dropdown(
            "Follow user",
            ("u1",),
            visible=False,
            order=order,
            hint="The user this browser's scene and manual reset are about (a shared room; "
            "other browsers choose their own); the others are drawn in their own colours, "
            f"labelled. '{NO_USER}': every user alike, without the city.",
        )
        self.dropdown.on_update(self._changed)

    def _changed(self, event: Any) -> None:
        if event.client is not None:  # not our own set_users
            self._request = str(self.dropdown.value)

    def set_users(self, user_ids: tuple[str, ...]) -> None:
        if self.user and self.user not in user_ids:
            self.user = None
        self.dropdown.options = (*user_ids, NO_USER)
        self.dropdown.value = (  # type: ignore[misc]
            NO_USER if self.user == "" else self.user or user_ids[0]
        )
        self.dropdown.visible = len(user_ids) > 1

    def take_request(self, user_ids: tuple[str, ...]) -> bool:
        """Follow the user chosen; True when that changed whom this browser follows."""
        value, self._request = self._request, None
        if value is None or not user_ids or (value != NO_USER and value not in user_ids):
            return False
        new = "" if value == NO_USER else None if value == user_ids[0] else value
        changed = new != self.user
        self.user = new
        return changed


def _bold(text: str, bold: bool) -> str:
    return f"**{text}**" if bold else text


def _event_line(event: Event) -> str | None:
    d = event.data
    kind = event.kind
    if kind == "command":
        if d.get("ok"):
            return None  # its effect is logged as its own event
        return f"{d.get('who')}: {d.get('command')} refused ({d.get('reason')})"
    if kind == "params":
        changes = ", ".join(
            f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}"
            for k, v in d.get("changes", {}).items()
        )
        return f"{d.get('who')}: {changes or 'no change'}"
    if kind == "estop":
        return f"{d.get('who')}: **e-stop {'ENGAGED' if d.get('engaged') else 'released'}**"
    if kind == "session":
        return f"{d.get('who')}: session {d.get('action')}"
    if kind == "reset_start":
        return f"reset ({'manual' if d.get('manual') else 'boundary'}, {d.get('kind')})"
    if kind == "guidance":
        return "guidance " + ", ".join(f"{k}={v}" for k, v in d.items())
    if kind == "error":
        return f"**error** {d.get('source')}: {d.get('problem')}"
    return None


def serve_link(
    link: ControllerLink,
    room: Room,
    city: City | None,
    host: str = "127.0.0.1",
    port: int = 8080,
    *,
    render_hz: float = 20.0,
    broker_status: Callable[[], str] | None = None,
    label: str | None = "Active Haptic Guidance",
    questionnaire: QuestionnaireSink | None = None,
    presence_items: int = PRESENCE_ITEMS,
) -> Console:
    """Start the console over ``link`` on ``host:port`` and return it running.

    ``port=0`` picks a free port (``Console.port`` / ``Console.url`` say which;
    viser also moves to the next port when the one asked for is busy).
    ``broker_status`` returns the broker line of the Health panel.
    ``questionnaire`` is where the "Questionnaire" form stores scores
    (:class:`~controller.study.questionnaire.QuestionnaireSink`); by default
    the controller's, over the bus (:class:`~console.remote.RemoteQuestionnaire`).
    Lowers the interpreter's GIL switch interval to :data:`SWITCH_INTERVAL_S`
    if it is longer.
    """
    if sys.getswitchinterval() > SWITCH_INTERVAL_S:
        sys.setswitchinterval(SWITCH_INTERVAL_S)
    server = start_viser(host, port, label=label)  # a bad host/port: one-line ListenError
    try:
        console = Console(
            link,
            server,
            room,
            city,
            render_hz=render_hz,
            broker_status=broker_status,
            questionnaire=questionnaire if questionnaire is not None else RemoteQuestionnaire(link),
            presence_items=presence_items,
        )
    except BaseException:
        with _quiet_stdout():
            server.stop()
        raise
    return console.start()


def serve(
    controller: Controller,
    host: str = "127.0.0.1",
    port: int = 8080,
    *,
    render_hz: float = 20.0,
    broker_status: Callable[[], str] | None = None,
    label: str | None = "Active Haptic Guidance",
    questionnaire: QuestionnaireSink | None = None,
    presence_items: int = PRESENCE_ITEMS,
    state_rate_hz: float = 30.0,
) -> Console:
    """Start the console for ``controller`` on ``host:port`` and return it running.

    ``port=0`` picks a free port (``Console.port`` / ``Console.url`` say which;
    a busy port moves to the next free one). Raises
    :class:`~controller.io.listen.ListenError` at once when the host does not
    resolve or the port cannot be bound (see :func:`start_viser`).
    ``broker_status`` returns the broker line of the Health panel
    (``"in-process"`` by default). ``questionnaire`` is where the
    "Questionnaire" form stores scores: an object with ``questionnaire_target()``
    and ``save_questionnaire(...)``
    (:class:`~controller.study.questionnaire.QuestionnaireSink`), normally the
    :class:`~controller.runtime.session_recorder.ControllerRecorder` recording the
    sessions; without one the form says there is no recording and refuses.
    ``presence_items`` is the number of 7-point presence items on the form.
    Stop with ``Console.stop()`` or ``with serve(...) as console:``.

    In-process: the controller gets a :class:`~controller.io.bridge.ControllerBridge`
    on an :class:`~controller.io.bus.InProcessBus` (room ``local``) and the console
    reads its messages, exactly as a console in another process would; only the
    transport differs. ``state_rate_hz`` is that bridge's ``state`` rate (tests that
    tick by hand use the tick rate, so the console shows the last tick). ``ahg demo``
    and ``ahg run`` use :mod:`console.process` instead.
    """
    from controller.io.bridge import ControllerBridge
    from controller.io.bus import InProcessBus

    bus = InProcessBus()
    room_name = "local"
    bridge = ControllerBridge(controller, bus, room_name, state_rate_hz=state_rate_hz).attach()
    link = ControllerLink(bus, room_name)
    bridge.announce()
    city = controller.world.city
    console = serve_link(
        link,
        controller.world.room,
        city if isinstance(city, City) else None,
        host,
        port,
        render_hz=render_hz,
        broker_status=broker_status,
        label=label,
        questionnaire=questionnaire,
        presence_items=presence_items,
    )
    console.bridge = bridge
    return console


def _metrics_lines(m: Mapping[str, float | None], user: str = "") -> list[str]:
    """The session's guidance figures (docs/guidance.md), "–" where not measured;
    ``user`` names whose they are when several share the room."""
    if not m:
        return []

    def fmt(key: str, spec: str, scale: float = 1.0, unit: str = "") -> str:
        v = m.get(key)
        if v is None or not math.isfinite(v):
            return "–"
        return f"{v * scale:{spec}}{unit}"

    who = f"{user}: " if user else ""
    return [
        f"{who}BiPs/100 m **{fmt('bips_per_100m', '.1f')}**"
        f" · first BiP **{fmt('time_to_first_bip_s', '.0f', unit=' s')}**"
        f" · guidance → reset < 3 s **{fmt('guidance_reset_within_3s_share', '.0f', 100, ' %')}**",
        f"Follow: robot behind **{fmt('follow_robot_behind_share', '.0f', 100, ' %')}**"
        f" · leash taut **{fmt('follow_leash_taut_share', '.0f', 100, ' %')}**",
    ]
