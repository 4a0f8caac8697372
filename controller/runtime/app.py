"""The live controller: one guidance ``step`` per 90 Hz tick, commands in, outputs out.

Everything that talks to the controller from another thread or task (the
console's viser thread, the MQTT bridge) goes through :meth:`Controller.submit`
(a thread-safe queue drained at the start of each tick) and reads
:meth:`Controller.snapshot` (an immutable value swapped in each tick). So the
loop never waits on a browser or a broker, and a slow consumer cannot slow
it.

Per tick:

1. apply queued commands (parameters all-or-nothing, e-stop latch, manual
   reset, session start/stop), each answered through its ``reply``;
2. ask the tracking source for the latest poses and decide staleness
   (``Params.tracking_timeout_s``);
3. ``step``;
4. command the robot: ``send`` the wheel speeds, or ``stop`` when the e-stop
   is latched, tracking is stale, no session runs or the step stopped it;
5. publish: snapshot, events log, and every registered sink (recorder,
   MQTT), each of which must only enqueue.

A sink or source that raises is reported as an ``error`` event and the loop
carries on with the robot stopped for that tick.

Several users (``users=``, docs/mqtt.md "Several users"): each has their own
tracking source, robot link and guidance state, and one tick steps them all
together (:func:`~controller.core.step.step_agents`). A user's stale tracking
(or stale robot pose) stops that user's robot only; the e-stop, a session
stop and a failed step stop every robot. ``state``, ``outputs``, ``source``,
``link`` and the snapshot's single-user fields are the first user's, so a
one-user controller is exactly as before.
"""

from __future__ import annotations

import asyncio
import itertools
import logging
import math
import queue
import sys
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from controller.core.events import EV_ERROR, Event
from controller.core.metrics import SessionMetrics
from controller.core.params import ParamError, Params
from controller.core.room import RoomError
from controller.core.step import (
    Inputs,
    Outputs,
    State,
    World,
    initial_state,
    step,
    step_agents,
)
from controller.core.tracking import TrackingSample
from controller.ports.control import (
    Command,
    SessionInfo,
    Snapshot,
    TrackingSource,
    UserPorts,
    UserSnapshot,
)
from controller.ports.link import LinkHealth, RobotLink
from controller.runtime.loop import GcMonitor, LoopStats, TickGc, run_fixed_rate, run_paced
from controller.runtime.realtime import RealtimeThread, Scheduling

__all__ = ["Controller"]

log = logging.getLogger("ahg.controller")

EV_COMMAND = "command"
EV_PARAMS = "params"
EV_ESTOP = "estop"
EV_SESSION = "session"
FIGURES_PERIOD_S = 0.5
"""How often the session's guidance figures are recomputed for the snapshot (s)."""

COMMAND_KINDS = ("reset", "estop", "params", "session")

MAX_USERS = 4
"""Users sharing one room live, as ``ahg sim --users`` (OpenRDW simulates 1 to 4)."""


class Controller:
    """Owns the guidance state and runs the tick. See the module docstring.

    ``on_session`` is called on the loop's thread with ``(action, info)`` when a
    session starts or stops (the simulator resets its participant there; the
    recorder opens and closes files).

    ``source`` and ``link`` are user ``u1``'s; ``users`` (instead) lists every
    user's :class:`~controller.ports.control.UserPorts`, at most
    :data:`MAX_USERS`, ids unique.
    """

    def __init__(
        self,
        world: World,
        params: Params,
        source: TrackingSource,
        link: RobotLink | None,
        *,
        rate_hz: float = 90.0,
        clock: Callable[[], float] = time.monotonic,
        start_T_VP: Any = None,
        wake_early_s: float = 0.002,
        users: Sequence[UserPorts] | None = None,
    ) -> None:
        world.room.check_fits(params.reset_buffer_m)
        if users is None:
            users = (UserPorts("u1", source, link),)
        users = tuple(users)
        ids = [u.user_id for u in users]
        if not 1 <= len(users) <= MAX_USERS:
            raise ValueError(f"users: expected 1 to {MAX_USERS}, got {len(users)}")
        if len(set(ids)) != len(ids):
            raise ValueError(f"users: ids must be unique, got {ids}")
        self.world = world
        self.params = params
        self.users: tuple[UserPorts, ...] = users
        self.user_ids: tuple[str, ...] = tuple(ids)
        self.rate_hz = rate_hz
        self.clock = clock
        self.wake_early_s = wake_early_s  # see controller.runtime.loop: precise wake-up
        self.states: tuple[State, ...] = tuple(
            initial_state(world, start_T_VP, uid) for uid in self.user_ids
        )
        self.all_outputs: tuple[Outputs | None, ...] = (None,) * len(users)
        self.estop = False
        self.estop_hooks: list[Callable[[bool, str], Mapping[str, Any]]] = []
        """Called on the loop's thread with ``(engaged, who)`` on every e-stop command,
        after the robot is stopped and before the ack; what they return joins the ack
        (:mod:`controller.runtime.estop_latch` persists the latch there)."""
        self.session = SessionInfo(condition=params.condition)
        self.metrics = SessionMetrics()
        """The running (or last) session's figures, fed every running tick."""
        self._figures: Mapping[str, float | None] = {}
        self._figures_at_s = -math.inf
        self.loop_stats = LoopStats(rate_hz)
        self.scheduling = Scheduling("SCHED_OTHER", 0, sys.getswitchinterval())
        """How :meth:`run` is scheduled (``state.loop.realtime_priority``: its
        ``SCHED_FIFO`` priority, 0 when normally scheduled)."""
        self.counters: dict[str, int] = {"commands": 0, "refused": 0, "errors": 0}
        self.sinks: list[Callable[[Outputs, Snapshot], None]] = []
        self.session_hooks: list[Callable[[str, SessionInfo], None]] = []
        self.events: deque[tuple[int, Event]] = deque(maxlen=4096)
        self._event_seq = itertools.count(1)
        self._last_seq = 0
        self._commands: queue.SimpleQueue[Command] = queue.SimpleQueue()
        self._external: queue.SimpleQueue[Event] = queue.SimpleQueue()
        self._reset_requested: set[int] = set()
        self._last_tick_s: float | None = None
        self._tracking: tuple[TrackingSample, ...] = (TrackingSample.empty(),) * len(users)
        self._tracking_ok: tuple[bool, ...] = (False,) * len(users)
        self._bips: list[int] = [0] * len(users)
        self._jitter_at_s = -math.inf
        self._jitter_p99_ms = 0.0
        self._gc_figures: dict[str, float] = {}
        """What the between-ticks collector did (``state.loop.gc_*``, once a second):
        full collections run, put off and forced, the last one's duration, and the
        unreachable objects all collections found."""
        self._inputs: tuple[Inputs | None, ...] = (None,) * len(users)
        self._dt_s = 0.0
        self.tick_gc: TickGc | None = None
        self._snapshot = self._make_snapshot(0.0)
        self._defer_sinks = False
        self._pending: list[tuple[Outputs, Snapshot]] = []
        self.tick_gc_figures: dict[str, Any] = {}
        """The last run's :meth:`~controller.runtime.loop.TickGc.figures` (``ahg bench
        loop`` reports them)."""
        self.quiet_gc = False
        """:meth:`run` collects garbage between ticks only (``ahg demo``, ``ahg run``)."""
        self.sinks_after_tick = False
        """:meth:`run` calls the sinks after each tick, outside its timing (demo, run)."""
        self.realtime_priority = 0
        """:meth:`run` puts its thread under ``SCHED_FIFO`` at this priority (0: normal
        scheduling; ``ahg demo`` and ``ahg run`` ask for
        :data:`~controller.runtime.realtime.DEFAULT_PRIORITY`)."""
        self.switch_interval_s: float | None = None
        """GIL switch interval while :meth:`run` runs (``None``: the interpreter's)."""
        self._realtime: RealtimeThread | None = None
        """The running loop's real-time scheduling, when granted (it adopts new threads)."""
        self._adopted_at_s = -math.inf
        self.gc_monitor = GcMonitor(self.loop_stats)
        self.sink_seconds: dict[str, list[float]] = {}
        """Per sink: [calls, total s, longest s] (``ahg bench loop`` reports them)."""

    # --- the first user (a single-user controller's whole state) ----------------------
    @property
    def state(self) -> State:
        """User ``u1``'s guidance state (:attr:`states`: every user's)."""
        return self.states[0]

    @state.setter
    def state(self, value: State) -> None:
        self.states = (value, *self.states[1:])

    def set_state(self, index: int, value: State) -> None:
        """Replace user ``index``'s state (loop thread: a session hook aligning ``T_VP``)."""
        states = list(self.states)
        states[index] = value
        self.states = tuple(states)

    @property
    def outputs(self) -> Outputs | None:
        """User ``u1``'s latest outputs (:attr:`all_outputs`: every user's)."""
        return self.all_outputs[0]

    @property
    def source(self) -> TrackingSource:
        return self.users[0].source

    @source.setter
    def source(self, value: TrackingSource) -> None:
        self.users = (UserPorts(self.user_ids[0], value, self.users[0].link), *self.users[1:])

    @property
    def link(self) -> RobotLink | None:
        return self.users[0].link

    @link.setter
    def link(self, value: RobotLink | None) -> None:
        self.users = (UserPorts(self.user_ids[0], self.users[0].source, value), *self.users[1:])

    def _stop_all(self) -> None:
        """Stop every robot now (each link tried, whatever the others do)."""
        for user in self.users:
            if user.link is not None:
                try:
                    user.link.stop()
                except Exception:
                    log.exception("robot link %s stop failed", user.user_id)

    # --- thread-safe API ---------------------------------------------------------
    def submit(self, command: Command) -> None:
        """Queue a command from any thread; it is applied at the next tick."""
        self._commands.put(command)

    def log_external(self, event: Event) -> None:
        """Log an event from a bridge (a refused MQTT message...) from any thread.

        It is queued and enters the events log at the next tick, after the
        commands; unlike a source or sink error it does not stop the robot.
        """
        self._external.put(event)

    def snapshot(self) -> Snapshot:
        """The latest snapshot (immutable; safe from any thread)."""
        return self._snapshot

    def events_since(self, seq: int) -> list[tuple[int, Event]]:
        """Events with a sequence number above ``seq`` still in the log."""
        return [item for item in list(self.events) if item[0] > seq]

    # --- the loop ----------------------------------------------------------------
    async def run(
        self, stop: asyncio.Event | None = None, *, wake: asyncio.Event | None = None
    ) -> LoopStats:
        """Tick at ``rate_hz`` until ``stop`` is set; the robot is stopped on the way out.

        With ``wake`` (set by a live tracking source when a fresh pose arrives)
        the loop ticks on arrival and at the latest one period after the last
        tick (:func:`~controller.runtime.loop.run_paced`), so a pose does not wait for
        the next fixed deadline.

        The tick itself only samples, steps, commands the robot and swaps the
        snapshot; the sinks (bridge, recorder, simulated lab) run right after it,
        outside its timing (:meth:`after_tick`; ``sinks_after_tick = False``
        runs them inside, as before). With ``quiet_gc`` the garbage collector
        runs between ticks only (:class:`~controller.runtime.loop.TickGc`).
        ``gc_monitor`` times every collection and says whether it hit a tick.
        With ``realtime_priority`` the loop's thread runs under ``SCHED_FIFO``
        while it ticks, and the process's other Python threads below it
        (:mod:`controller.runtime.realtime`; ``scheduling`` says whether it was
        granted).
        """
        realtime = RealtimeThread(self.realtime_priority, self.switch_interval_s)
        with realtime as scheduling:
            self.scheduling = scheduling
            self._realtime = realtime if scheduling.realtime else None
            if self.realtime_priority and not scheduling.realtime:
                log.warning("loop at normal priority: %s", scheduling.detail)
            try:
                return await self._run(stop, wake)
            finally:
                self._realtime = None

    async def _run(self, stop: asyncio.Event | None, wake: asyncio.Event | None) -> LoopStats:
        self._defer_sinks = self.sinks_after_tick
        if self.quiet_gc:
            self._prepare_world()
            self.tick_gc = TickGc().start()
        self.gc_monitor = GcMonitor(self.loop_stats).install()  # after the start-up collection
        after = self.after_tick if (self._defer_sinks or self.tick_gc is not None) else None
        try:
            if wake is not None:
                return await run_paced(
                    self.tick,
                    self.rate_hz,
                    wake,
                    stats=self.loop_stats,
                    clock=self.clock,
                    stop=stop,
                    after=after,
                )
            return await run_fixed_rate(
                self.tick,
                self.rate_hz,
                stats=self.loop_stats,
                clock=self.clock,
                stop=stop,
                wake_early_s=self.wake_early_s,
                after=after,
            )
        finally:
            self._defer_sinks = False
            pending, self._pending = self._pending, []
            for out, snap in pending:
                self._run_sinks(out, snap)
            if self.tick_gc is not None:
                self.tick_gc.stop()
                self.tick_gc_figures = self.tick_gc.figures()
                self.tick_gc = None
            self.gc_monitor.remove()
            self._stop_all()

    def _prepare_world(self) -> None:
        """Build now what the step would build in a session's first ticks: the city's
        ray caster (the dog's goal checks; an Embree scene and its imports, tens of
        ms), so that no tick waits for it and the collector's start-up freeze keeps it."""
        city = getattr(self.world, "city", None)
        if city is not None and isinstance(getattr(type(city), "rays", None), property):
            _ = city.rays

    def tick(self, now_s: float) -> None:
        """One controller tick at monotonic time ``now_s``."""
        dt = 0.0 if self._last_tick_s is None else now_s - self._last_tick_s
        self._last_tick_s = now_s
        self._drain_commands(now_s)
        p = self.params
        timeout = p.tracking_timeout_s
        running = self.session.running
        stopped = self.estop or not running
        samples: list[TrackingSample] = []
        inputs_list: list[Inputs] = []
        allowed: list[bool] = []
        for k, user in enumerate(self.users):
            try:
                sample = user.source.sample(now_s, self.all_outputs[k])
            except Exception as exc:  # a broken source must not stop the loop
                self._error(now_s, "tracking" if k == 0 else f"tracking {user.user_id}", exc)
                sample = TrackingSample.empty()
            samples.append(sample)
            tracking_ok = sample.hmd is not None and sample.hmd_age_s <= timeout
            robot_ok = sample.robot is not None and sample.robot_age_s <= timeout
            leash = sample.leash if sample.leash_age_s <= timeout else None
            inputs_list.append(
                Inputs(
                    now_s,
                    sample.hmd,
                    tracking_ok,
                    k in self._reset_requested and running,
                    leash,
                    sample.robot,
                    robot_ok,
                    stopped,
                )
            )
            allowed.append(tracking_ok and robot_ok and running)
        self._reset_requested = set()
        self._tracking = tuple(samples)
        self._tracking_ok = tuple(i.tracking_ok for i in inputs_list)
        inputs = tuple(inputs_list)
        self._inputs = inputs
        self._dt_s = dt
        try:
            if len(inputs) == 1:
                state, out = step(self.states[0], inputs[0], p, dt)
                self.states = (state,)
                outs: tuple[Outputs, ...] = (out,)
            else:
                self.states, outs = step_agents(self.states, inputs, p, dt)
        except Exception as exc:  # a bug in the core must not kill the loop; stop the robots
            self._error(now_s, "step", exc)
            self.states = tuple(s._replace(user_P=None) for s in self.states)
            self._tracking_ok = (False,) * len(self.users)
            self._snapshot = self._make_snapshot(now_s)
            return
        self.all_outputs = outs
        for k, out in enumerate(outs):
            for event in out.events:
                self._log_event(event)
            self._command_robot(self.users[k].link, out, allowed[k])
        if running:
            for k, out in enumerate(outs):
                self._bips[k] += sum(1 for e in out.events if e.kind == "bip")
            self.metrics.add(outs[0], dt, inputs[0].robot)  # the first user's figures
            if now_s - self._figures_at_s >= FIGURES_PERIOD_S:
                self._figures_at_s = now_s
                self._figures = self.metrics.guidance_figures()
            info = self.session
            self.session = SessionInfo(
                True,
                info.participant,
                info.condition,
                info.started_s,
                now_s - (info.started_s or now_s),
                sum(self._bips),
                info.completed,
                info.number,
                info.participants,
            )
        snap = self._make_snapshot(now_s)
        self._snapshot = snap
        out0 = outs[0]
        if self._defer_sinks:
            self._pending.append((out0, snap))
        else:
            self._run_sinks(out0, snap)

    def _run_sinks(self, out: Outputs, snap: Snapshot) -> None:
        clock = time.perf_counter
        for sink in list(self.sinks):
            t0 = clock()
            try:
                sink(out, snap)
            except Exception as exc:
                self._error(snap.t_s, f"sink {getattr(sink, '__name__', sink)!r}", exc)
            took = clock() - t0
            name = getattr(sink, "__qualname__", None) or repr(sink)
            row = self.sink_seconds.get(name)
            if row is None:
                self.sink_seconds[name] = [1.0, took, took]
            else:
                row[0] += 1.0
                row[1] += took
                row[2] = max(row[2], took)

    def after_tick(self, slack_s: float) -> None:
        """What :meth:`run` does between ticks: the sinks of the tick just done (publish,
        record, the simulated lab), then garbage collection if there is time left."""
        t0 = time.perf_counter()
        pending, self._pending = self._pending, []
        for out, snap in pending:
            self._run_sinks(out, snap)
        if self._realtime is not None and t0 - self._adopted_at_s >= 1.0:
            # Threads started since (a session's recorder writer) join the loop's
            # real-time class below it (controller/runtime/realtime.py, "The other threads").
            self._adopted_at_s = t0
            self._realtime.adopt_threads()
        if self.tick_gc is not None:
            self.tick_gc.after_tick(slack_s - (time.perf_counter() - t0))

    def _command_robot(self, link: RobotLink | None, out: Outputs, allowed: bool) -> None:
        if link is None:
            return
        drive = out.drive
        try:
            if (
                self.estop
                or not allowed
                or not (math.isfinite(drive.left_mps) and math.isfinite(drive.right_mps))
            ):
                link.stop()
            else:
                link.send(drive.left_mps, drive.right_mps)
        except Exception as exc:
            self._error(out.t_s, "robot link", exc)

    # --- commands ----------------------------------------------------------------
    def _drain_commands(self, now_s: float) -> None:
        while not self._external.empty():
            try:
                self._log_event(self._external.get_nowait())
            except queue.Empty:
                break
        while True:
            try:
                command = self._commands.get_nowait()
            except queue.Empty:
                return
            self.counters["commands"] += 1
            try:
                result = self._apply(command, now_s)
            except Exception as exc:  # a bug in a handler must not kill the loop
                log.exception("command %s failed", command.kind)
                result = {"ok": False, "reason": f"internal error: {exc}"}
            if not result.get("ok"):
                self.counters["refused"] += 1
            result = {"id": command.id, "kind": command.kind, **result}
            logged = {k: v for k, v in result.items() if k != "kind"}
            self._log_event(
                Event(EV_COMMAND, now_s, {"who": command.who, "command": command.kind, **logged})
            )
            if command.reply is not None:
                try:
                    command.reply(result)
                except Exception:
                    log.exception("reply to %s failed", command.who)

    def _apply(self, command: Command, now_s: float) -> dict[str, Any]:
        kind = command.kind
        payload = command.payload
        if kind == "reset":
            user = payload.get("user", self.user_ids[0])
            if user not in self.user_ids:
                return {
                    "ok": False,
                    "reason": f"reset: unknown user {user!r}; "
                    f"expected one of {list(self.user_ids)}",
                }
            k = self.user_ids.index(user)
            if not self.session.running:
                return {"ok": False, "reason": "no session is running"}
            if self.states[k].reset is not None:
                return {"ok": False, "reason": f"a reset of {user} is already in progress"}
            self._reset_requested.add(k)
            log.info("manual reset of %s by %s", user, command.who)
            return {"ok": True, **({"user": user} if len(self.user_ids) > 1 else {})}
        if kind == "estop":
            engage = payload.get("engage", True)
            if not isinstance(engage, bool):
                return {"ok": False, "reason": "estop: 'engage' must be true or false"}
            self.estop = engage
            if engage:
                self._stop_all()  # now, not at the end of the tick
            extra: dict[str, Any] = {}
            for hook in list(self.estop_hooks):
                try:
                    extra.update(hook(engage, command.who))
                except Exception as exc:
                    self._error(now_s, f"e-stop hook {hook!r}", exc)
            log.warning("e-stop %s by %s", "ENGAGED" if engage else "released", command.who)
            self._log_event(Event(EV_ESTOP, now_s, {"engaged": engage, "who": command.who}))
            return {"ok": True, "estop": engage, **extra}
        if kind == "params":
            return self._apply_params(payload, command.who, now_s)
        if kind == "session":
            return self._apply_session(payload, command.who, now_s)
        return {
            "ok": False,
            "reason": f"unknown command {kind!r}; expected one of {list(COMMAND_KINDS)}",
        }

    def _apply_params(self, changes: Mapping[str, Any], who: str, now_s: float) -> dict[str, Any]:
        if not isinstance(changes, Mapping) or not changes:
            return {"ok": False, "reason": "params: expected a non-empty object of changes"}
        from controller.core.params import SCHEMA

        frozen = [
            n
            for n in changes
            if n in SCHEMA
            and not SCHEMA[n].live
            and self.session.running
            and changes[n] != self.params.value(n)
        ]
        if frozen:
            return {
                "ok": False,
                "reason": f"{', '.join(frozen)}: cannot change while a "
                "session runs (set it when starting the session)",
            }
        try:
            new = self.params.updated(changes)
        except ParamError as exc:
            return {"ok": False, "reason": str(exc), "problems": list(exc.problems)}
        try:
            self.world.room.check_fits(new.reset_buffer_m)
        except RoomError as exc:
            return {"ok": False, "reason": str(exc)}
        old = self.params
        self.params = new
        diff = {n: getattr(new, n) for n in changes if getattr(new, n) != getattr(old, n)}
        log.info("params %s by %s", diff, who)
        self._log_event(Event(EV_PARAMS, now_s, {"changes": diff, "who": who}))
        return {"ok": True, "applied": diff}

    def _apply_session(self, payload: Mapping[str, Any], who: str, now_s: float) -> dict[str, Any]:
        action = payload.get("action")
        if action == "start":
            if self.session.running:
                return {"ok": False, "reason": "a session is already running; stop it first"}
            participant = payload.get("participant", "")
            condition = payload.get("condition", self.params.condition)
            if not isinstance(participant, str) or len(participant) > 64:
                return {
                    "ok": False,
                    "reason": "session: 'participant' must be a string of at most 64 characters",
                }
            named = payload.get("participants", {})
            if not isinstance(named, Mapping) or any(
                u not in self.user_ids or not isinstance(v, str) or len(v) > 64
                for u, v in named.items()
            ):
                return {
                    "ok": False,
                    "reason": "session: 'participants' must map user ids "
                    f"{list(self.user_ids)} to strings of at most 64 characters",
                }
            participants = tuple(
                named.get(uid, participant if k == 0 else f"{participant}-{uid}")
                for k, uid in enumerate(self.user_ids)
            )
            participant = participants[0]
            try:
                self.params = self.params.updated({"condition": condition})
            except ParamError as exc:
                return {"ok": False, "reason": f"session: {exc}"}
            number = self.session.number + 1
            self.session = SessionInfo(
                True, participant, self.params.condition, now_s, 0.0, 0, False, number, participants
            )
            self._bips = [0] * len(self.users)
            self.states = tuple(
                initial_state(self.world, s.T_VP, uid)
                for s, uid in zip(self.states, self.user_ids, strict=True)
            )
            self.metrics = SessionMetrics()
            self._figures = {}
            self._figures_at_s = -math.inf
            self._notify_session("start")
            self._log_event(
                Event(
                    EV_SESSION,
                    now_s,
                    {
                        "action": "start",
                        "who": who,
                        "participant": participant,
                        "condition": self.params.condition,
                        "number": number,
                        **({"participants": list(participants)} if len(participants) > 1 else {}),
                    },
                )
            )
            return {"ok": True, "number": number}
        if action == "stop":
            if not self.session.running:
                return {"ok": False, "reason": "no session is running"}
            info = self.session
            self._figures = self.metrics.guidance_figures()
            self.session = SessionInfo(
                False,
                info.participant,
                info.condition,
                info.started_s,
                info.elapsed_s,
                info.bips,
                info.completed,
                info.number,
                info.participants,
            )
            self._stop_all()
            self._notify_session("stop")
            self._log_event(
                Event(
                    EV_SESSION,
                    now_s,
                    {"action": "stop", "who": who, "elapsed_s": info.elapsed_s, "bips": info.bips},
                )
            )
            return {"ok": True}
        return {"ok": False, "reason": "session: 'action' must be 'start' or 'stop'"}

    def mark_completed(self) -> None:
        """The task was completed (the simulator or the renderer says so)."""
        info = self.session
        self.session = SessionInfo(
            info.running,
            info.participant,
            info.condition,
            info.started_s,
            info.elapsed_s,
            info.bips,
            True,
            info.number,
            info.participants,
        )

    def _notify_session(self, action: str) -> None:
        for hook in list(self.session_hooks):
            try:
                hook(action, self.session)
            except Exception as exc:
                self._error(self._last_tick_s or 0.0, f"session hook {hook!r}", exc)

    # --- bookkeeping -------------------------------------------------------------
    def _log_event(self, event: Event) -> None:
        seq = next(self._event_seq)
        self._last_seq = seq
        self.events.append((seq, event))

    def _error(self, t_s: float, where: str, exc: BaseException) -> None:
        self.counters["errors"] += 1
        log.error("%s: %s", where, exc, exc_info=exc)
        self._log_event(Event(EV_ERROR, t_s, {"source": where, "problem": str(exc)}))
        self._stop_all()

    def _make_snapshot(self, now_s: float) -> Snapshot:
        stats = self.loop_stats
        users = []
        participants = self.session.participants
        for k, user in enumerate(self.users):
            link_health = None
            if user.link is not None:
                try:
                    link_health = user.link.health()
                except Exception:
                    link_health = LinkHealth(connected=False, detail="health unavailable")
            users.append(
                UserSnapshot(
                    user.user_id,
                    self.all_outputs[k],
                    self._tracking[k],
                    self._tracking_ok[k],
                    link_health,
                    self._inputs[k],
                    self._bips[k],
                    participants[k] if k < len(participants) else "",
                )
            )
        first = users[0]
        if now_s - self._jitter_at_s >= 1.0:  # a 1000-bin walk: once a second is plenty
            self._jitter_at_s = now_s
            self._jitter_p99_ms = stats.jitter_p99_total_ms()
            if self.tick_gc is not None:
                self._gc_figures = self.tick_gc.state_figures()
        loop = {
            "rate_hz": stats.rate_hz,
            "ticks": stats.ticks,
            "overruns": stats.overruns,
            "overruns_after_1s": stats.overruns_after_warmup,
            "jitter_p99_ms": self._jitter_p99_ms,
            "last_tick_ms": stats.last_tick_s * 1000.0,
            "max_tick_ms": stats.max_tick_s * 1000.0,
            "realtime_priority": self.scheduling.priority,
            **self._gc_figures,
        }
        return Snapshot(
            now_s,
            first.outputs,
            self.params,
            self.session,
            self.estop,
            first.tracking,
            first.tracking_ok,
            first.link,
            loop,
            dict(self.counters),
            self._last_seq,
            first.inputs,
            self._dt_s,
            tuple(users),
            self._figures,
        )
