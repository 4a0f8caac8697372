"""The robot haptic proxy's target: the RC constraint (paper section III-B, IV-D-2).

Relative co-location asks the robot to be where the dog is *relative to the
user*. With a rigid redirection that is ``r* = T_VP^-1 dog_V``: the dog's
virtual position mapped back into the room. Because ``T_VP`` turns every
tick under redirection, ``r*`` slides around the user even while the dog
stands still (the paper's haptic proxy distortion); recomputing it every
tick is the paper's fix, done here.

The goal actually driven to is ``r*`` made safe and feasible, in this order:
within leash reach of the handle (``leash_slack_m`` plus the stretch that
renders ``tug_tension_n``, so a far-away dog becomes a steady tug of that
tension in its direction), not under the user's feet
(``robot_min_user_distance_m``), and inside the room by
``robot_room_margin_m`` (last, so the room always wins). The RC error is the
distance from the robot to the unclamped ``r*``.
"""

from __future__ import annotations

import math
from typing import Final

from controller.core.frames import Transform2, transform_point_inverse
from controller.core.mathfns import atan2, hypot
from controller.core.params import Params
from controller.core.room import Room
from controller.core.values import Value

__all__ = [
    "ProxyTarget",
    "behind_own_user",
    "keep_apart",
    "leash_reach_m",
    "robot_target",
    "within_bearing",
]

DEG: Final = math.pi / 180.0


class ProxyTarget(Value):
    """``r_star_xy``: the co-located point; ``goal_xy``: where the robot drives (frame P).

    A native value class, not a ``NamedTuple``, for the per-tick cost
    (:class:`controller.core.clearance.Walker` says why); immutable (``Final``)."""

    _fields = ("r_star_xy", "goal_xy")
    __slots__ = _fields
    r_star_xy: Final[tuple[float, float]]
    goal_xy: Final[tuple[float, float]]

    def __init__(self, r_star_xy: tuple[float, float], goal_xy: tuple[float, float]) -> None:
        self.r_star_xy = r_star_xy
        self.goal_xy = goal_xy


def robot_target(
    T_VP: Transform2,
    dog_x_m: float,
    dog_y_m: float,
    hand_xy: tuple[float, float],
    user_xy: tuple[float, float],
    room: Room,
    params: Params,
    leashed: bool = True,
    heading_rad: float | None = None,
    rc_error_m: float = math.nan,
) -> ProxyTarget:
    """The RC target ``r*`` and the clamped goal for the robot.

    ``leashed``: the goal is also kept within the leash's reach of the hand
    (the dog); a free robot (a prop) goes to ``r*`` itself. ``heading_rad``
    (a walking user's heading, frame P) keeps a leashed goal within
    ``tug_max_bearing_deg`` of it (:func:`within_bearing`; ``None``: no
    bound); ``rc_error_m``, the robot's distance from ``r*``, sets the leash
    reach (:func:`leash_reach_m`).
    """
    rx, ry = transform_point_inverse(T_VP, dog_x_m, dog_y_m)
    gx, gy = rx, ry
    if leashed:
        if heading_rad is not None:
            gx, gy = within_bearing(
                (gx, gy), user_xy, heading_rad, params.tug_max_bearing_deg * DEG
            )
        reach = leash_reach_m(params, rc_error_m)
        hx, hy = hand_xy
        d = hypot(gx - hx, gy - hy)
        if d > reach:
            gx = hx + (gx - hx) * reach / d
            gy = hy + (gy - hy) * reach / d
    ux, uy = user_xy
    d = hypot(gx - ux, gy - uy)
    near = params.robot_min_user_distance_m
    if d < near:
        if d > 1e-9:
            gx = ux + (gx - ux) * near / d
            gy = uy + (gy - uy) * near / d
        else:
            gx, gy = ux + near, uy
    gx, gy = room.clamp_inside(gx, gy, params.robot_room_margin_m)
    return ProxyTarget((rx, ry), (gx, gy))


def within_bearing(
    goal_xy: tuple[float, float],
    user_xy: tuple[float, float],
    heading_rad: float,
    max_bearing_rad: float,
) -> tuple[float, float]:
    """The goal rotated about the user into ``max_bearing_rad`` of ``heading_rad``.

    A leash pulling from behind a walker slows them; it does not turn them
    (docs/guidance.md). A goal farther round than the bound is moved, at the
    same distance from the user, to the edge of the cone on its own side, so
    the pull comes from the side and turns the user that way. ``max_bearing_rad``
    of pi or more leaves every goal as it is.
    """
    if max_bearing_rad >= math.pi:
        return goal_xy
    ux, uy = user_xy
    dx = goal_xy[0] - ux
    dy = goal_xy[1] - uy
    d = hypot(dx, dy)
    if d < 1e-9:
        return goal_xy
    bearing = atan2(dy, dx) - heading_rad
    bearing = atan2(math.sin(bearing), math.cos(bearing))
    if abs(bearing) <= max_bearing_rad:
        return goal_xy
    yaw = heading_rad + math.copysign(max_bearing_rad, bearing)
    return (ux + d * math.cos(yaw), uy + d * math.sin(yaw))


def leash_reach_m(params: Params, rc_error_m: float) -> float:
    """How far from the hand the robot's goal may be (m).

    The leash's slack plus the stretch that renders ``tug_tension_n``, while
    the robot is within ``tug_max_rc_error_m`` of ``r*`` (or its distance is
    unknown, ``nan``: then the drive is stopped anyway); farther, just the
    slack: no tug from a robot that is not where the dog is.
    """
    slack = params.leash_slack_m
    if not rc_error_m > params.tug_max_rc_error_m:
        return slack + params.tug_tension_n / params.leash_stiffness_n_per_m
    return slack


def keep_apart(
    goal_xy: tuple[float, float],
    users_xy: tuple[tuple[float, float], ...],
    user_distance_m: float,
    robots_xy: tuple[tuple[float, float], ...],
    robot_distance_m: float,
    room: Room,
    margin_m: float,
    own_user_xy: tuple[float, float] | None = None,
    own_user_distance_m: float = 0.0,
) -> tuple[float, float]:
    """Move a robot's goal (frame P) off other users' feet and away from other robots.

    Each point closer than its distance pushes the goal radially out to that
    distance (other users by ``user_distance_m``, other robots by
    ``robot_distance_m``, the robot's own user by ``own_user_distance_m``,
    centre to centre); the result is clamped inside the room again. Two
    passes settle goals caught between two agents.
    """
    gx, gy = goal_xy
    own = ((own_user_xy,), own_user_distance_m) if own_user_xy is not None else ((), 0.0)
    for _ in range(2):
        for points, limit in ((users_xy, user_distance_m), (robots_xy, robot_distance_m), own):
            for px, py in points:
                dx = gx - px
                dy = gy - py
                d = hypot(dx, dy)
                if d < limit:
                    if d > 1e-9:
                        gx = px + dx * limit / d
                        gy = py + dy * limit / d
                    else:
                        gx, gy = px + limit, py
        gx, gy = room.clamp_inside(gx, gy, margin_m)
    return (gx, gy)


def behind_own_user(
    goal_xy: tuple[float, float],
    user_xy: tuple[float, float],
    others_xy: tuple[tuple[float, float], ...],
    range_m: float,
) -> tuple[float, float]:
    """A robot's goal (frame P) kept on its own user's far side from other users.

    For each other user within ``range_m`` of the robot's own user (centre to
    centre), a goal nearer to them than the own user along the line between
    the two users is moved back along that line onto the line through the own
    user square to it: the goal is then at least as far from that other user as
    the own user is. A leashed robot there, and the hand's path it is dragged
    along, stay on the own user's side. Users farther than ``range_m``, a goal
    already behind, and ``range_m`` 0 leave the goal as it is. Several users near
    are taken in turn, twice, so a goal between two of them settles.
    """
    if range_m <= 0.0 or not others_xy:
        return goal_xy
    ux, uy = user_xy
    gx, gy = goal_xy
    for _ in range(2):
        for ox, oy in others_xy:
            nx = ox - ux
            ny = oy - uy
            d = hypot(nx, ny)
            if d >= range_m or d < 1e-9:
                continue
            nx /= d
            ny /= d
            ahead = (gx - ux) * nx + (gy - uy) * ny
            if ahead > 0.0:
                gx -= ahead * nx
                gy -= ahead * ny
    return (gx, gy)
