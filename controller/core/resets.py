"""Resets: reorienting a user who reached the boundary (a BiP each time).

A reset starts when the user is within ``reset_buffer_m`` of a wall (or
outside the room) and facing outward (paper section IV-C-1; OpenRDW's reset
trigger), or when the experimenter asks for one. The user turns in place
until facing the room's centre (within ``reset_end_tolerance_deg``); the
redirection keeps their *virtual* heading unchanged across the reset:

- ``freeze-turn`` (the paper's control condition, appendix A): the virtual
  heading is held constant while the user turns, gain 0;
- ``two-one-center``: Williams et al. 2007's 2:1 turn spread over the turn to
  the reset heading: the virtual world turns a full 360° in the user's
  turning direction while they turn physically to face the centre, so they
  end with the virtual heading they started with (a 90° turn gets 4:1). This
  was ``two-one-turn`` before that name became OpenRDW's fixed 180° turn
  (``controller.core.resets_openrdw``, docs/openrdw.md).

Both are one mapping from the physical turn progress ``p`` (rad, positive in
the turning direction) to the virtual heading change; the step sets
``phi = yaw_V0 + virtual_turn(p) - yaw_P`` every tick, so the virtual heading
is exact at the end, whatever the tick rate.
"""

from __future__ import annotations

import math
from typing import Final

from controller.core.frames import TAU, wrap_angle
from controller.core.mathfns import atan2, hypot
from controller.core.room import Room
from controller.core.stages import ResetInput
from controller.core.values import Value

__all__ = [
    "FreezeTurn",
    "ResetState",
    "TwoOneTurnToCenter",
    "reset_heading",
    "start_reset",
    "virtual_turn",
    "wants_reset",
]


class ResetState(Value):
    """An active reset.

    ``target_yaw_rad`` is the physical heading the user must turn to (toward
    the room centre); ``direction`` is +1 for a left (CCW) turn, -1 right;
    ``required_rad`` the unsigned physical turn needed at the start;
    ``progress_rad`` the physical turn done so far in ``direction``;
    ``virtual_yaw0_rad`` the virtual heading to preserve.
    """

    _fields = (
        "kind",
        "started_t_s",
        "target_yaw_rad",
        "direction",
        "required_rad",
        "progress_rad",
        "virtual_yaw0_rad",
        "last_yaw_rad",
        "manual",
    )
    __slots__ = _fields
    kind: Final[str]
    started_t_s: Final[float]
    target_yaw_rad: Final[float]
    direction: Final[float]
    required_rad: Final[float]
    progress_rad: Final[float]
    virtual_yaw0_rad: Final[float]
    last_yaw_rad: Final[float]
    manual: Final[bool]

    def __init__(
        self,
        kind: str,
        started_t_s: float,
        target_yaw_rad: float,
        direction: float,
        required_rad: float,
        progress_rad: float,
        virtual_yaw0_rad: float,
        last_yaw_rad: float,
        manual: bool,
    ) -> None:
        self.kind = kind
        self.started_t_s = started_t_s
        self.target_yaw_rad = target_yaw_rad
        self.direction = direction
        self.required_rad = required_rad
        self.progress_rad = progress_rad
        self.virtual_yaw0_rad = virtual_yaw0_rad
        self.last_yaw_rad = last_yaw_rad
        self.manual = manual


def wants_reset(
    signed_distance_m: float,
    x_m: float,
    y_m: float,
    yaw_rad: float,
    wall_x_m: float,
    wall_y_m: float,
    reset_buffer_m: float,
) -> bool:
    """True when the user is in the reset buffer (or outside) and facing outward.

    "Outward" is the direction of decreasing signed distance: toward the
    nearest wall point from inside, away from it from outside.
    """
    if signed_distance_m >= reset_buffer_m:
        return False
    nx = wall_x_m - x_m
    ny = wall_y_m - y_m
    if signed_distance_m < 0.0:
        nx, ny = -nx, -ny
    if nx == 0.0 and ny == 0.0:
        return True
    return math.cos(yaw_rad) * nx + math.sin(yaw_rad) * ny > 0.0


def start_reset(
    kind: str,
    t_s: float,
    x_m: float,
    y_m: float,
    yaw_rad: float,
    virtual_yaw_rad: float,
    center_xy: tuple[float, float],
    manual: bool,
) -> ResetState:
    """Begin a reset toward the room centre, turning the shorter way."""
    target = atan2(center_xy[1] - y_m, center_xy[0] - x_m)
    error = wrap_angle(target - yaw_rad)
    direction = 1.0 if error >= 0.0 else -1.0
    return ResetState(
        kind, t_s, target, direction, abs(error), 0.0, virtual_yaw_rad, yaw_rad, manual
    )


def virtual_turn(reset: ResetState, tolerance_rad: float) -> float:
    """Virtual heading change (rad) the resetter maps the current progress to."""
    if reset.kind == "two-one-center":
        span = max(reset.required_rad - tolerance_rad, 1e-6)
        return reset.direction * TAU * min(reset.progress_rad / span, 1.0)
    return 0.0


def advance(reset: ResetState, yaw_rad: float) -> ResetState:
    """Account the physical heading change since the previous tick."""
    turned = wrap_angle(yaw_rad - reset.last_yaw_rad) * reset.direction
    return ResetState(
        reset.kind,
        reset.started_t_s,
        reset.target_yaw_rad,
        reset.direction,
        reset.required_rad,
        reset.progress_rad + turned,
        reset.virtual_yaw0_rad,
        yaw_rad,
        reset.manual,
    )


def is_done(reset: ResetState, yaw_rad: float, tolerance_rad: float) -> bool:
    """The reset ends when the user faces the reset heading within the tolerance.

    For the 2:1 turn the world must also have completed its 360° (progress
    past ``required - tolerance``), so the virtual heading is preserved.
    """
    if abs(wrap_angle(reset.target_yaw_rad - yaw_rad)) > tolerance_rad:
        return False
    if reset.kind == "two-one-center":
        return reset.progress_rad >= reset.required_rad - tolerance_rad - 1e-9
    return True


SHARED_HEADING_STEP_RAD: Final = 5.0 * math.pi / 180.0
"""Step of the search for a reset heading clear of the walls and the other users."""


def reset_heading(ctx: ResetInput) -> float:
    """The physical heading a reset turns the user to (rad, frame P).

    Toward the room centre for a boundary or manual reset; straight away from
    the other user for a user-user reset (``ctx.away_xy``); in a room that is not
    convex the centre heading is first turned clear of the nearest wall
    (:func:`clear_of_nearest_wall`). In a shared room
    (``ctx.others_xy``) that heading is turned, in 5° steps either way, to the
    nearest one that neither faces the boundary inside the reset buffer nor
    another user closer than ``user_collision_distance_m``: either would start
    the next reset at once. (A user between a wall and a user who had finished
    was turned from the one to the other for minutes, 134 BiPs in a session.)
    Where no heading is clear the preferred one stays.
    """
    if ctx.cause == "user" and ctx.away_xy is not None:
        preferred = atan2(ctx.y_m - ctx.away_xy[1], ctx.x_m - ctx.away_xy[0])
    else:
        cx, cy = ctx.room.center_xy
        preferred = atan2(cy - ctx.y_m, cx - ctx.x_m)
        if not ctx.room.convex:
            preferred = clear_of_nearest_wall(ctx.room, ctx.x_m, ctx.y_m, preferred)
    if not ctx.others_xy:
        return preferred
    return _clear_heading(ctx, preferred)


def _clear_heading(ctx: ResetInput, preferred: float) -> float:
    p = ctx.params
    room = ctx.room
    x = ctx.x_m
    y = ctx.y_m
    signed = room.signed_distance(x, y)
    wx, wy, _ = room.nearest_wall_point(x, y)
    limit = p.user_collision_distance_m

    def clear(heading: float) -> bool:
        c = math.cos(heading)
        s = math.sin(heading)
        for ox, oy in ctx.others_xy:
            if hypot(ox - x, oy - y) < limit and c * (ox - x) + s * (oy - y) > 1e-9:
                return False
        # The nearest-wall trigger (the default ``reset_check``; importing the
        # every-wall one from controller.core.walls would be an import cycle).
        return not wants_reset(signed, x, y, heading, wx, wy, p.reset_buffer_m)

    if clear(preferred):
        return preferred
    # Every 5° either way, and exactly along the wall and square to each user near:
    # squeezed between a wall and a user, only those are clear.
    offsets = [
        k * SHARED_HEADING_STEP_RAD for k in range(1, round(math.pi / SHARED_HEADING_STEP_RAD) + 1)
    ]
    offsets += [-o for o in offsets]
    squares = [atan2(wy - y, wx - x)]
    squares += [atan2(oy - y, ox - x) for ox, oy in ctx.others_xy]
    offsets += [
        wrap_angle(a + t - preferred) for a in squares for t in (0.5 * math.pi, -0.5 * math.pi)
    ]
    for offset in sorted(offsets, key=abs):
        heading = wrap_angle(preferred + offset)
        if clear(heading):
            return heading
    return preferred


RESET_CLEAR_RAD: Final = 30.0 * math.pi / 180.0
"""How far from parallel to the nearest wall a reset heading must point away from it."""


def clear_of_nearest_wall(room: Room, x_m: float, y_m: float, heading_rad: float) -> float:
    """``heading_rad``, or, when it still points toward the nearest wall or obstacle,
    the heading nearest to it that points away from that wall by ``RESET_CLEAR_RAD``.

    In a convex room the direction to the centre always points away from the nearest
    wall of the reset buffer. Past a pillar or a corner of an L it need not: the user
    turned toward the centre still faces the pillar, the reset ends at once and the
    next starts on the next tick (lab-6x6-pillar, condition none, seed 101: 12082
    BiPs in 330 s; docs/guidance.md, "Rooms with obstacles").
    """
    wx, wy, _ = room.nearest_wall_point(x_m, y_m)
    nx = wx - x_m
    ny = wy - y_m
    norm = hypot(nx, ny)
    if norm < 1e-9:
        return heading_rad
    nx /= norm
    ny /= norm
    if room.signed_distance(x_m, y_m) < 0.0:
        nx, ny = -nx, -ny
    hx = math.cos(heading_rad)
    hy = math.sin(heading_rad)
    along = hx * nx + hy * ny
    limit = -math.sin(RESET_CLEAR_RAD)
    if along <= limit:
        return heading_rad
    tx = hx - along * nx
    ty = hy - along * ny
    tnorm = hypot(tx, ty)
    if tnorm < 1e-9:
        return atan2(-ny, -nx)
    c = math.cos(RESET_CLEAR_RAD)
    return atan2(ty / tnorm * c + ny * limit, tx / tnorm * c + nx * limit)


def _start_toward(kind: str, ctx: ResetInput) -> ResetState:
    target = reset_heading(ctx)
    error = wrap_angle(target - ctx.yaw_rad)
    direction = 1.0 if error >= 0.0 else -1.0
    return ResetState(
        kind,
        ctx.t_s,
        target,
        direction,
        abs(error),
        0.0,
        ctx.virtual_yaw_rad,
        ctx.yaw_rad,
        ctx.cause == "manual",
    )


class FreezeTurn:
    """The paper's control (appendix A): the user turns in place to the reset heading
    while the virtual heading is held (gain 0)."""

    def start(self, ctx: ResetInput) -> ResetState:
        return _start_toward("freeze-turn", ctx)

    def virtual_turn(self, reset: ResetState, tolerance_rad: float) -> float:
        return 0.0

    def is_done(self, reset: ResetState, yaw_rad: float, tolerance_rad: float) -> bool:
        return is_done(reset, yaw_rad, tolerance_rad)


class TwoOneTurnToCenter:
    """Williams et al. 2007's 2:1 turn spread over the turn to the reset heading: the
    world turns 360° in the turning direction while the user turns to face the centre."""

    def start(self, ctx: ResetInput) -> ResetState:
        return _start_toward("two-one-center", ctx)

    def virtual_turn(self, reset: ResetState, tolerance_rad: float) -> float:
        return virtual_turn(reset, tolerance_rad)

    def is_done(self, reset: ResetState, yaw_rad: float, tolerance_rad: float) -> bool:
        return is_done(reset, yaw_rad, tolerance_rad)
