"""``ahg demo``: a simulated session with the operator console; no hardware, no broker.

A simulated participant walks the default room and city with the dog, the
robot and the leash, driven by the live controller at 90 Hz in this
process's main asyncio loop. The console runs in a process of its own
(``ahg console``, served on ``--host``/``--port``, its URL printed on
stdout) and talks to the controller over a local socket with the MQTT
messages, so the browsers can never make the loop late. A first session is
started at once so something moves; later sessions are started from the
console. Ctrl-C (or SIGTERM, or ``--seconds``) stops the loop, stops the
robot and ends the console.

The participant page (``docs/xr.md``) is served too: its URL is printed as
``Participant view: http://127.0.0.1:8090/`` (``--xr-port``, ``--xr-host``
for HTTPS on the lab network, ``--no-xr``).

``--record DIR`` writes every session to its own MCAP file in DIR.
``--users N`` (1 to 4) runs N simulated participants, each with their own
``T_VP``, dog and robot, in one room (as ``ahg sim --users``); their topics are
``ahg/<room>/<user>/...`` (docs/mqtt.md) and ``--record`` writes one file per user.
``--mqtt URL`` runs the same demo on a real broker as well: the controller
publishes ``vr/redirection``, ``vr/dog``, ``state``, ``events``, ``params``
and ``status`` under ``ahg/<room>/`` and obeys ``cmd/*`` there (``<room>``
is the room's name, e.g. ``lab-4x4``, or ``--mqtt-room``), so more consoles
can attach with ``ahg console --mqtt URL --room <room>``; its own console
stays on the local socket. ``--no-console`` runs without one (``ahg console
--local SOCKET`` attaches later; the path is printed).
With ``--mqtt`` the e-stop latch survives a restart (``--state-dir``, as ``ahg run``).
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import sys
from typing import TYPE_CHECKING

from controller.commands.arguments import (
    add_realtime_option,
    add_render_hz_option,
    add_seconds_option,
    apply_realtime_option,
    port,
)
from controller.commands.foxglove_options import (
    add_foxglove_options,
    check_foxglove,
    start_foxglove,
)
from controller.commands.sim import add_session_options, config_from_args
from controller.commands.xr_options import add_xr_options, check_xr_listen, start_participant

if TYPE_CHECKING:  # start-up: heavy modules are imported where they are used
    from controller.study.questionnaire import QuestionnaireSink


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = sub.add_parser(
        "demo",
        help="simulated participant, dog and robot with the console in the browser",
        description=__doc__.split("\n\n", 1)[1] if __doc__ else None,
    )
    add_session_options(parser)
    parser.set_defaults(task="explore", duration_s=3600.0)
    parser.add_argument(
        "--host",
        default="127.0.0.1",
        help="interface the console binds (default 127.0.0.1; the console has "
        "no authentication, so think before using 0.0.0.0)",
    )
    parser.add_argument(
        "--port", type=port, default=8080, help="console port (default 8080; 0 picks a free one)"
    )
    parser.add_argument(
        "--participant", default="demo", help="participant id of the first session (default demo)"
    )
    parser.add_argument(
        "--no-autostart",
        action="store_true",
        help="do not start a first session; start it from the console",
    )
    add_render_hz_option(parser)
    add_seconds_option(parser)
    parser.add_argument(
        "--record",
        metavar="DIR",
        default=None,
        help="record every session to its own MCAP file in DIR",
    )
    parser.add_argument(
        "--mqtt",
        metavar="URL",
        default=None,
        help="also run on this broker (mqtt://host:port, mqtts://...): "
        "publish the outputs and obey cmd/* under ahg/<room>/",
    )
    parser.add_argument(
        "--no-console",
        action="store_true",
        help="do not start the console process (attach one with ahg console --local SOCKET)",
    )
    parser.add_argument(
        "--mqtt-room",
        metavar="NAME",
        default=None,
        help="topic room name (default: the room's name)",
    )
    from controller.commands.run import add_state_dir_option

    add_state_dir_option(parser)
    add_realtime_option(parser)
    add_xr_options(parser, live=False)
    add_foxglove_options(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from controller.io.listen import check_listen

    check_listen(args.host, args.port)  # before anything starts: a bad --host/--port is one line
    check_xr_listen(args)
    check_foxglove(args)
    import asyncio

    from controller.runtime.lab import simulated_controller

    config = config_from_args(args)
    controller, lab = simulated_controller(config)
    recorder = None
    if args.record is not None:
        from controller.commands.recover import recover_at_start
        from controller.runtime.session_recorder import ControllerRecorder

        recover_at_start(args.record, "demo")

        task = lab.city.task
        recorder = ControllerRecorder(
            args.record,
            room=lab.room,
            city=lab.city.name,
            source="demo",
            time_limit_s=task.time_limit_s if task is not None else None,
            extra={"seed": args.seed},
        ).attach(controller)
        print(f"Recording sessions to {args.record}", flush=True)
    try:
        asyncio.run(_serve(controller, args, recorder))
    finally:
        lab.close()
        if recorder is not None:
            recorder.close()
    print("ahg demo: stopped (robot stopped, console closed)", flush=True)
    return 0


async def _serve(
    controller: object, args: argparse.Namespace, recorder: QuestionnaireSink | None = None
) -> None:
    import asyncio

    from controller.commands.console import ConsoleProcess, run_beside
    from controller.io.bridge import ControllerBridge, run_live
    from controller.io.bus import Bus, FanoutBus
    from controller.io.local_bus import LocalBusServer
    from controller.io.payloads import validate_room
    from controller.ports.control import Command
    from controller.runtime.app import Controller

    assert isinstance(controller, Controller)
    controller.quiet_gc = True  # garbage collection between ticks only
    controller.sinks_after_tick = True  # publish and record outside the tick's timing
    apply_realtime_option(controller, args)  # SCHED_FIFO loop thread, short GIL waits
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, stop.set)
    if args.seconds is not None:
        loop.call_later(args.seconds, stop.set)
    room_name = validate_room(args.mqtt_room or _topic_room(controller.world.room.name))
    local = LocalBusServer.private(room_name)
    bus: Bus = local
    if args.mqtt is not None:
        from controller.io.bridge import make_bus
        from controller.io.payloads import Topics, encode_status

        will = (Topics(room_name).status, encode_status("offline", reason="connection lost"))
        bus = FanoutBus(make_bus(args.mqtt, will=will), local)
        from controller.commands.run import state_dir_from_args
        from controller.runtime.estop_latch import LatchStore, attach_estop_latch

        latch = LatchStore(state_dir_from_args(args), room_name)
        restored = attach_estop_latch(controller, latch, bus=bus, topics=Topics(room_name))
        if restored is not None and restored.engaged:
            print(f"ahg demo: E-STOP LATCHED at start-up ({restored.problem or latch.path})")
        print(f"MQTT: {args.mqtt}, topics under ahg/{room_name}/", flush=True)
    bridge = ControllerBridge(controller, bus, room_name).attach()
    if recorder is not None:
        from controller.runtime.questionnaire_service import QuestionnaireService

        QuestionnaireService(bridge, recorder)
    # The loop stops on its own event, after the console: the console never sees its
    # controller vanish first (it would only retry), and the robot stops last of all.
    loop_stop = asyncio.Event()
    live = asyncio.create_task(run_live(controller, bus, loop_stop), name="controller")
    console = (
        None
        if args.no_console
        else ConsoleProcess(
            local.path, room_name, host=args.host, port=args.port, render_hz=args.render_hz
        )
    )
    print(f"Controller socket: {local.path} (ahg console --local {local.path})", flush=True)
    world = controller.world
    # The participant page shows the simulated participant's view (its own poses steer nothing).
    xr = start_participant(controller, args, questionnaire=recorder)
    foxglove = start_foxglove(controller, args, "demo")
    users = len(controller.user_ids)
    who = "participant" if users == 1 else f"participants ({', '.join(controller.user_ids)})"
    print(
        f"Simulated {who} in room {world.room.name}, city "
        f"{getattr(world.city, 'name', args.city)}, condition {args.condition}, "
        f"seed {args.seed}. Ctrl-C to stop.",
        flush=True,
    )
    if not args.no_autostart:
        controller.submit(
            Command(
                "session",
                {"action": "start", "participant": args.participant, "condition": args.condition},
                who="demo",
            )
        )

    def announce(url: str) -> None:
        if args.port and not url.endswith(f":{args.port}"):
            print(f"ahg demo: port {args.port} is busy; see the URL below", file=sys.stderr)
        print(f"Console: {url}", flush=True)

    try:
        await run_beside(console, live, stop, announce)
    finally:
        if xr is not None:
            xr.stop()
        if foxglove is not None:
            foxglove.stop()
        loop_stop.set()
        await live


def _topic_room(name: str) -> str:
    """A room file's name as a topic level (spaces and slashes become '-')."""
    cleaned = "".join(c if c.isalnum() or c in "_.-" else "-" for c in name)[:64]
    return cleaned or "room"
