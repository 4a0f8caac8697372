"""``ahg run --config lab.toml``: the live controller.

Tracking comes from ``ahg/<room>/tracking/*``, the robot is driven through
the lab file's ``[robot] port`` (a serial URL, ``"mqtt"`` for ``robot/drive``,
or none), outputs and commands use the topics of ``docs/mqtt.md``. The
participant page (``docs/xr.md``) is served and its URL printed; with
``--tracking xr`` the HMD pose comes from its WebXR session instead of
``tracking/hmd``. The loop
ticks when a fresh HMD pose of any user arrives and at least every 1/90 s. Ctrl-C (or
SIGTERM) stops the robot, publishes a retained ``offline`` status and exits.

The operator console runs in a process of its own (``ahg console``), attached
to this one over a local socket with the same messages as the broker (so it
needs no broker account, and nothing it does can make the loop late); other
consoles attach through the broker with ``ahg console --mqtt URL --room NAME``.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import gc
import json
import logging
import signal
import sys
from typing import Any

from controller.commands.arguments import (
    add_realtime_option,
    apply_realtime_option,
    port,
    positive_float,
)
from controller.commands.foxglove_options import (
    add_foxglove_options,
    check_foxglove,
    start_foxglove,
)
from controller.commands.xr_options import add_xr_options, check_xr_listen, start_participant
from controller.core.errors import InputError
from controller.core.frames import Pose2
from controller.core.presets import GUIDANCE_PRESETS
from controller.io.bridge import BusRobotLink, BusTrackingSource, ControllerBridge, run_live
from controller.io.bus import Bus, ThreadSafeWake
from controller.io.payloads import Topics, encode_status
from controller.ports.control import SessionInfo, UserPorts
from controller.ports.link import RobotLink
from controller.runtime.app import Controller
from controller.runtime.labfile import LabConfig, LabFileError, LabUser, load_lab
from controller.sim.replay import start_transform  # here, not in a session's first tick

log = logging.getLogger("ahg.run")


def _example_lab() -> str:
    from controller.core.assets import ASSETS_DIR

    return str(ASSETS_DIR / "lab.example.toml")


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = sub.add_parser(
        "run",
        help="run the live controller from a lab file (MQTT tracking, "
        "robot link, outputs and commands on MQTT)",
    )
    parser.add_argument(
        "--config",
        required=True,
        metavar="LAB.toml",
        help="the lab file (room, city, broker, robot port, parameters); a commented "
        f"example: {_example_lab()}",
    )
    parser.add_argument(
        "--duration-s",
        type=positive_float,
        default=None,
        help="stop after this many seconds (default: until Ctrl-C)",
    )
    parser.add_argument(
        "--rate-hz",
        type=positive_float,
        default=90.0,
        help="tick ceiling when tracking is silent (default 90)",
    )
    parser.add_argument(
        "--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR")
    )
    parser.add_argument(
        "--console-host",
        default="127.0.0.1",
        help="interface the operator console binds (default 127.0.0.1)",
    )
    parser.add_argument(
        "--console-port",
        type=port,
        default=8080,
        help="operator console port (default 8080; 0 picks a free one)",
    )
    parser.add_argument(
        "--guidance",
        choices=tuple(sorted(GUIDANCE_PRESETS)),
        default=None,
        help="guidance preset (docs/guidance.md), applied before the lab file's [params]; "
        "default: the lab file's guidance key, else predictive",
    )
    parser.add_argument("--no-console", action="store_true", help="run without the browser console")
    parser.add_argument(
        "--record",
        metavar="DIR",
        default=None,
        help="record every session to its own MCAP file in DIR (read them with ahg report DIR)",
    )
    add_state_dir_option(parser)
    add_realtime_option(parser)
    add_xr_options(parser, live=True)
    add_foxglove_options(parser)
    parser.set_defaults(func=run)


def add_state_dir_option(parser: argparse.ArgumentParser) -> None:
    """``--state-dir DIR``: where the e-stop latch file lives (controller.runtime.estop_latch)."""
    parser.add_argument(
        "--state-dir",
        metavar="DIR",
        default=None,
        help="where the e-stop latch survives restarts (estop-<room>.json; default: the "
        "--record DIR, else $XDG_STATE_HOME/ahg or ~/.local/state/ahg)",
    )


def state_dir_from_args(args: argparse.Namespace) -> str:
    """The state directory: ``--state-dir``, else ``--record``, else the user's state dir."""
    from controller.runtime.estop_latch import default_state_dir

    if getattr(args, "state_dir", None):
        return str(args.state_dir)
    if getattr(args, "record", None):
        return str(args.record)
    return str(default_state_dir())


class LiveRig:
    """A live controller with its bus, bridge, tracking sources and robot links.

    One tracking source and robot link per user of the lab file (``[[users]]``;
    else one user ``u1`` with ``[robot]``'s port); ``source`` and ``link`` are the
    first user's, ``link=`` replaces it. Every user's fresh HMD pose wakes the
    paced loop (:func:`~controller.runtime.loop.run_paced`); its tick budget
    keeps it at ``rate_hz`` however many trackers wake it, each tick taking
    the newest pose of every user, so with several trackers out of step a pose
    waits at most a period (one user's tracker at up to ``rate_hz`` starts its
    own tick on arrival).
    """

    def __init__(
        self,
        lab: LabConfig,
        *,
        rate_hz: float = 90.0,
        bus: Bus | None = None,
        room: Any = None,
        city: Any = None,
        link: RobotLink | None = None,
        not_from_bus: tuple[str, ...] = (),
    ) -> None:
        from controller.core.city import load_city
        from controller.core.room import load_room
        from controller.core.step import World
        from controller.core.wheels import ELEGOO_V4
        from controller.io.bridge import make_bus

        self.lab = lab
        topics = Topics(lab.mqtt_room)
        self.room = room if room is not None else load_room(lab.room)
        self.city = city if city is not None else load_city(lab.city)
        self.wake = ThreadSafeWake()
        users = lab.all_users
        self.sources = {u.user_id: BusTrackingSource(wake=self.wake) for u in users}
        self.source = self.sources[users[0].user_id]
        will = (topics.status, encode_status("offline", reason="connection lost"))
        self.bus = (
            bus if bus is not None else make_bus(lab.mqtt_url, will=will, **lab.broker_options)
        )
        self.links: list[RobotLink | None] = []
        for k, user in enumerate(users):
            if k == 0 and link is not None:
                self.links.append(link)
                continue
            try:
                self.links.append(
                    open_user_link(lab, user, self.bus, topics, first=k == 0, alias=len(users) > 1)
                )
            except BaseException:
                for opened in self.links:
                    if opened is not None:
                        opened.close()
                raise
        self.link = self.links[0]
        world = World(self.room, self.city, ELEGOO_V4.wheel_separation_m)
        ports = tuple(
            UserPorts(u.user_id, self.sources[u.user_id], self.links[k])
            for k, u in enumerate(users)
        )
        self.controller = Controller(
            world, lab.params, self.source, self.link, rate_hz=rate_hz, users=ports
        )
        self.bridge = ControllerBridge(
            self.controller,
            self.bus,
            lab.mqtt_room,
            sources=self.sources,
            not_from_bus=not_from_bus,
        ).attach()
        self.controller.session_hooks.append(self._align)
        # The room, city and meshes are long-lived: move them out of the collector's
        # generations so a full collection does not scan them in the middle of a tick.
        gc.collect()
        gc.freeze()
        self.controller.quiet_gc = True  # garbage collection between ticks only
        self.controller.sinks_after_tick = True  # publish and record outside the tick's timing

    def _align(self, action: str, info: SessionInfo) -> None:
        """At session start, put the user at the city task's start (as the simulator does)."""
        task = getattr(self.city, "task", None)
        if action != "start" or task is None:
            return
        start_V = Pose2(task.start_xy[0], task.start_xy[1], task.start_yaw_rad)
        controller = self.controller
        for k, user in enumerate(controller.snapshot().users):
            hmd = user.tracking.hmd
            if hmd is not None:
                state = controller.states[k]
                controller.set_state(k, state._replace(T_VP=start_transform(hmd, start_V)))

    async def run(self, stop: asyncio.Event) -> None:
        try:
            await run_live(self.controller, self.bus, stop, self.wake)
        finally:
            for link in self.links:
                if link is not None:
                    link.close()


def open_link(lab: LabConfig, bus: Bus, topics: Topics) -> RobotLink | None:
    """The first user's robot link (``[robot]``, or the first ``[[users]]`` table)."""
    return open_user_link(lab, lab.all_users[0], bus, topics, first=True)


def open_user_link(
    lab: LabConfig,
    user: LabUser,
    bus: Bus,
    topics: Topics,
    *,
    first: bool = False,
    alias: bool = False,
) -> RobotLink | None:
    """``user``'s robot link: serial, ``robot/drive`` over the bus, or none. Over the bus
    the first user's goes out on ``ahg/<room>/robot/drive`` (and, with ``alias``: several
    users, on ``.../<id>/robot/drive`` too), another's on ``ahg/<room>/<id>/robot/drive``."""
    port = user.robot_port
    if port is None:
        return None
    if port == "mqtt":
        own = topics.for_user(user.user_id)
        if first:
            return BusRobotLink(bus, topics, aliases=(own,) if alias else ())
        return BusRobotLink(bus, own)
    try:
        from controller.io import serial_link  # type: ignore[attr-defined,unused-ignore]
    except ImportError:
        raise LabFileError(
            f"{lab.source}: [robot] port {port!r}: the serial driver is not in "
            'this build yet; use port = "mqtt" (robot/drive topic) or leave '
            "it out to run without a robot"
        ) from None
    link: RobotLink = serial_link.SerialRobotLink(port, baudrate=user.robot_baudrate).start()
    return link


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(
        level=args.log_level, format="%(asctime)s %(name)s %(levelname)s %(message)s"
    )
    lab = load_lab(args.config, guidance=getattr(args, "guidance", None))
    if not args.no_console:
        from controller.io.listen import check_listen

        # Before the broker connection and the robot link: a bad host/port is one line.
        check_listen(args.console_host, args.console_port)
    check_xr_listen(args)
    check_foxglove(args)
    if not (args.rate_hz > 0):
        raise InputError("--rate-hz must be positive")
    tracking = getattr(args, "tracking", "mqtt")
    if tracking == "xr" and getattr(args, "no_xr", False):
        raise InputError("--tracking xr needs the participant page: drop --no-xr")
    xr_bodies: tuple[str, ...] = ()
    if tracking == "xr":
        xr_bodies = ("hmd", "leash") if getattr(args, "xr_leash_hand", None) else ("hmd",)
    local = None
    bus = None
    if not args.no_console:
        from controller.io.bridge import make_bus
        from controller.io.bus import FanoutBus
        from controller.io.local_bus import LocalBusServer

        topics = Topics(lab.mqtt_room)
        will = (topics.status, encode_status("offline", reason="connection lost"))
        local = LocalBusServer.private(lab.mqtt_room)
        bus = FanoutBus(make_bus(lab.mqtt_url, will=will, **lab.broker_options), local)
    rig = LiveRig(lab, rate_hz=args.rate_hz, bus=bus, not_from_bus=xr_bodies)
    apply_realtime_option(rig.controller, args)  # SCHED_FIFO loop thread, short GIL waits
    from controller.runtime.estop_latch import LatchStore, attach_estop_latch

    latch = LatchStore(state_dir_from_args(args), lab.mqtt_room)
    restored = attach_estop_latch(rig.controller, latch, bus=rig.bus, topics=Topics(lab.mqtt_room))
    if restored is not None and restored.engaged:
        print(
            f"ahg run: E-STOP LATCHED at start-up ({restored.problem or latch.path}); "
            "release it from the console or cmd/estop",
            file=sys.stderr,
        )
    recorder = None
    if getattr(args, "record", None) is not None:
        from controller.commands.recover import recover_at_start
        from controller.runtime.session_recorder import ControllerRecorder

        recover_at_start(args.record, "run")

        task = getattr(rig.city, "task", None)
        recorder = ControllerRecorder(
            args.record,
            room=rig.room,
            city=rig.city.name,
            source="live",
            time_limit_s=task.time_limit_s if task is not None else None,
            extra={"lab": str(lab.source)},
        ).attach(rig.controller)
        from controller.runtime.questionnaire_service import QuestionnaireService

        QuestionnaireService(rig.bridge, recorder)
    if lab.users:
        robot = (
            ", ".join(f"{u.user_id}: {u.robot_port or 'none'}" for u in lab.users)
            + f" ({len(lab.users)} users)"
        )
    else:
        robot = lab.robot_port or "none (no robot link: outputs only)"
    print(
        f"ahg run: room {lab.mqtt_room!r} on {lab.mqtt_url}, robot: {robot}; "
        "Ctrl-C to stop" + (f"; recording sessions to {args.record}" if recorder else ""),
        file=sys.stderr,
    )
    # The participant page first: a script that waits for the console's line finds both up.
    xr = None
    if hasattr(args, "xr_port"):
        xr = start_participant(
            rig.controller,
            args,
            sources=rig.sources if tracking == "xr" else None,
            questionnaire=recorder,
            file=sys.stderr,
        )
    foxglove = start_foxglove(rig.controller, args, "run")
    console = None
    if local is not None:
        from controller.commands.console import ConsoleProcess

        console = ConsoleProcess(
            local.path, lab.mqtt_room, host=args.console_host, port=args.console_port
        )
    try:
        asyncio.run(_main(rig, args.duration_s, console))
    finally:
        if xr is not None:
            xr.stop()
        if foxglove is not None:
            foxglove.stop()
        if recorder is not None:
            recorder.close()
    snap = rig.controller.snapshot()
    print(
        json.dumps(
            {
                "ticks": snap.loop["ticks"],
                "overruns": snap.loop["overruns"],
                "max_tick_ms": round(snap.loop["max_tick_ms"], 3),
                "mqtt": rig.bridge.figures(),
                "counters": snap.counters,
            }
        ),
        file=sys.stderr,
    )
    return 0


async def _main(rig: LiveRig, duration_s: float | None, console: Any = None) -> None:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, stop.set)
    timer: Any = None
    if duration_s is not None:
        timer = loop.call_later(duration_s, stop.set)
    if console is None:
        try:
            await rig.run(stop)
        finally:
            if timer is not None:
                timer.cancel()
        return
    # The loop stops on its own event, after the console (the robot stops last of all).
    from controller.commands.console import run_beside

    loop_stop = asyncio.Event()
    live = asyncio.create_task(rig.run(loop_stop), name="controller")
    try:
        await run_beside(
            console,
            live,
            stop,
            lambda url: print(f"Console: {url}", file=sys.stderr, flush=True),
        )
    finally:
        if timer is not None:
            timer.cancel()
        loop_stop.set()
        await live
