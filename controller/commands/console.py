"""``ahg console``: the operator console in its own process, attached to a running controller.

``ahg console --mqtt URL --room NAME`` attaches to the controller of topic
room NAME through the broker, from any machine that reaches it (an operator
account with the shipped ACL: ``--username operator --password-env VAR``).
``ahg console --local SOCKET`` attaches through a controller's local socket
(``ahg demo`` and ``ahg run`` print its path). Either way the console only
exchanges the messages of ``docs/mqtt.md`` with the controller: a console
that is slow, hung or killed cannot make the control loop late.
``--city PATH`` draws that city when the controller's (named in its status)
is not on this machine.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import subprocess
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

from controller.commands.arguments import (
    add_render_hz_option,
    port,
    positive_float,
)
from controller.commands.mqtt_options import broker_options
from controller.core.errors import InputError

__all__ = ["ConsoleProcess", "register", "run_beside"]

CHILD_NICE = 5
"""Niceness the console takes when a controller starts it: under CPU contention
the scheduler favours the control loop's process."""


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = sub.add_parser(
        "console",
        help="the operator console in its own process, attached to a running controller",
        description=__doc__.split("\n\n", 1)[1] if __doc__ else None,
    )
    where = parser.add_mutually_exclusive_group(required=True)
    where.add_argument("--mqtt", metavar="URL", help="broker URL (mqtt://host:port, mqtts://...)")
    where.add_argument("--local", metavar="SOCKET", help="a controller's local socket path")
    parser.add_argument(
        "--room",
        dest="mqtt_room",
        metavar="NAME",
        default=None,
        help="topic room of the controller (ahg/<NAME>/); needed with --mqtt",
    )
    parser.add_argument("--username", default=None, help="broker user name")
    parser.add_argument(
        "--password-env",
        default=None,
        metavar="VAR",
        help="read the broker password from this environment variable",
    )
    parser.add_argument("--ca-file", default=None, help="CA bundle that signed the broker (TLS)")
    parser.add_argument("--cert-file", default=None, help="client certificate (TLS)")
    parser.add_argument("--key-file", default=None, help="client key (TLS)")
    parser.add_argument("--tls-insecure", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--host", default="127.0.0.1", help="interface to serve on")
    parser.add_argument("--port", type=port, default=8080, help="port (default 8080; 0: free)")
    add_render_hz_option(parser)
    parser.add_argument("--city", default=None, metavar="PATH", help="the city to draw")
    parser.add_argument(
        "--wait-s",
        type=positive_float,
        default=30.0,
        help="how long to wait for the controller (default 30 s)",
    )
    parser.add_argument("--parent-pid", type=int, default=None, help=argparse.SUPPRESS)
    parser.add_argument("--nice", type=int, default=0, help=argparse.SUPPRESS)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from console.process import run_console
    from controller.io.bus import Bus

    bus: Bus
    if args.mqtt is not None:
        if not args.mqtt_room:
            raise InputError("--room NAME is needed with --mqtt (the topic room: ahg/<NAME>/)")
        from controller.io.bridge import make_bus

        bus = make_bus(args.mqtt, **broker_options(args))
        room, line = args.mqtt_room, args.mqtt
    else:
        from controller.io.local_bus import LocalBusClient

        path = Path(args.local)
        room = args.mqtt_room or path.stem
        bus = LocalBusClient(path)
        line = f"local socket {path}"
    return run_console(
        bus,
        room,
        host=args.host,
        port=args.port,
        render_hz=args.render_hz,
        city=args.city,
        broker_line=line,
        parent_pid=args.parent_pid,
        attach_timeout_s=args.wait_s,
        announce=lambda url: _serving(url, args.nice),
    )


def _serving(url: str, nice: int) -> None:
    """Print the URL; then lower this process's priority (after start-up, which would
    otherwise crawl on a busy machine)."""
    print(f"Console: {url}", flush=True)
    if nice:
        os.nice(nice)


class ConsoleProcess:
    """A console child process on a controller's local socket (``ahg demo``, ``ahg run``).

    :meth:`start` launches ``ahg console --local SOCKET`` (niced by
    :data:`CHILD_NICE` once it serves), waits for its ``Console: <url>`` line and then relays
    the rest of its stdout; :meth:`stop` ends it (SIGTERM, then SIGKILL after
    5 s). The child also exits by itself when this process is gone.
    """

    def __init__(
        self,
        socket_path: str | os.PathLike[str],
        room: str,
        *,
        host: str = "127.0.0.1",
        port: int = 8080,
        render_hz: float = 20.0,
        out: IO[str] | None = None,
    ) -> None:
        self.command = [
            sys.executable,
            "-m",
            "controller",
            "console",
            "--local",
            str(socket_path),
            "--room",
            room,
            "--host",
            host,
            "--port",
            str(port),
            "--render-hz",
            f"{render_hz:g}",
            "--parent-pid",
            str(os.getpid()),
            "--nice",
            str(CHILD_NICE),
        ]
        self.out = out if out is not None else sys.stdout
        self.proc: subprocess.Popen[str] | None = None
        self.url: str | None = None
        self._found = threading.Event()

    @property
    def pid(self) -> int | None:
        return None if self.proc is None else self.proc.pid

    def launch(self) -> ConsoleProcess:
        """Start the child (it prints its URL when it is serving: :meth:`wait_url`)."""
        self.proc = subprocess.Popen(
            self.command, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, text=True
        )
        stdout = self.proc.stdout
        assert stdout is not None

        def relay() -> None:
            for line in stdout:
                if self.url is None and line.startswith("Console: "):
                    self.url = line.split("Console: ", 1)[1].strip()
                    self._found.set()
                    continue
                self.out.write(line)
                self.out.flush()
            self._found.set()

        threading.Thread(target=relay, name="ahg-console-relay", daemon=True).start()
        return self

    def wait_url(self, timeout_s: float = 120.0) -> str | None:
        """The console's URL once it serves; ``None`` if it exited or ``timeout_s`` passed."""
        self._found.wait(timeout_s)
        return self.url

    def start(self, timeout_s: float = 120.0) -> ConsoleProcess:
        """:meth:`launch` and wait for the URL; raises if the console did not start."""
        self.launch()
        if self.wait_url(timeout_s) is None:
            assert self.proc is not None
            code = self.proc.poll()
            self.stop()
            raise InputError(
                "the console process did not start"
                + (f" (exit status {code})" if code is not None else f" within {timeout_s:g} s")
            )
        return self

    def stop(self, timeout_s: float = 5.0) -> None:
        proc = self.proc
        if proc is None or proc.poll() is not None:
            return
        proc.terminate()
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout_s)


async def run_beside(
    console: ConsoleProcess | None,
    live: asyncio.Task[Any],
    stop: asyncio.Event,
    announce: Callable[[str], None],
    *,
    timeout_s: float = 120.0,
) -> None:
    """Start ``console`` next to the running controller ``live`` and return when ``stop``
    is set or ``live`` ends; the console is stopped on the way out (before the loop).

    ``announce(url)`` is called once the console serves. A console that does not
    start is reported on stderr and the controller carries on without it: the
    loop never waits for the console.
    """
    waiters: set[asyncio.Future[Any]] = {live, asyncio.ensure_future(stop.wait())}
    url_task: asyncio.Future[str | None] | None = None
    if console is not None:
        console.launch()
        url_task = asyncio.ensure_future(asyncio.to_thread(console.wait_url, timeout_s))
        waiters.add(url_task)
    try:
        while True:
            done, _ = await asyncio.wait(waiters, return_when=asyncio.FIRST_COMPLETED)
            if url_task is not None and url_task in done:
                waiters.discard(url_task)
                url = url_task.result()
                url_task = None
                if url is not None:
                    announce(url)
                else:
                    print(
                        "ahg: the console process did not start; the controller runs on "
                        "(attach one with ahg console)",
                        file=sys.stderr,
                        flush=True,
                    )
            if any(w in done for w in waiters):  # stop, or the loop ended
                return
    finally:
        for w in waiters:
            if w is not live:
                w.cancel()
        if console is not None:
            await asyncio.to_thread(console.stop)
