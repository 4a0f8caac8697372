"""``ahg replay FILE``: a recording in the operator console, with a timeline.

Opens one recording (``ahg sim --record``, ``ahg run --record``, ``ahg
study``) in the browser console: the room, the city under the recorded
redirection, the user, dog, robot, leash and trails, and the plots, at the
time chosen with Play / Pause, the speed and the time slider. No controller
runs. Prints the console's URL (``--port 0`` picks a free port); Ctrl-C (or
``--seconds``) stops it.

A shared-room session (``--users N``: one file per user) is replayed whole from
any one of its files: every user on one timeline, each in their own colour,
and a "Follow user" dropdown (``--single``: only the file given).
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading

from controller.commands.arguments import add_render_hz_option, add_seconds_option, port


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = sub.add_parser(
        "replay",
        help="replay a recording in the console (timeline: play, pause, speed, scrub)",
        description=__doc__.split("\n\n", 1)[1] if __doc__ else None,
    )
    parser.add_argument("file", metavar="FILE", help="a session recording (.mcap)")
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
        "--city",
        default=None,
        metavar="NAME|PATH",
        help="the city to draw (default: the one the recording names)",
    )
    parser.add_argument(
        "--single",
        action="store_true",
        help="replay only FILE, not the other users' files of its shared-room session",
    )
    add_render_hz_option(parser)
    add_seconds_option(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from controller.io.listen import check_listen

    check_listen(args.host, args.port)  # before anything starts: a bad --host/--port is one line
    from console.replay import serve_replay

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    with serve_replay(
        args.file,
        args.host,
        args.port,
        city=args.city,
        render_hz=args.render_hz,
        single=args.single,
    ) as console:
        if args.port and console.port != args.port:
            print(f"ahg replay: port {args.port} is busy; using {console.port}", file=sys.stderr)
        s = console.session
        print(f"Console: {console.url}", flush=True)
        who = f"participant {s.get('participant_id')}"
        if len(console.users) > 1:
            who = (
                f"{len(console.users)} users ("
                + ", ".join(
                    f"{uid}: {tl.recording.session.get('participant_id')}"
                    for uid, tl in console.users
                )
                + ")"
            )
        pb = console.playback
        print(
            f"Replay of {args.file}: {who}, condition "
            f"{s.get('condition')}, {pb.end_s - pb.start_s:.1f} s. Ctrl-C to stop.",
            flush=True,
        )
        for note in console.notes:
            print(f"ahg replay: {note}", file=sys.stderr)
        stop.wait(args.seconds)
    print("ahg replay: stopped (console closed)", flush=True)
    return 0
