"""Pure geometry for the console's scene: snapshot values in, numpy arrays out.

Nothing here touches viser, so it is unit-tested without a browser. All
positions are in the room's frame ``P`` (metres, z up) unless a name says
``V``; arrays are float32/float64 as noted, segment arrays have viser's
line-segment shape ``(N, 2, 3)``.

The city is drawn *in the room's frame*: one parent frame whose pose is the
pose of frame ``V`` expressed in ``P``, i.e. ``T_PV = T_VP^-1``. A city point
``p_V`` then appears at ``T_VP^-1 p_V``; in particular the user's virtual
pose ``T_VP u_P`` lands on the tracked pose ``u_P``, and the dog ``dog_V``
lands on the robot's RC target ``r* = T_VP^-1 dog_V``. As redirection adds
rotation to ``T_VP`` the city turns (by minus that rotation) about the user.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from controller.core.frames import Pose2, Transform2, wxyz_from_yaw

__all__ = [
    "TENSION_COLORS",
    "TimeSeries",
    "Trail",
    "arc_points",
    "city_frame_pose",
    "offset_ring",
    "polyline_segments",
    "ring_segments",
    "tension_color",
]

FloatArray = npt.NDArray[np.float64]

TENSION_COLORS = ((60, 200, 90), (240, 200, 40), (230, 40, 40))
"""Leash colour ramp: slack (green) -> tug tension (yellow) -> max tension (red)."""


def city_frame_pose(
    T_VP: Transform2,
) -> tuple[tuple[float, float, float, float], tuple[float, float, float]]:
    """Pose ``(wxyz, position)`` of the city's frame ``V`` in the room's frame ``P``.

    That is ``T_PV = T_VP^-1`` (see the module docstring): a child node at
    ``p_V`` is drawn at ``T_VP^-1 p_V``.
    """
    T_PV = T_VP.inverse()
    return wxyz_from_yaw(T_PV.yaw_rad), (T_PV.x_m, T_PV.y_m, 0.0)


def _ccw_area(ring: Sequence[tuple[float, float]]) -> float:
    area = 0.0
    for i, (x0, y0) in enumerate(ring):
        x1, y1 = ring[(i + 1) % len(ring)]
        area += x0 * y1 - x1 * y0
    return 0.5 * area


def offset_ring(
    ring: Sequence[tuple[float, float]], distance_m: float, arc_step_rad: float = math.radians(15.0)
) -> FloatArray:
    """The closed curve at ``distance_m`` from a simple polygon, on its left side.

    For a counter-clockwise ring (a room boundary) positive distances go
    inward; for a clockwise one (an obstacle walked around) outward. Each
    edge is shifted along its normal; where two shifted edges would open a
    gap (a corner bulging toward the offset side) the gap is filled with a
    circular arc about the corner, elsewhere the shifted edges are cut at
    their intersection. That is the exact iso-distance curve as long as no
    edge collapses (``distance_m`` below half the room's narrowest width).
    Returns shape ``(M, 2)``, not repeating the first point.
    """
    points = [(float(x), float(y)) for x, y in ring]
    n = len(points)
    if n < 3:
        raise ValueError(f"a ring needs at least 3 points, got {n}")
    d = float(distance_m)
    normals = []
    for i in range(n):
        (x0, y0), (x1, y1) = points[i], points[(i + 1) % n]
        length = math.hypot(x1 - x0, y1 - y0)
        if length == 0.0:
            raise ValueError(f"ring has a zero-length edge at point {i}")
        normals.append((-(y1 - y0) / length, (x1 - x0) / length))  # left normal
    out: list[tuple[float, float]] = []
    for i in range(n):
        px, py = points[i]
        ax, ay = normals[i - 1]  # incoming edge
        bx, by = normals[i]  # outgoing edge
        turn = ax * by - ay * bx  # > 0: left turn
        cos = max(-1.0, min(1.0, ax * bx + ay * by))
        if abs(turn) < 1e-12 and cos > 0.0:
            out.append((px + d * bx, py + d * by))
            continue
        if (turn > 0.0) == (d > 0.0):
            # The shifted edges cross: cut them at their intersection (miter).
            scale = d / (1.0 + cos)
            out.append((px + scale * (ax + bx), py + scale * (ay + by)))
        else:
            # The shifted edges leave a gap: round it with an arc about the corner.
            a0 = math.atan2(ay, ax)
            sweep = math.atan2(turn, cos)  # signed angle from normal a to normal b
            steps = max(1, math.ceil(abs(sweep) / arc_step_rad))
            for k in range(steps + 1):
                angle = a0 + sweep * k / steps
                out.append((px + d * math.cos(angle), py + d * math.sin(angle)))
    return np.asarray(out, dtype=np.float64)


def ring_segments(ring: npt.ArrayLike, z_m: float) -> npt.NDArray[np.float32]:
    """Closed polyline ``(M, 2)`` -> line segments ``(M, 2, 3)`` at height ``z_m``."""
    xy = np.asarray(ring, dtype=np.float64)
    start = np.column_stack([xy, np.full(len(xy), z_m)])
    return np.stack([start, np.roll(start, -1, axis=0)], axis=1).astype(np.float32)


def polyline_segments(points: npt.ArrayLike) -> npt.NDArray[np.float32]:
    """Open polyline ``(M, 3)`` -> ``(M-1, 2, 3)`` segments; fewer than 2 points give one
    degenerate segment (viser needs at least one)."""
    p = np.asarray(points, dtype=np.float32)
    if len(p) < 2:
        q = p[0] if len(p) else np.zeros(3, np.float32)
        return np.stack([q, q])[None]
    return np.stack([p[:-1], p[1:]], axis=1)


def arc_points(
    pose: Pose2 | tuple[float, float, float],
    curvature_per_m: float,
    length_m: float,
    *,
    n: int = 24,
    z_m: float = 0.0,
) -> npt.NDArray[np.float32]:
    """``n`` points along the arc a differential drive follows at constant curvature.

    Starts at ``pose`` (a ``Pose2``, or a tuple ``(x_m, y_m, yaw_rad)``) and runs
    ``length_m`` (negative: backwards);
    curvature is ``1/r``, positive turning left (``DriveCommand``). Shape ``(n, 3)``.
    """
    x_m, y_m, yaw_rad = (pose.x_m, pose.y_m, pose.yaw_rad) if isinstance(pose, Pose2) else pose
    s = np.linspace(0.0, length_m, n)
    k = curvature_per_m
    if abs(k) < 1e-6:
        xs = x_m + s * math.cos(yaw_rad)
        ys = y_m + s * math.sin(yaw_rad)
    else:
        heading = yaw_rad + k * s
        xs = x_m + (np.sin(heading) - math.sin(yaw_rad)) / k
        ys = y_m - (np.cos(heading) - math.cos(yaw_rad)) / k
    return np.column_stack([xs, ys, np.full(n, z_m)]).astype(np.float32)


def tension_color(tension_n: float, tug_n: float, max_n: float) -> tuple[int, int, int]:
    """Leash colour for a tension: green when slack, yellow at the tug tension, red at
    the maximum (linear in between; :data:`TENSION_COLORS`)."""
    green, yellow, red = TENSION_COLORS
    if not math.isfinite(tension_n) or tension_n <= 0.0:
        return green
    tug = max(1e-6, tug_n)
    if tension_n <= tug:
        a, b, f = green, yellow, tension_n / tug
    else:
        a, b, f = yellow, red, min(1.0, (tension_n - tug) / max(1e-6, max_n - tug))
    return (
        round(a[0] + f * (b[0] - a[0])),
        round(a[1] + f * (b[1] - a[1])),
        round(a[2] + f * (b[2] - a[2])),
    )


class Trail:
    """The last ``capacity`` positions, at least ``min_step_m`` apart, as segments.

    Owned by the console's render thread; not thread-safe.
    """

    def __init__(self, capacity: int, min_step_m: float = 0.05, z_m: float = 0.02) -> None:
        if capacity < 2:
            raise ValueError(f"capacity must be at least 2, got {capacity}")
        self.capacity = capacity
        self.min_step_m = min_step_m
        self.z_m = z_m
        self._xy = np.zeros((capacity, 2))
        self._count = 0
        self._head = 0  # next slot to write
        self.version = 0  # bumps on every change

    def __len__(self) -> int:
        return self._count

    def clear(self) -> None:
        self._count = 0
        self._head = 0
        self.version += 1

    def add(self, x_m: float, y_m: float) -> bool:
        """Append a point unless it is within ``min_step_m`` of the last; True if added."""
        if not (math.isfinite(x_m) and math.isfinite(y_m)):
            return False
        if self._count:
            lx, ly = self._xy[self._head - 1]
            if math.hypot(x_m - lx, y_m - ly) < self.min_step_m:
                return False
        self._xy[self._head] = (x_m, y_m)
        self._head = (self._head + 1) % self.capacity
        self._count = min(self.capacity, self._count + 1)
        self.version += 1
        return True

    def replace(self, x_m: npt.ArrayLike, y_m: npt.ArrayLike) -> None:
        """Make the trail the newest ``capacity`` points of a path (oldest first), thinned
        to one point per ``min_step_m`` of path length; non-finite points are skipped.
        Vectorised (a replay sets a whole path each frame)."""
        xy = np.column_stack([np.asarray(x_m, float), np.asarray(y_m, float)])
        xy = xy[np.isfinite(xy).all(axis=1)]
        if len(xy) > 1 and self.min_step_m > 0:
            length = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
            bins = np.floor(length / self.min_step_m)
            keep = np.concatenate([[True], bins[1:] != bins[:-1]])
            keep[-1] = True
            xy = xy[keep]
        xy = xy[-self.capacity :]
        self._xy[: len(xy)] = xy
        self._count = len(xy)
        self._head = len(xy) % self.capacity
        self.version += 1

    def points(self) -> FloatArray:
        """Oldest first, shape ``(len, 3)``."""
        if self._count < self.capacity:
            xy = self._xy[: self._count]
        else:
            xy = np.roll(self._xy, -self._head, axis=0)
        return np.column_stack([xy, np.full(len(xy), self.z_m)])

    def segments(self) -> npt.NDArray[np.float32]:
        """``(capacity - 1, 2, 3)`` segments: a fixed shape (unused ones collapse on the
        newest point), so the scene node is updated in place, never re-created."""
        pts = self.points()
        if len(pts) == 0:
            pts = np.zeros((1, 3))
        padded = np.concatenate([pts, np.repeat(pts[-1:], self.capacity - len(pts), axis=0)])
        return np.stack([padded[:-1], padded[1:]], axis=1).astype(np.float32)


class TimeSeries:
    """Fixed-length history of several values against time, for the live plots."""

    def __init__(self, names: Sequence[str], capacity: int) -> None:
        self.names = tuple(names)
        self.capacity = capacity
        self._t = np.full(capacity, np.nan)
        self._values = np.full((len(self.names), capacity), np.nan)
        self._count = 0

    def add(self, t_s: float, values: Sequence[float]) -> None:
        self._t = np.roll(self._t, -1)
        self._values = np.roll(self._values, -1, axis=1)
        self._t[-1] = t_s
        self._values[:, -1] = [v if v is not None and math.isfinite(v) else np.nan for v in values]
        self._count = min(self.capacity, self._count + 1)

    def __len__(self) -> int:
        return self._count

    def data(self, name: str, t_now_s: float) -> tuple[FloatArray, FloatArray]:
        """(time relative to ``t_now_s`` (s, <= 0), values) of the filled part."""
        i = self.names.index(name)
        n = self._count
        return self._t[-n:] - t_now_s, self._values[i, -n:].copy()
