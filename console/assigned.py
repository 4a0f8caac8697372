"""Assign a viser handle's property only when the value differs from the last one assigned.

viser checks whether a new value equals the current one only after casting it
through the props' type hints, and compares poses with ``numpy.allclose`` (with
numpy's error-state context): an unchanged position cost 0.21 ms per assignment
and a changed one 0.35 ms on the 2-core machine (viser 1.x, numpy 2.x; measured
with ``timeit``-style loops, 2026-12-21), against 0.3 µs for this module's
dictionary lookup. The console draws about 30 such assignments per frame at
20 Hz for each renderer, most of them unchanged (visibility, colours, the
zones, a robot standing still), so skipping them is most of the console's
rendering cost (issue 14: console CPU).

A changed pose is then written the way viser's own setter writes it after its
check (the node's stored array in place, and one ``SetPositionMessage`` or
``SetOrientationMessage`` queued on the node's scene), skipping only the cast and
the ``allclose``: 12 µs of CPU instead of 47 µs per changed pose on viser 1.1.1.
That reaches into viser's internals, so :func:`_pose_writer` checks they are
there and falls back to the public setter when they are not;
tests/console/test_assigned.py checks both paths queue the same messages.

Poses are rounded first (:func:`xyz_mm`, :func:`wxyz_mrad`): a body standing
still under tracking noise then draws the same value, and nobody sees a
millimetre or a milliradian on the experimenter's overview.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from controller.core.frames import wxyz_from_yaw

__all__ = ["Assigned", "wxyz_mrad", "xyz_mm"]


def xyz_mm(x_m: float, y_m: float, z_m: float) -> tuple[float, float, float]:
    """A position rounded to the millimetre (metres in, metres out)."""
    return (round(x_m, 3), round(y_m, 3), round(z_m, 3))


def wxyz_mrad(yaw_rad: float) -> tuple[float, float, float, float]:
    """The unit quaternion (w, x, y, z) of a yaw rounded to the milliradian."""
    return wxyz_from_yaw(round(yaw_rad, 3))


PoseWriter = Callable[[Any, tuple[float, ...]], None]


def _pose_writer(handle: Any, name: str) -> PoseWriter | None:
    """A direct writer of ``handle``'s ``position`` or ``wxyz``, or None to use the setter."""
    try:
        from viser import _messages

        impl = handle._impl
        current = getattr(impl, name)
        impl.removed  # noqa: B018 - the setter's guard must exist here too
        queue = impl.api._queue_scene_message
        message = {
            "position": _messages.SetPositionMessage,
            "wxyz": _messages.SetOrientationMessage,
        }[name]
    except (AttributeError, ImportError, KeyError):
        return None
    length = 3 if name == "position" else 4
    if not isinstance(current, np.ndarray) or current.shape != (length,):
        return None

    def write(node: Any, value: tuple[float, ...]) -> None:
        if len(value) != length:
            raise ValueError(f"{name} needs {length} values, got {len(value)}")
        if impl.removed:  # as viser's setter: no update may bring a removed node back
            raise RuntimeError(f"cannot assign {name} on a removed node {impl.name!r}")
        cast = tuple(float(v) for v in value)
        current[:] = cast
        queue(message(impl.name, cast))

    return write


def _equal(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (
            isinstance(a, np.ndarray)
            and isinstance(b, np.ndarray)
            and a.shape == b.shape
            and a.dtype == b.dtype
            and a.tobytes() == b.tobytes()
        )
    return bool(a == b)


class Assigned:
    """The last value this renderer assigned to each (handle, property).

    Every assignment to a handle it draws must go through :meth:`put`, or the
    record goes stale and a later :meth:`put` of the recorded value is skipped
    wrongly. The record keeps the handle itself beside the value, so a handle
    created after another was freed (the same ``id``) is never mistaken for it.
    """

    def __init__(self, *, direct_poses: bool = True) -> None:
        self._last: dict[tuple[int, str], tuple[Any, Any]] = {}
        self._writers: dict[tuple[int, str], tuple[Any, PoseWriter | None]] = {}
        self.direct_poses = direct_poses
        """Write changed poses directly (see the module docstring); False: viser's setter."""
        self.assigned = 0
        """Assignments passed to viser."""
        self.skipped = 0
        """Assignments skipped as unchanged."""

    def put(self, handle: Any, name: str, value: Any) -> None:
        """``handle.<name> = value`` unless ``value`` equals the last value put there."""
        key = (id(handle), name)
        last = self._last.get(key)
        if last is not None and last[0] is handle and _equal(last[1], value):
            self.skipped += 1
            return
        writer = self._writer(handle, name) if name in ("position", "wxyz") else None
        if writer is not None:
            writer(handle, value)
        else:
            setattr(handle, name, value)
        self._last[key] = (handle, value)
        self.assigned += 1

    def _writer(self, handle: Any, name: str) -> PoseWriter | None:
        if not self.direct_poses:
            return None
        key = (id(handle), name)
        known = self._writers.get(key)
        if known is None or known[0] is not handle:
            known = (handle, _pose_writer(handle, name))
            self._writers[key] = known
        return known[1]

    def forget(self, handle: Any) -> None:
        """Drop what was recorded for ``handle`` (it was removed, or is set elsewhere)."""
        for record in (self._last, self._writers):
            for key in [k for k, (h, _) in record.items() if h is handle]:
                del record[key]
