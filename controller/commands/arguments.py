"""Argument types and the parser class of the ``ahg`` command line.

Every numeric option is checked by the parser, before anything starts, with
a one-line error naming the option, what it must be and what was given::

    ahg demo: error: argument --render-hz: must be in (0, 30], got 0

Use these as ``type=`` of ``add_argument``; they raise
``argparse.ArgumentTypeError``, which argparse turns into that line (exit 2).
:class:`Parser` prints the line without the usage block above it (the usage
is one ``--help`` away).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from typing import TYPE_CHECKING, NoReturn

from controller.io.listen import MAX_PORT

if TYPE_CHECKING:
    from controller.runtime.app import Controller

__all__ = [
    "MAX_PORT",
    "Parser",
    "add_realtime_option",
    "add_render_hz_option",
    "add_seconds_option",
    "apply_realtime_option",
    "finite_float",
    "float_in",
    "nonneg_float",
    "nonneg_int",
    "port",
    "positive_float",
    "positive_int",
    "realtime_priority",
    "render_hz",
    "seed",
]


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line: ``ahg CMD: error: ...``, and
    whose help is plain text: the RST double backquotes of the docstrings that
    commands use as descriptions are dropped.

    Subparsers made from it are of this class too (argparse's default).
    """

    def format_help(self) -> str:
        return super().format_help().replace("``", "")

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _number(text: str, kind: type[int] | type[float]) -> float:
    try:
        value = kind(text)
    except ValueError:
        what = "an integer" if kind is int else "a number"
        raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}") from None
    if isinstance(value, float) and not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return value


def finite_float(text: str) -> float:
    """Any finite number."""
    return float(_number(text, float))


def positive_float(text: str) -> float:
    """A finite number > 0 (durations, rates, timeouts)."""
    value = finite_float(text)
    if value <= 0.0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def nonneg_float(text: str) -> float:
    """A finite number >= 0."""
    value = finite_float(text)
    if value < 0.0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return value


def positive_int(text: str) -> int:
    """An integer > 0 (counts, baud rates)."""
    value = int(_number(text, int))
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be an integer > 0, got {text}")
    return value


def nonneg_int(text: str) -> int:
    """An integer >= 0."""
    value = int(_number(text, int))
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {text}")
    return value


def seed(text: str) -> int:
    """A random seed: an integer >= 0 (what ``numpy.random.default_rng`` accepts)."""
    return nonneg_int(text)


def port(text: str) -> int:
    """A TCP port, 0..65535 (0: the system picks a free one)."""
    value = int(_number(text, int))
    if not 0 <= value <= MAX_PORT:
        raise argparse.ArgumentTypeError(f"must be a port in 0..{MAX_PORT}, got {text}")
    return value


def float_in(low: float, high: float, *, low_open: bool = False) -> Callable[[str], float]:
    """A finite number in ``[low, high]`` (``(low, high]`` with ``low_open``)."""

    def check(text: str) -> float:
        value = finite_float(text)
        too_low = value <= low if low_open else value < low
        if too_low or value > high:
            interval = f"{'(' if low_open else '['}{low:g}, {high:g}]"
            raise argparse.ArgumentTypeError(f"must be in {interval}, got {text}")
        return value

    check.__name__ = f"number in [{low:g}, {high:g}]"
    return check


render_hz = float_in(0.0, 30.0, low_open=True)
"""A console frame rate in Hz: > 0 and at most 30 (``console.app.MAX_RENDER_HZ``)."""


def add_render_hz_option(parser: argparse.ArgumentParser) -> None:
    """``--render-hz``: the console's frame rate (default 20 Hz), checked by :data:`render_hz`."""
    parser.add_argument(
        "--render-hz",
        type=render_hz,
        default=20.0,
        help="console frame rate (default 20, at most 30)",
    )


def add_seconds_option(parser: argparse.ArgumentParser, *, until: str = "Ctrl-C") -> None:
    """``--seconds``: exit after this long (default: run until ``until``)."""
    parser.add_argument(
        "--seconds",
        type=positive_float,
        default=None,
        help=f"exit after this many seconds (default: run until {until})",
    )


def realtime_priority(text: str) -> int:
    """A ``SCHED_FIFO`` priority for the loop's thread: 0 (normal scheduling) to
    :data:`controller.runtime.realtime.MAX_PRIORITY`."""
    from controller.runtime.realtime import MAX_PRIORITY

    value = int(_number(text, int))
    if not 0 <= value <= MAX_PRIORITY:
        raise argparse.ArgumentTypeError(f"must be an integer in 0..{MAX_PRIORITY}, got {text}")
    return value


def add_realtime_option(parser: argparse.ArgumentParser) -> None:
    """``--realtime-priority N``: the loop thread's ``SCHED_FIFO`` priority
    (controller.runtime.realtime; 0 turns it off)."""
    from controller.runtime.realtime import DEFAULT_PRIORITY

    parser.add_argument(
        "--realtime-priority",
        type=realtime_priority,
        default=DEFAULT_PRIORITY,
        metavar="N",
        help=f"run the 90 Hz loop's thread under SCHED_FIFO at priority N (default "
        f"{DEFAULT_PRIORITY}; 0: normal scheduling). Needs root, CAP_SYS_NICE or an rtprio "
        "limit; without them the loop runs normally scheduled and says so",
    )


def apply_realtime_option(controller: Controller, args: argparse.Namespace) -> None:
    """Set a controller's real-time priority (``--realtime-priority``) and GIL switch
    interval (``--switch-interval-ms`` where a command has it, else
    :data:`controller.runtime.realtime.SWITCH_INTERVAL_S`)."""
    from controller.runtime.realtime import SWITCH_INTERVAL_S

    controller.realtime_priority = int(getattr(args, "realtime_priority", 0))
    switch_ms = getattr(args, "switch_interval_ms", None)
    if switch_ms is None:
        controller.switch_interval_s = SWITCH_INTERVAL_S
    else:
        controller.switch_interval_s = switch_ms / 1000.0 if switch_ms > 0.0 else None
