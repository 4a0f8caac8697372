"""Steer-to redirectors with OpenRDW's semantics: steer-to-orbit and ``s2c-openrdw``.

Both follow OpenRDW's ``SteerToRedirector`` (Razzaque 2005; Hodgson and
Bachmann 2013 for steer-to-orbit), written from its description:

- curvature ``moved / curvature_radius`` while walking faster than
  ``movement_threshold_mps``, capped at ``curvature_cap_deg_s``; rotation gain
  on head turns of at least ``rotation_threshold_deg_s`` (``1 - min_rotation_gain``
  when the user turns toward the target, ``max_rotation_gain - 1`` away), capped
  at ``rotation_cap_deg_s``; the larger of the two, steering the user toward
  the target;
- sinusoidal damping within ``damping_bearing_deg`` of the target and linear
  damping within ``damping_distance_m`` of it;
- smoothing of the injection with OpenRDW's factor 0.125 per frame at its
  default 60 frames per second, written as the time constant
  :data:`OPENRDW_SMOOTHING_TIME_S` so that it is the same in time at any
  tick rate (and exactly OpenRDW's at 60 Hz);
- when the proposed rotation is zero (the user stands still) nothing is
  injected and the smoothing memory is *kept* (OpenRDW returns early),
  unlike the project's ``s2c``, which clears it.

Steer-to-orbit (``s2o``): the target is one of two points on a circle about
the room centre: the tangent points of that circle seen from the user when
outside it, the points 60° either side of the centre-to-user direction when
inside, whichever is closer to the user's heading. The orbit radius is 5 m,
or a fifth of the smaller side of the room's bounding box when that box is at
most 10 m in either direction (OpenRDW's rule: 0.8 m in a 4 m room, 2 m in a
10 m room).

``s2c-openrdw``: steer-to-center whose temporary target (when the centre is
``bearing_threshold_deg`` or more behind) is placed once, ``temp_target_distance_m``
away at 90° to the side of the centre, and stays fixed in the room until the
bearing drops below the threshold, as in OpenRDW's ``S2CRedirector`` (the
project's ``s2c`` moves it with the user every tick).

Sign convention as ``controller.core.redirection``: injecting ``delta``
turns the user physically by ``-delta``; to steer toward side ``s`` (+1 left)
the injection is ``-s * magnitude``.
"""

from __future__ import annotations

import math
from typing import Any, Final, NamedTuple

from controller.core.mathfns import atan2, hypot
from controller.core.params import Params
from controller.core.redirection import INJECT_CURVATURE, INJECT_NONE, INJECT_ROTATION
from controller.core.room import Room
from controller.core.stages import RedirectInput, Redirection

__all__ = [
    "OPENRDW_SMOOTHING_TIME_S",
    "SteerMemory",
    "SteerResult",
    "SteerToCenterOpenRDW",
    "SteerToOrbit",
    "orbit_radius_m",
    "orbit_target",
    "s2c_openrdw_target",
    "steer_toward",
]

DEG: Final = math.pi / 180.0

OPENRDW_SMOOTHING_TIME_S: Final = -1.0 / (60.0 * math.log(1.0 - 0.125))
"""0.1248 s: OpenRDW's ``SMOOTHING_FACTOR`` 0.125 per frame at its ``targetFPS`` 60."""

S2O_GENERATION_ANGLE_DEG: Final = 60.0
"""OpenRDW's ``S2O_TARGET_GENERATION_ANGLE_IN_DEGREES``: target bearing inside the orbit."""


class SteerMemory(NamedTuple):
    """What a steer-to redirector keeps between ticks: the smoothed injection rate
    (rad/s) and, for ``s2c-openrdw``, its fixed temporary target in P (or None)."""

    rate_rad_s: float = 0.0
    temp_target_xy: tuple[float, float] | None = None


class SteerResult(NamedTuple):
    """One tick: injection (rad), its kind (``INJECT_*``), the new smoothed rate."""

    delta_rad: float
    kind: int
    rate_rad_s: float


def steer_toward(
    params: Params,
    target_x_m: float,
    target_y_m: float,
    x_m: float,
    y_m: float,
    yaw_rad: float,
    moved_m: float,
    turned_rad: float,
    dt_s: float,
    rate_rad_s: float,
    smoothing_time_s: float = OPENRDW_SMOOTHING_TIME_S,
) -> SteerResult:
    """OpenRDW's steer-to step toward a target in P (module docstring).

    With nothing proposed (standing still) the result injects nothing and
    returns ``rate_rad_s`` unchanged: the memory is kept.
    """
    if dt_s <= 0.0:
        return SteerResult(0.0, INJECT_NONE, rate_rad_s)
    hx = math.cos(yaw_rad)
    hy = math.sin(yaw_rad)
    dx = target_x_m - x_m
    dy = target_y_m - y_m
    cross = hx * dy - hy * dx
    dot = hx * dx + hy * dy
    curvature = 0.0
    if moved_m / dt_s > params.movement_threshold_mps:
        curvature = min(
            moved_m / params.curvature_radius_m, params.curvature_cap_deg_s * DEG * dt_s
        )
    steer = 1.0 if cross >= 0.0 else -1.0  # +1: the target is to the left
    rotation = 0.0
    if abs(turned_rad) / dt_s >= params.rotation_threshold_deg_s * DEG:
        toward = (turned_rad > 0.0) == (steer > 0.0)
        offset = 1.0 - params.min_rotation_gain if toward else params.max_rotation_gain - 1.0
        rotation = min(abs(turned_rad) * offset, params.rotation_cap_deg_s * DEG * dt_s)
    magnitude = max(curvature, rotation)
    if magnitude < 1e-12:
        return SteerResult(0.0, INJECT_NONE, rate_rad_s)
    kind = INJECT_CURVATURE if curvature > rotation else INJECT_ROTATION
    bearing = atan2(abs(cross), dot)
    damping_bearing = params.damping_bearing_deg * DEG
    if bearing <= damping_bearing:
        magnitude *= math.sin(0.5 * math.pi * bearing / damping_bearing)
    distance = hypot(dx, dy)
    if distance <= params.damping_distance_m:
        magnitude *= distance / params.damping_distance_m
    proposed = -steer * magnitude / dt_s
    alpha = 1.0 if smoothing_time_s <= 0.0 else 1.0 - math.exp(-dt_s / smoothing_time_s)
    rate = rate_rad_s + alpha * (proposed - rate_rad_s)
    return SteerResult(rate * dt_s, kind, rate)


def orbit_radius_m(room: Room) -> float:
    """OpenRDW's steer-to-orbit radius for a room (module docstring)."""
    x0, y0, x1, y1 = room.bounds
    w = x1 - x0
    h = y1 - y0
    if w <= 10.0 or h <= 10.0:
        return min(w, h) / 5.0
    return 5.0


def orbit_target(
    center_xy: tuple[float, float], radius_m: float, x_m: float, y_m: float, yaw_rad: float
) -> tuple[float, float]:
    """The steer-to-orbit target for a user at (x, y) heading ``yaw_rad``."""
    cx, cy = center_xy
    ux = x_m - cx
    uy = y_m - cy
    d = hypot(ux, uy)
    if d == 0.0:
        return (cx, cy)
    ux /= d
    uy /= d
    alpha = S2O_GENERATION_ANGLE_DEG * DEG if d < radius_m else math.acos(radius_m / d)
    hx = math.cos(yaw_rad)
    hy = math.sin(yaw_rad)
    best: tuple[float, float] = (cx, cy)
    best_angle = math.inf
    for a in (alpha, -alpha):
        c = math.cos(a)
        s = math.sin(a)
        tx = cx + radius_m * (c * ux - s * uy)
        ty = cy + radius_m * (s * ux + c * uy)
        vx = tx - x_m
        vy = ty - y_m
        angle = atan2(abs(hx * vy - hy * vx), hx * vx + hy * vy)
        if angle < best_angle - 1e-12:
            best = (tx, ty)
            best_angle = angle
    return best


def s2c_openrdw_target(
    params: Params,
    center_xy: tuple[float, float],
    x_m: float,
    y_m: float,
    yaw_rad: float,
    temp_target_xy: tuple[float, float] | None,
) -> tuple[tuple[float, float], tuple[float, float] | None]:
    """(target, temporary target to remember) for OpenRDW's S2C (module docstring)."""
    hx = math.cos(yaw_rad)
    hy = math.sin(yaw_rad)
    dx = center_xy[0] - x_m
    dy = center_xy[1] - y_m
    cross = hx * dy - hy * dx
    bearing = atan2(abs(cross), hx * dx + hy * dy)
    if bearing < params.bearing_threshold_deg * DEG:
        return center_xy, None
    if temp_target_xy is None:
        side = 1.0 if cross > 0.0 else -1.0  # exactly behind: to the right, as OpenRDW
        dist = params.temp_target_distance_m
        temp_target_xy = (x_m - side * hy * dist, y_m + side * hx * dist)
    return temp_target_xy, temp_target_xy


class SteerToOrbit:
    """``s2o``: steer-to-orbit with OpenRDW's semantics (module docstring).

    ``memory``: the smoothed injection rate (rad/s).
    """

    def __init__(self) -> None:
        self._radius: tuple[Room, float] | None = None

    def redirect(self, ctx: RedirectInput, memory: Any) -> Redirection:
        room = ctx.room
        if self._radius is None or self._radius[0] is not room:
            self._radius = (room, orbit_radius_m(room))
        tx, ty = orbit_target(room.center_xy, self._radius[1], ctx.x_m, ctx.y_m, ctx.yaw_rad)
        rate = memory if isinstance(memory, float) else 0.0
        r = steer_toward(
            ctx.params,
            tx,
            ty,
            ctx.x_m,
            ctx.y_m,
            ctx.yaw_rad,
            ctx.moved_m,
            ctx.turned_rad,
            ctx.dt_s,
            rate,
        )
        return Redirection(r.delta_rad, r.kind, r.rate_rad_s, (tx, ty))


class SteerToCenterOpenRDW:
    """``s2c-openrdw``: OpenRDW's S2C (module docstring). ``memory``: :class:`SteerMemory`."""

    def redirect(self, ctx: RedirectInput, memory: Any) -> Redirection:
        m = memory if isinstance(memory, SteerMemory) else SteerMemory()
        (tx, ty), temp = s2c_openrdw_target(
            ctx.params, ctx.room.center_xy, ctx.x_m, ctx.y_m, ctx.yaw_rad, m.temp_target_xy
        )
        r = steer_toward(
            ctx.params,
            tx,
            ty,
            ctx.x_m,
            ctx.y_m,
            ctx.yaw_rad,
            ctx.moved_m,
            ctx.turned_rad,
            ctx.dt_s,
            m.rate_rad_s,
        )
        return Redirection(r.delta_rad, r.kind, SteerMemory(r.rate_rad_s, temp), (tx, ty))
