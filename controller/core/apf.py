"""Artificial-potential-field redirection: Thomas & Rosenberg (2019) and Messinger et al. (2019).

Both steer the user along a direction computed from the walls (and the other
users) and inject curvature or rotation gain toward it, as OpenRDW's
``ThomasAPF_Redirector`` and ``MessingerAPF_Redirector`` do (written from the
papers and that implementation's description):

**Thomas & Rosenberg**, "A general reactive algorithm for redirected walking
using artificial potential functions" (IEEE VR 2019). The potential is
``sum 1/|x - o|`` over the nearest point ``o`` of every wall segment, of every
obstacle, and every other user; the user is steered along the normalised
negative gradient ``sum (x - o)/|x - o|^3``. Curvature ``moved/curvature_radius``
(no walking threshold) capped at ``curvature_cap_deg_s``; rotation gain
(``1 - min_rotation_gain`` when turning toward the gradient, else
``max_rotation_gain - 1``) capped at ``rotation_cap_deg_s``; the larger wins.
Walking against the gradient (heading · gradient < 0) adds translation gain:
the virtual world is shifted by :data:`THOMAS_TRANSLATION_GAIN` times the
virtual step, so such steps shrink physically by 1/1.14 (OpenRDW applies
``-MIN_TRANS_GAIN`` = 0.14).

**Messinger, Hodgson and Bachmann**, "Effects of tracking area shape and size
on artificial potential field redirected walking" (IEEE VR 2019), after
Bachmann et al. "Multi-user redirected walking and resetting using
artificial potential fields" (TVCG 2019). Every wall is cut into pieces of
at most 1 m; a piece of length ``l`` whose centre ``c`` the user sees from the
walkable side pushes with ``C l (x - c)^ / |x - c|^lambda``; another user at
``u`` pushes with ``k (x - u)^ / |x - u|^gamma``, ``k = clamp01((cos t1 + cos t2)/2)``
from the angles between each user's heading and the line to the other
(so users walking toward each other push hardest, ones walking apart not at
all). The constants are the paper's: C = 0.00897, lambda = 2.656,
gamma = 3.091. Steering rate: walking ``v / curvature_radius``; within
``curvature_radius`` of the nearest wall it is blended toward 15°/s
(proximity-based steering-rate scaling, ``t = 1 - d / R``), capped at
``curvature_cap_deg_s``; rotation gain as Thomas's but never below 1.5°/s
(the base rate, so the world turns slowly even for a user standing still).

Other users' headings: ``others`` are ``(x, y, yaw)`` in P; a missing yaw
(``nan``) counts as facing the user (``k`` from the user's side only).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Final, NamedTuple

from controller.core.mathfns import hypot, isfinite
from controller.core.params import Params
from controller.core.redirection import INJECT_CURVATURE, INJECT_NONE, INJECT_ROTATION
from controller.core.room import Room
from controller.core.stages import RedirectInput, Redirection
from controller.core.walls import Walls, walls_of

__all__ = [
    "MESSINGER_C",
    "MESSINGER_GAMMA",
    "MESSINGER_LAMBDA",
    "THOMAS_TRANSLATION_GAIN",
    "ApfDecision",
    "MessingerAPF",
    "MessingerField",
    "ThomasAPF",
    "apf_direction",
    "messinger_decide",
    "messinger_force",
    "thomas_decide",
    "thomas_gradient",
]

DEG: Final = math.pi / 180.0

THOMAS_TRANSLATION_GAIN: Final = 0.14
"""OpenRDW's ``-MIN_TRANS_GAIN``: the virtual world shifts by 0.14 of the virtual
step while the user walks against the negative gradient (Steinicke et al.
2010's lower detection threshold for translation, 0.86)."""

MESSINGER_C: Final = 0.00897
MESSINGER_LAMBDA: Final = 2.656
MESSINGER_GAMMA: Final = 3.091
"""Messinger et al. 2019's fitted constants (wall force scale and exponents)."""

MESSINGER_SEGMENT_M: Final = 1.0
"""Walls are cut into pieces of at most this length (OpenRDW's ``targetSegLength``)."""

MESSINGER_MAX_RATE_DEG_S: Final = 15.0
"""``M``: the steering rate near walls in proximity-based scaling (deg/s)."""

MESSINGER_BASE_RATE_DEG_S: Final = 1.5
"""The least rotation rate injected, even for a user standing still (deg/s)."""


class ApfDecision(NamedTuple):
    """One tick: injection (rad), kind (``INJECT_*``), translation gain (0 or
    :data:`THOMAS_TRANSLATION_GAIN`) and the unit steering direction in P."""

    delta_rad: float
    kind: int
    translation_gain: float
    direction_xy: tuple[float, float]


def _nearest_on_segment(
    x: float, y: float, ax: float, ay: float, ex: float, ey: float, length: float
) -> tuple[float, float]:
    t = ((x - ax) * ex + (y - ay) * ey) / (length * length)
    t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
    return ax + t * ex, ay + t * ey


def _nearest_on_ring(
    x: float, y: float, ring: Sequence[tuple[float, float]]
) -> tuple[float, float]:
    best = (ring[0][0], ring[0][1])
    best_d2 = math.inf
    for i, (ax, ay) in enumerate(ring):
        bx, by = ring[(i + 1) % len(ring)]
        ex = bx - ax
        ey = by - ay
        px, py = _nearest_on_segment(x, y, ax, ay, ex, ey, hypot(ex, ey))
        d2 = (px - x) ** 2 + (py - y) ** 2
        if d2 < best_d2:
            best, best_d2 = (px, py), d2
    return best


def thomas_gradient(
    walls: Walls, x_m: float, y_m: float, others_xy: Sequence[tuple[float, float]] = ()
) -> tuple[float, float]:
    """Unit negative gradient of Thomas & Rosenberg's potential at (x, y), frame P.

    One point per boundary segment (its nearest point), one per obstacle (its
    nearest point), one per other user, as OpenRDW. ``(0, 0)`` if it vanishes.
    """
    points: list[tuple[float, float]] = []
    boundary = walls.rings[0]
    n_boundary = len(boundary)
    for ax, ay, ex, ey, length, _nx, _ny in walls.segments[:n_boundary]:
        points.append(_nearest_on_segment(x_m, y_m, ax, ay, ex, ey, length))
    for ring in walls.rings[1:]:
        points.append(_nearest_on_ring(x_m, y_m, ring))
    points.extend(others_xy)
    gx = 0.0
    gy = 0.0
    for ox, oy in points:
        dx = x_m - ox
        dy = y_m - oy
        d2 = dx * dx + dy * dy
        if d2 <= 0.0:
            continue
        inv3 = d2**-1.5
        gx += dx * inv3
        gy += dy * inv3
    norm = hypot(gx, gy)
    if norm == 0.0 or not isfinite(norm):
        return (0.0, 0.0)
    return (gx / norm, gy / norm)


class MessingerField(NamedTuple):
    """Wall pieces ``(cx, cy, length, nx, ny)`` (centre, length, unit normal toward the
    walkable side) of a room, cut at :data:`MESSINGER_SEGMENT_M`."""

    pieces: tuple[tuple[float, float, float, float, float], ...]

    @staticmethod
    def of(room: Room | Walls) -> MessingerField:
        walls = room if isinstance(room, Walls) else walls_of(room)
        pieces = []
        for ax, ay, ex, ey, length, nx, ny in walls.segments:
            n = int(length / MESSINGER_SEGMENT_M)
            if n * MESSINGER_SEGMENT_M != length:
                n += 1
            piece = length / n
            ux = ex / length
            uy = ey / length
            for i in range(n):
                c = (i + 0.5) * piece
                pieces.append((ax + ux * c, ay + uy * c, piece, nx, ny))
        return MessingerField(tuple(pieces))


def messinger_force(
    field: MessingerField,
    x_m: float,
    y_m: float,
    yaw_rad: float,
    others: Sequence[tuple[float, float, float]] = (),
) -> tuple[float, float]:
    """Unit total force of Messinger et al. at (x, y), frame P (module docstring)."""
    fx = 0.0
    fy = 0.0
    lam = MESSINGER_LAMBDA
    for cx, cy, length, nx, ny in field.pieces:
        dx = x_m - cx
        dy = y_m - cy
        d2 = dx * dx + dy * dy
        if d2 <= 0.0 or nx * dx + ny * dy <= 0.0:
            continue
        d = math.sqrt(d2)
        scale = MESSINGER_C * length / (d * d**lam)
        fx += dx * scale
        fy += dy * scale
    if others:
        hx = math.cos(yaw_rad)
        hy = math.sin(yaw_rad)
        for ox, oy, oyaw in others:
            dx = x_m - ox
            dy = y_m - oy
            d = hypot(dx, dy)
            if d <= 0.0:
                continue
            cos1 = -(hx * dx + hy * dy) / d  # my heading vs. the line to the other
            cos2 = 1.0 if math.isnan(oyaw) else (math.cos(oyaw) * dx + math.sin(oyaw) * dy) / d
            k = min(max((cos1 + cos2) / 2.0, 0.0), 1.0)
            scale = k / (d * d**MESSINGER_GAMMA)
            fx += dx * scale
            fy += dy * scale
    norm = hypot(fx, fy)
    if norm == 0.0 or not isfinite(norm):
        return (0.0, 0.0)
    return (fx / norm, fy / norm)


def _steer_side(yaw_rad: float, direction_xy: tuple[float, float]) -> float:
    """+1 when the direction is to the left of the heading (or straight ahead), -1 right.

    OpenRDW takes ``Mathf.Sign`` of a signed angle, which is +1 for 0 and means
    "clockwise" there: straight ahead or behind it steers as for a target on the
    right. Here that is -1.
    """
    hx = math.cos(yaw_rad)
    hy = math.sin(yaw_rad)
    cross = hx * direction_xy[1] - hy * direction_xy[0]
    return 1.0 if cross > 0.0 else -1.0


def thomas_decide(
    params: Params,
    direction_xy: tuple[float, float],
    yaw_rad: float,
    moved_m: float,
    turned_rad: float,
    dt_s: float,
) -> ApfDecision:
    """Thomas & Rosenberg's gains toward ``direction_xy`` (module docstring)."""
    if dt_s <= 0.0:
        return ApfDecision(0.0, INJECT_NONE, 0.0, direction_xy)
    steer = _steer_side(yaw_rad, direction_xy)
    curvature = min(moved_m / params.curvature_radius_m, params.curvature_cap_deg_s * DEG * dt_s)
    toward = (turned_rad > 0.0) == (steer > 0.0)
    offset = 1.0 - params.min_rotation_gain if toward else params.max_rotation_gain - 1.0
    rotation = min(abs(turned_rad) * offset, params.rotation_cap_deg_s * DEG * dt_s)
    heading_dot = math.cos(yaw_rad) * direction_xy[0] + math.sin(yaw_rad) * direction_xy[1]
    gain = THOMAS_TRANSLATION_GAIN if heading_dot < 0.0 else 0.0
    if rotation > curvature:
        return ApfDecision(-steer * rotation, INJECT_ROTATION, gain, direction_xy)
    if curvature > 0.0:
        return ApfDecision(-steer * curvature, INJECT_CURVATURE, gain, direction_xy)
    return ApfDecision(0.0, INJECT_NONE, gain, direction_xy)


def messinger_decide(
    params: Params,
    direction_xy: tuple[float, float],
    distance_to_wall_m: float,
    yaw_rad: float,
    moved_m: float,
    turned_rad: float,
    dt_s: float,
) -> ApfDecision:
    """Messinger et al.'s gains toward ``direction_xy`` (module docstring)."""
    if dt_s <= 0.0:
        return ApfDecision(0.0, INJECT_NONE, 0.0, direction_xy)
    steer = _steer_side(yaw_rad, direction_xy)
    radius = params.curvature_radius_m
    rate = moved_m / dt_s / radius
    if distance_to_wall_m < radius:
        t = 1.0 - distance_to_wall_m / radius
        rate = (1.0 - t) * rate + t * MESSINGER_MAX_RATE_DEG_S * DEG
    curvature = min(rate * dt_s, params.curvature_cap_deg_s * DEG * dt_s)
    toward = (turned_rad > 0.0) == (steer > 0.0)
    offset = 1.0 - params.min_rotation_gain if toward else params.max_rotation_gain - 1.0
    rotation = max(
        MESSINGER_BASE_RATE_DEG_S * DEG * dt_s,
        min(abs(turned_rad) * offset, params.rotation_cap_deg_s * DEG * dt_s),
    )
    if rotation > curvature:
        return ApfDecision(-steer * rotation, INJECT_ROTATION, 0.0, direction_xy)
    return ApfDecision(-steer * curvature, INJECT_CURVATURE, 0.0, direction_xy)


class _PerRoom:
    """The last room's precomputed walls and Messinger pieces (stages are shared)."""

    def __init__(self) -> None:
        self._room: Room | None = None
        self.walls = Walls((), (), ())
        self.field = MessingerField(())

    def of(self, room: Room) -> _PerRoom:
        if room is not self._room:
            self.walls = walls_of(room)
            self.field = MessingerField.of(self.walls)
            self._room = room
        return self


_CACHE = _PerRoom()


def apf_direction(
    redirector: str,
    room: Room,
    x_m: float,
    y_m: float,
    yaw_rad: float,
    others_xy: Sequence[tuple[float, float]] = (),
) -> tuple[float, float]:
    """The APF direction at a pose: Messinger's force for ``apf-messinger``, Thomas &
    Rosenberg's negative gradient otherwise (the APF resetter's choice)."""
    cached = _CACHE.of(room)
    if redirector == "apf-messinger":
        others = tuple((ox, oy, math.nan) for ox, oy in others_xy)
        return messinger_force(cached.field, x_m, y_m, yaw_rad, others)
    return thomas_gradient(cached.walls, x_m, y_m, others_xy)


class ThomasAPF:
    """``apf-thomas``: Thomas & Rosenberg 2019 (module docstring); no memory.

    The steering target shown is 1 m along the negative gradient.
    """

    def redirect(self, ctx: RedirectInput, memory: Any) -> Redirection:
        g = thomas_gradient(_CACHE.of(ctx.room).walls, ctx.x_m, ctx.y_m, ctx.others_xy)
        d = thomas_decide(ctx.params, g, ctx.yaw_rad, ctx.moved_m, ctx.turned_rad, ctx.dt_s)
        return Redirection(
            d.delta_rad, d.kind, None, (ctx.x_m + g[0], ctx.y_m + g[1]), d.translation_gain
        )


class MessingerAPF:
    """``apf-messinger``: Messinger et al. 2019 (module docstring); no memory.

    Other users' headings are not in the stage's input (positions only), so
    their push is weighted by this user's heading alone (``k`` with the other's
    ``cos`` taken as 1). The steering target shown is 1 m along the force.
    """

    def redirect(self, ctx: RedirectInput, memory: Any) -> Redirection:
        cached = _CACHE.of(ctx.room)
        others = tuple((ox, oy, math.nan) for ox, oy in ctx.others_xy)
        f = messinger_force(cached.field, ctx.x_m, ctx.y_m, ctx.yaw_rad, others)
        distance = abs(ctx.room.signed_distance(ctx.x_m, ctx.y_m))
        d = messinger_decide(
            ctx.params, f, distance, ctx.yaw_rad, ctx.moved_m, ctx.turned_rad, ctx.dt_s
        )
        return Redirection(d.delta_rad, d.kind, None, (ctx.x_m + f[0], ctx.y_m + f[1]))
