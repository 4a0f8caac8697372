"""``ahg robot-emulator``: the robot firmware and car physics behind a pty or a TCP port.

The first line of output is what to open: the pty's device path (or
``--link`` path), or ``socket://127.0.0.1:PORT`` with ``--listen PORT``.
With ``--pose-hz`` it then prints one JSON line per period with the true
pose and the wheel commands. Runs until interrupted (Ctrl-C, SIGTERM).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from typing import Any

from controller.commands.arguments import (
    add_seconds_option,
    nonneg_float,
    port,
    positive_int,
    seed,
)
from controller.core.errors import InputError
from controller.sim.robot_emulator import RobotEmulator


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = sub.add_parser(
        "robot-emulator",
        help="emulate the robot (firmware + physics) on a pty or TCP port",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--listen",
        type=port,
        metavar="PORT",
        default=None,
        help="serve socket://127.0.0.1:PORT instead of a pty (0: any free port)",
    )
    parser.add_argument(
        "--link",
        metavar="PATH",
        default=None,
        help="also create a symlink PATH to the pty (a stable device name)",
    )
    parser.add_argument(
        "--baud", type=positive_int, default=9600, help="line rate to emulate (default 9600)"
    )
    parser.add_argument("--seed", type=seed, default=0, help="seed of the slip noise")
    parser.add_argument(
        "--pose-hz",
        type=nonneg_float,
        default=0.0,
        help="print the robot's pose as JSON lines at this rate (default off)",
    )
    add_seconds_option(parser, until="interrupted")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.baud <= 0:
        raise InputError(f"--baud must be > 0, got {args.baud}")
    if args.listen is not None and not 0 <= args.listen <= 65535:
        raise InputError(f"--listen must be a TCP port 0..65535, got {args.listen}")
    if args.pose_hz < 0:
        raise InputError(f"--pose-hz must be >= 0, got {args.pose_hz}")
    try:
        emulator = RobotEmulator(
            baudrate=args.baud, listen_port=args.listen, link_path=args.link, seed=args.seed
        )
    except OSError as exc:
        raise InputError(f"cannot open the emulator's port: {exc}") from exc
    done = threading.Event()

    def _terminate(signum: int, frame: Any) -> None:
        done.set()

    signal.signal(signal.SIGTERM, _terminate)
    with emulator:
        print(emulator.url, flush=True)
        deadline = None if args.seconds is None else time.monotonic() + args.seconds
        period = 1.0 / args.pose_hz if args.pose_hz > 0 else 0.5
        try:
            while not done.is_set():
                if deadline is not None and time.monotonic() >= deadline:
                    break
                done.wait(period)
                if args.pose_hz > 0:
                    s = emulator.state
                    left, right = emulator.commands
                    print(
                        json.dumps(
                            {
                                "t_s": round(time.monotonic(), 4),
                                "x_m": round(s.x_m, 4),
                                "y_m": round(s.y_m, 4),
                                "yaw_rad": round(s.yaw_rad, 4),
                                "left_cmd": left,
                                "right_cmd": right,
                                "watchdog_tripped": emulator.firmware.watchdog_tripped,
                            }
                        ),
                        flush=True,
                    )
        except KeyboardInterrupt:
            pass
    sys.stdout.flush()
    return 0
