"""A room's walls as segments, and OpenRDW's reset trigger against every one of them.

OpenRDW (Li et al., ISMAR 2021; ``Resetter.IfCollisionHappens``) starts a
reset when the user, within the reset buffer of *any* wall segment or
vertex, is heading into it:

- a wall segment counts when the user's perpendicular distance to its line
  is at most the buffer, the foot of the perpendicular lies on the segment,
  and the heading has a component into the wall (not parallel to it);
- a vertex counts when it is within the buffer and less than 89° off the
  heading (OpenRDW's 1° tolerance below 90°, "to prevent jamming");
- another user counts like a vertex.

The project's original trigger (``resets.wants_reset``) looks only at the
nearest wall point; in a corner the user can be inside the buffer of the
wall they are walking into while another wall is nearer, and walk on. Both
are offered (``Params.reset_check``); docs/openrdw.md compares them.

Segments are oriented with the walkable side on the left (boundary
counter-clockwise, obstacles clockwise), so ``cross(edge, p - a) > 0``
for a walkable point ``p`` near the edge.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Final, NamedTuple

from controller.core.mathfns import hypot
from controller.core.room import Room

__all__ = [
    "VERTEX_TOLERANCE_DEG",
    "Walls",
    "boundary_reset_wanted",
    "cached_walls",
    "collision_ahead",
    "walls_of",
]

VERTEX_TOLERANCE_DEG: Final = 1.0
"""OpenRDW's ``toleranceAngleError``: a vertex ahead counts below 90° - 1°."""

_PARALLEL = 1e-3
"""OpenRDW's threshold on ``|cross(edge, heading)|`` below which a heading is
taken as parallel to the wall (edge in metres, heading a unit vector)."""


class Walls(NamedTuple):
    """Segments ``(ax, ay, ex, ey, length_m, nx, ny)`` (inward unit normal n) and
    vertices ``(x, y)`` of a room, in frame P; ``rings`` the polygons they came from
    (boundary first, walkable side on the left)."""

    segments: tuple[tuple[float, float, float, float, float, float, float], ...]
    vertices: tuple[tuple[float, float], ...]
    rings: tuple[tuple[tuple[float, float], ...], ...]


def walls_of(room: Room) -> Walls:
    """The room's wall segments and vertices (boundary and every obstacle)."""
    rings = [tuple(room.boundary)] + [tuple(reversed(o.polygon)) for o in room.obstacles]
    segments = []
    vertices = []
    for ring in rings:
        for i, (ax, ay) in enumerate(ring):
            bx, by = ring[(i + 1) % len(ring)]
            ex = bx - ax
            ey = by - ay
            length = hypot(ex, ey)
            segments.append((ax, ay, ex, ey, length, -ey / length, ex / length))
            vertices.append((ax, ay))
    return Walls(tuple(segments), tuple(vertices), tuple(rings))


def collision_ahead(
    walls: Walls,
    x_m: float,
    y_m: float,
    yaw_rad: float,
    buffer_m: float,
    others_xy: Sequence[tuple[float, float]] = (),
) -> bool:
    """OpenRDW's reset trigger: within ``buffer_m`` of a wall, vertex or other user
    and heading into it (module docstring)."""
    hx = math.cos(yaw_rad)
    hy = math.sin(yaw_rad)
    cos_limit = math.cos(math.radians(90.0 - VERTEX_TOLERANCE_DEG))
    b2 = buffer_m * buffer_m
    for vx, vy in walls.vertices:
        dx = vx - x_m
        dy = vy - y_m
        d2 = dx * dx + dy * dy
        if d2 <= b2 and (d2 == 0.0 or (hx * dx + hy * dy) > cos_limit * math.sqrt(d2)):
            return True
    for ax, ay, ex, ey, length, _nx, _ny in walls.segments:
        px = x_m - ax
        py = y_m - ay
        side = ex * py - ey * px  # > 0: walkable side
        if abs(side) > buffer_m * length:
            continue
        along = ex * px + ey * py
        if along < 0.0 or along > length * length:
            continue
        into = ex * hy - ey * hx
        if abs(into) > _PARALLEL and (into >= 0.0) != (side >= 0.0):
            return True
    for ox, oy in others_xy:
        dx = ox - x_m
        dy = oy - y_m
        d2 = dx * dx + dy * dy
        if d2 <= b2 and (d2 == 0.0 or (hx * dx + hy * dy) > cos_limit * math.sqrt(d2)):
            return True
    return False


_last: list[tuple[Room, Walls]] = []


def cached_walls(room: Room) -> Walls:
    """:func:`walls_of` for the last room asked about, kept (rooms are immutable)."""
    if not _last or _last[0][0] is not room:
        _last[:] = [(room, walls_of(room))]
    return _last[0][1]


def boundary_reset_wanted(
    check: str,
    room: Room,
    buffer_m: float,
    signed_m: float,
    x_m: float,
    y_m: float,
    yaw_rad: float,
    wall_x_m: float,
    wall_y_m: float,
) -> bool:
    """The step's boundary reset trigger (``Params.reset_check``).

    ``nearest-wall``: :func:`controller.core.resets.wants_reset` against the
    nearest wall point ``(wall_x_m, wall_y_m)``; ``every-wall``:
    :func:`collision_ahead` against every wall, or, outside the room, heading
    further out. ``signed_m`` is the room's signed distance at the user.
    """
    from controller.core.resets import wants_reset

    if check == "every-wall":
        if collision_ahead(cached_walls(room), x_m, y_m, yaw_rad, buffer_m):
            return True
        return signed_m < 0.0 and wants_reset(
            signed_m, x_m, y_m, yaw_rad, wall_x_m, wall_y_m, buffer_m
        )
    return wants_reset(signed_m, x_m, y_m, yaw_rad, wall_x_m, wall_y_m, buffer_m)
