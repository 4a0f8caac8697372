"""Keeping robots out of walkers' way: the last part of proxy placement.

A walker at 1.0-1.4 m/s overtakes a robot capped at 0.5 m/s (the ELEGOO car):
a robot whose goal is just ahead of its user (the dog "slightly ahead", the
paper's section IV-C-1) is walked into, about every 10 s in lab-6x6 before
this stage existed. The robot cannot outrun a walker, so it steps aside.

Each walker, the robot's own user included, sweeps a *corridor* over the next
``robot_walker_horizon_s``: the strip along its walking velocity (frame P),
from its body to where it will be after the horizon, as wide as a user's
body, the robot's body and ``robot_walker_gap_m`` between them. A goal inside
a corridor is moved sideways to the corridor's edge, keeping how far ahead it
is, on the side the robot is already on, or on the other side when the room
leaves no space on its own. A goal on the far side of a corridor, whose
straight way would cross in front of the walker, waits on the robot's edge at
the same distance ahead: the robot goes round behind the walker, or crosses
once they have passed. A walker standing sweeps along where they will set
off (their heading: :func:`corridor_velocity`); one with no known heading has
only a body, and a goal in it is pushed radially out of the disc.

A walker in a reset sweeps along the reset's target heading from the reset's
first tick (``controller.core.step``), not only once they have slowed below
the walking threshold. In session 3 that happened about 0.7 s into the reset:
a robot beside its user, out of the old corridor, was then inside the new
one, the user turned toward it and walked into it as the reset ended (every
single-user contact traced in lab-6x6, seeds 1..10: 7 of 7). The user stops
within about half a metre after the reset starts, inside their own body's
reach of the robot's goal, so the old corridor is not needed any more.

Why the default horizon is 1.5 s: the ELEGOO turns a quarter turn in place in
about 0.3 s (0.5 m/s wheels, 0.19 m track) and then moves the 0.4 m from the
middle of a corridor to its edge in 0.8 s; 1.5 s leaves a margin for the
pose-to-wheel delay and the acceleration limit. A robot with faster wheels
can use a shorter one (``robot_walker_horizon_s`` 0 keeps only the disc).

Everything here is pure, in frame P.
"""

from __future__ import annotations

import math
from typing import Final

from controller.core.mathfns import hypot
from controller.core.room import Room
from controller.core.values import Value

__all__ = [
    "WALK_SPEED_MPS",
    "Corridor",
    "GoalLimits",
    "Walker",
    "clear_of_walkers",
    "corridor_velocity",
    "crosses_walker",
    "in_corridor",
]

WALK_SPEED_MPS: Final = 1.25
"""The speed a corridor is swept at, at least: the participant model's mean walking
speed in an HMD (1.39 m/s x 0.9, docs/participant-model.md). A walker who is slower
now (starting off after a reset) reaches it within about a second."""


class Walker(Value):
    """A user as this stage sees them: tracked position (m) and the velocity their
    corridor is swept at (m/s, :func:`corridor_velocity`), frame P.

    A native value class, not a ``NamedTuple``: built every tick for every user,
    and a compiled ``NamedTuple`` is still built by Python code (its generated
    ``__new__``), about ten times the cost of a compiled class
    (docs/architecture.md, "Compiled core"). Immutable: ``Final`` attributes
    (mypy rejects an assignment; compiled, so does the class). ``repr``, ``==``
    and ``hash`` from its ``_fields`` (:class:`controller.core.values.Value`)."""

    _fields = ("x_m", "y_m", "vx_mps", "vy_mps")
    __slots__ = _fields
    x_m: Final[float]
    y_m: Final[float]
    vx_mps: Final[float]
    vy_mps: Final[float]

    def __init__(self, x_m: float, y_m: float, vx_mps: float, vy_mps: float) -> None:
        self.x_m = x_m
        self.y_m = y_m
        self.vx_mps = vx_mps
        self.vy_mps = vy_mps


class Corridor(Value):
    """The corridors' shape: half width (m: a user's body radius, the robot's and the
    gap), the time they look ahead (s) and the speed below which a walker has no
    corridor, only a body (m/s). A native value class like :class:`Walker`."""

    _fields = ("half_width_m", "horizon_s", "min_speed_mps")
    __slots__ = _fields
    half_width_m: Final[float]
    horizon_s: Final[float]
    min_speed_mps: Final[float]

    def __init__(self, half_width_m: float, horizon_s: float, min_speed_mps: float) -> None:
        self.half_width_m = half_width_m
        self.horizon_s = horizon_s
        self.min_speed_mps = min_speed_mps


class GoalLimits(Value):
    """Where a moved goal may go: inside ``room`` by ``margin_m`` and, for a leashed
    robot, within ``reach_m`` of the hand at ``hand_xy`` (``None``: no leash). A
    native value class like :class:`Walker`."""

    _fields = ("room", "margin_m", "hand_xy", "reach_m")
    __slots__ = _fields
    room: Final[Room]
    margin_m: Final[float]
    hand_xy: Final[tuple[float, float] | None]
    reach_m: Final[float]

    def __init__(
        self,
        room: Room,
        margin_m: float,
        hand_xy: tuple[float, float] | None = None,
        reach_m: float = math.inf,
    ) -> None:
        self.room = room
        self.margin_m = margin_m
        self.hand_xy = hand_xy
        self.reach_m = reach_m


SIDE_LOOKAHEAD_S: Final = 0.5
"""The side a robot steps to is the one it will be on this long from now at its current
velocity: the side it is on, or the one it is already heading to (no flip-flop while it
crosses the middle)."""

ROUND_BODY_FACTOR: Final = 1.3
"""A robot going round a standing walker aims this many half widths from their centre."""


def corridor_velocity(
    vx_mps: float, vy_mps: float, heading_rad: float | None, min_speed_mps: float
) -> tuple[float, float]:
    """The velocity (m/s, frame P) a walker's corridor is swept at.

    A walker moving at least ``min_speed_mps`` sweeps along their velocity at
    their speed or :data:`WALK_SPEED_MPS`, whichever is larger. One standing
    or turning in place sweeps along ``heading_rad`` (where they will set off:
    their heading, or a reset's target heading) at :data:`WALK_SPEED_MPS`, so a
    robot waits beside the way a user is about to walk, not in it. Without a
    heading (another user standing) no corridor: ``(0, 0)``, the body only.
    """
    speed = hypot(vx_mps, vy_mps)
    if speed >= min_speed_mps and speed > 0.0:
        scale = max(speed, WALK_SPEED_MPS) / speed
        return (vx_mps * scale, vy_mps * scale)
    if heading_rad is not None:
        return (WALK_SPEED_MPS * math.cos(heading_rad), WALK_SPEED_MPS * math.sin(heading_rad))
    return (0.0, 0.0)


def in_corridor(point_xy: tuple[float, float], walker: Walker, corridor: Corridor) -> bool:
    """Whether ``point_xy`` lies in the strip ``walker`` sweeps over the horizon (or
    within the half width of them: a standing walker's disc)."""
    half = corridor.half_width_m
    dx = point_xy[0] - walker.x_m
    dy = point_xy[1] - walker.y_m
    speed = hypot(walker.vx_mps, walker.vy_mps)
    if speed < corridor.min_speed_mps or corridor.horizon_s <= 0.0:
        return hypot(dx, dy) < half
    ex = walker.vx_mps / speed
    ey = walker.vy_mps / speed
    along = ex * dx + ey * dy
    lateral = ex * dy - ey * dx
    if abs(lateral) >= half:
        return False
    length = speed * corridor.horizon_s
    if -half < along < length:
        return True
    # The rounded ends: the body now and at the horizon.
    if along <= -half:
        return hypot(dx, dy) < half
    return hypot(along - length, lateral) < half


def crosses_walker(
    robot_xy: tuple[float, float],
    goal_xy: tuple[float, float],
    walker: Walker,
    corridor: Corridor,
) -> bool:
    """Whether the straight way from ``robot_xy`` to ``goal_xy`` (both outside the
    corridor) crosses ``walker``'s path in front of them, within the corridor."""
    speed = hypot(walker.vx_mps, walker.vy_mps)
    if speed < corridor.min_speed_mps or corridor.horizon_s <= 0.0:
        return _through_body(robot_xy, goal_xy, walker, corridor.half_width_m)
    ex = walker.vx_mps / speed
    ey = walker.vy_mps / speed
    rx = robot_xy[0] - walker.x_m
    ry = robot_xy[1] - walker.y_m
    gx = goal_xy[0] - walker.x_m
    gy = goal_xy[1] - walker.y_m
    robot_lateral = ex * ry - ey * rx
    goal_lateral = ex * gy - ey * gx
    if (robot_lateral > 0.0) == (goal_lateral > 0.0):
        return False
    t = robot_lateral / (robot_lateral - goal_lateral)
    robot_along = ex * rx + ey * ry
    cross_along = robot_along + t * (ex * gx + ey * gy - robot_along)
    half = corridor.half_width_m
    return -half < cross_along < speed * corridor.horizon_s + half


def _through_body(
    robot_xy: tuple[float, float],
    goal_xy: tuple[float, float],
    walker: Walker,
    half_width_m: float,
) -> bool:
    """Whether the straight way from the robot to the goal passes through a standing
    walker's disc."""
    sx = goal_xy[0] - robot_xy[0]
    sy = goal_xy[1] - robot_xy[1]
    length2 = sx * sx + sy * sy
    if length2 < 1e-12:
        return False
    t = ((walker.x_m - robot_xy[0]) * sx + (walker.y_m - robot_xy[1]) * sy) / length2
    t = min(max(t, 0.0), 1.0)
    cx = robot_xy[0] + t * sx - walker.x_m
    cy = robot_xy[1] + t * sy - walker.y_m
    return cx * cx + cy * cy < half_width_m * half_width_m


def _round_body(
    robot_xy: tuple[float, float],
    goal_xy: tuple[float, float],
    walker: Walker,
    half_width_m: float,
    limits: GoalLimits,
) -> tuple[float, float]:
    """A waypoint beside a standing walker's disc, on the side of the straight way
    from the robot to the goal that the robot passes: it goes round, tick by tick."""
    sx = goal_xy[0] - robot_xy[0]
    sy = goal_xy[1] - robot_xy[1]
    length = hypot(sx, sy)
    nx = -sy / length
    ny = sx / length
    side = nx * (robot_xy[0] - walker.x_m) + ny * (robot_xy[1] - walker.y_m)
    # The straight way passes the walker's centre on this side (left of the way: +).
    offset = -(nx * (walker.x_m - robot_xy[0]) + ny * (walker.y_m - robot_xy[1]))
    sign = 1.0 if (offset if abs(offset) > 1e-6 else side) >= 0.0 else -1.0
    r = ROUND_BODY_FACTOR * half_width_m
    return limits.room.clamp_inside(
        walker.x_m + sign * r * nx, walker.y_m + sign * r * ny, limits.margin_m
    )


def _on_edge(
    walker: Walker,
    ex: float,
    ey: float,
    along: float,
    offset_m: float,
    limits: GoalLimits,
) -> tuple[float, float] | None:
    """The point of the line ``offset_m`` to the left of the walker's path (right if
    negative) nearest to ``along`` that the leash reaches, clamped into the room;
    ``None`` where the leash reaches no point of that line."""
    if limits.hand_xy is not None:
        hx = limits.hand_xy[0] - walker.x_m
        hy = limits.hand_xy[1] - walker.y_m
        hand_along = ex * hx + ey * hy
        hand_lateral = ex * hy - ey * hx
        gap = offset_m - hand_lateral
        if abs(gap) > limits.reach_m:
            return None
        half_chord = math.sqrt(limits.reach_m * limits.reach_m - gap * gap)
        along = min(max(along, hand_along - half_chord), hand_along + half_chord)
    # Left of the walking direction is (-ey, ex).
    px = walker.x_m + along * ex - offset_m * ey
    py = walker.y_m + along * ey + offset_m * ex
    return limits.room.clamp_inside(px, py, limits.margin_m)


def _aside(
    goal_xy: tuple[float, float],
    robot_xy: tuple[float, float] | None,
    robot_vxy: tuple[float, float],
    walker: Walker,
    corridor: Corridor,
    limits: GoalLimits,
) -> tuple[float, float]:
    """``goal_xy`` moved out of ``walker``'s corridor, and to the robot's side of it
    where the straight way there would cross it (unchanged otherwise)."""
    inside = in_corridor(goal_xy, walker, corridor)
    if not inside and (robot_xy is None or not crosses_walker(robot_xy, goal_xy, walker, corridor)):
        return goal_xy
    half = corridor.half_width_m
    gx = goal_xy[0] - walker.x_m
    gy = goal_xy[1] - walker.y_m
    speed = hypot(walker.vx_mps, walker.vy_mps)
    if speed < corridor.min_speed_mps or corridor.horizon_s <= 0.0:
        # A body only: radially out of its disc (the leash reaches it: the hand is
        # at the body); a goal beyond the body goes round it on the robot's side.
        if not inside and robot_xy is not None:
            return _round_body(robot_xy, goal_xy, walker, half, limits)
        d = hypot(gx, gy)
        if d < 1e-9 and robot_xy is not None:
            gx = robot_xy[0] - walker.x_m
            gy = robot_xy[1] - walker.y_m
            d = hypot(gx, gy)
        if d < 1e-9:
            gx, gy, d = 1.0, 0.0, 1.0
        scale = half * (1.0 + 1e-6) / d
        return limits.room.clamp_inside(
            walker.x_m + gx * scale, walker.y_m + gy * scale, limits.margin_m
        )
    ex = walker.vx_mps / speed
    ey = walker.vy_mps / speed
    along = ex * gx + ey * gy
    side = 1.0 if ex * gy - ey * gx >= 0.0 else -1.0
    if robot_xy is not None:
        rx = robot_xy[0] - walker.x_m
        ry = robot_xy[1] - walker.y_m
        # The side the robot will be on a moment from now (never cross in front of
        # the walker); dead in the middle, the goal's own side (the dog's).
        rvx, rvy = robot_vxy
        robot_lateral = ex * (ry + SIDE_LOOKAHEAD_S * rvy) - ey * (rx + SIDE_LOOKAHEAD_S * rvx)
        if abs(robot_lateral) > 1e-3:
            side = 1.0 if robot_lateral > 0.0 else -1.0
        if in_corridor(robot_xy, walker, corridor):
            # The robot is in the way now: straight out sideways, not ahead along the
            # walker's path (a goal ahead would keep a slower robot in front of them).
            along = min(along, ex * rx + ey * ry)
    edge = half * (1.0 + 1e-6)
    first: tuple[float, float] | None = None
    for s in (side, -side):
        candidate = _on_edge(walker, ex, ey, along, s * edge, limits)
        if candidate is None:
            continue
        if not in_corridor(candidate, walker, corridor):
            return candidate
        if first is None:
            first = candidate
    return first if first is not None else goal_xy


def clear_of_walkers(
    goal_xy: tuple[float, float],
    robot_xy: tuple[float, float] | None,
    robot_vxy: tuple[float, float],
    walkers: tuple[Walker, ...],
    corridor: Corridor,
    limits: GoalLimits,
) -> tuple[float, float]:
    """The robot's goal (frame P) moved out of every walker's corridor.

    ``robot_xy`` is the robot's tracked position (``None``: unknown) and
    ``robot_vxy`` its velocity (m/s): they choose the side to step to. The
    moved goal stays within ``limits`` (room, leash). Two passes settle a goal
    between two walkers; where no place is clear of all of them, the last
    walker's edge wins (the drive's supervisor still keeps the robot from
    driving into anyone).
    """
    gx, gy = goal_xy
    for _ in range(2):
        for walker in walkers:
            gx, gy = _aside((gx, gy), robot_xy, robot_vxy, walker, corridor, limits)
    return (gx, gy)
