"""Closed-loop arc follower for the differential-drive robot (paper section IV-C-2).

Each tick the goal is taken in the robot frame ``(x ahead, y left)`` and the
robot drives the circular arc through it that is tangent to its heading: the
one arc a differential drive follows with a single pair of wheel speeds
(Chitsaz et al. 2009). Its curvature is ``kappa = 2y / (x^2 + y^2)``; the
speed grows with distance (``robot_speed_gain_per_s``) up to
``robot_max_speed_mps``; the wheel speeds are ``v (1 -/+ kappa d / 2)``. When
a wheel would exceed the limit both are scaled by the same factor, so the
curvature (the path) is kept and only the pace drops. Beyond
``robot_turn_in_place_deg`` of bearing the robot turns in place first.
Within ``robot_goal_tolerance_m`` it stops, and it only starts again once the
goal is twice that far: the hysteresis keeps a goal that slides by
millimetres (haptic proxy distortion, noise) from making it twitch.

Drift. The paper estimates drift rather than using PID (section IV-C-2).
Here the estimate is explicit: a wheel bias ``beta`` (right wheel
``1 + beta/2``, left ``1 - beta/2`` of nominal) is measured online from the
tracked heading change versus the heading change the sent commands predict,
over windows of straight-ish driving in which the robot really moved as
commanded (a robot held back by the leash teaches nothing), low-pass
filtered; with
``drift_compensation`` on, commands are divided by the estimated factors.
"""

from __future__ import annotations

import math
from typing import Final

from controller.core.frames import Pose2, within_disc, wrap_angle
from controller.core.mathfns import atan2, hypot
from controller.core.params import Params
from controller.core.values import Value

__all__ = [
    "DriveCommand",
    "DriveState",
    "Mover",
    "Tether",
    "drive_step",
    "evade",
    "goal_velocity",
    "keep_clear",
    "keep_inside",
    "wheel_speeds_for_arc",
]

DEG: Final = math.pi / 180.0
BIAS_WINDOW_S: Final = 0.5
"""Driving time per drift measurement: long enough that 0.5° tracker yaw noise
(~1.4°/s over the window) is below a 3 % bias's signal (~3.6°/s at 0.4 m/s)."""
BIAS_FILTER: Final = 0.2
"""Weight of one window's measurement in the bias estimate (~5 windows to settle)."""
BIAS_LIMIT: Final = 0.3
TURN_GAIN_PER_S: Final = 3.0
"""Turn-in-place rate per radian of bearing (rad/s per rad)."""


def wheel_speeds_for_arc(
    speed_mps: float, radius_m: float, wheel_separation_m: float
) -> tuple[float, float]:
    """(left, right) wheel speeds (m/s) that drive the robot's centre along an arc.

    ``speed_mps`` is the centre's speed; ``radius_m`` the arc radius, positive
    for a left (counter-clockwise) turn, ``inf`` for straight ahead;
    ``wheel_separation_m`` the distance ``d`` between the wheels. Each wheel
    runs on a circle of radius ``r -/+ d/2``, so ``v_l,r = v (1 -/+ d / (2r))``
    and the outer/inner ratio is ``(2r + d) / (2r - d)``. At ``r = d/2`` the
    inner wheel stops; below it, it turns backward.

    The paper (section IV-C-2) prints this ratio as ``2rd / (2r - d)``; that
    has units of length and is a typo for ``(2r + d) / (2r - d)``.
    """
    if math.isinf(radius_m):
        return (speed_mps, speed_mps)
    if radius_m == 0.0:
        raise ValueError("radius_m must be non-zero (a turn in place has no centre speed)")
    k = wheel_separation_m / (2.0 * radius_m)
    return (speed_mps * (1.0 - k), speed_mps * (1.0 + k))


class DriveState(Value):
    """The follower's memory.

    ``left_mps``/``right_mps`` are the last nominal speeds (before drift
    compensation; the acceleration limit acts on them), ``sent_*`` what was
    actually sent (the drift estimate compares tracked motion with these).
    """

    _fields = (
        "holding",
        "left_mps",
        "right_mps",
        "bias",
        "window_yaw0_rad",
        "window_pred_rad",
        "window_path_m",
        "window_s",
        "window_x0_m",
        "window_y0_m",
        "sent_left_mps",
        "sent_right_mps",
        "goal_x_m",
        "goal_y_m",
        "goal_vx_mps",
        "goal_vy_mps",
    )
    __slots__ = _fields
    holding: Final[bool]
    left_mps: Final[float]
    right_mps: Final[float]
    bias: Final[float]
    window_yaw0_rad: Final[float | None]
    window_pred_rad: Final[float]
    window_path_m: Final[float]
    window_s: Final[float]
    window_x0_m: Final[float]
    window_y0_m: Final[float]
    sent_left_mps: Final[float]
    sent_right_mps: Final[float]
    goal_x_m: Final[float]
    goal_y_m: Final[float]
    goal_vx_mps: Final[float]
    goal_vy_mps: Final[float]

    def __init__(
        self,
        holding: bool = True,
        left_mps: float = 0.0,
        right_mps: float = 0.0,
        bias: float = 0.0,
        window_yaw0_rad: float | None = None,
        window_pred_rad: float = 0.0,
        window_path_m: float = 0.0,
        window_s: float = 0.0,
        window_x0_m: float = 0.0,
        window_y0_m: float = 0.0,
        sent_left_mps: float = 0.0,
        sent_right_mps: float = 0.0,
        goal_x_m: float = math.nan,
        goal_y_m: float = math.nan,
        goal_vx_mps: float = 0.0,
        goal_vy_mps: float = 0.0,
    ) -> None:
        self.holding = holding
        self.left_mps = left_mps
        self.right_mps = right_mps
        self.bias = bias
        self.window_yaw0_rad = window_yaw0_rad
        self.window_pred_rad = window_pred_rad
        self.window_path_m = window_path_m
        self.window_s = window_s
        self.window_x0_m = window_x0_m
        self.window_y0_m = window_y0_m
        self.sent_left_mps = sent_left_mps
        self.sent_right_mps = sent_right_mps
        self.goal_x_m = goal_x_m
        self.goal_y_m = goal_y_m
        self.goal_vx_mps = goal_vx_mps
        self.goal_vy_mps = goal_vy_mps


class DriveCommand(Value):
    """Wheel speeds to send (m/s) and the planned arc's curvature (1/m, + left)."""

    _fields = ("left_mps", "right_mps", "curvature_per_m", "turning_in_place")
    __slots__ = _fields
    left_mps: Final[float]
    right_mps: Final[float]
    curvature_per_m: Final[float]
    turning_in_place: Final[bool]

    def __init__(
        self, left_mps: float, right_mps: float, curvature_per_m: float, turning_in_place: bool
    ) -> None:
        self.left_mps = left_mps
        self.right_mps = right_mps
        self.curvature_per_m = curvature_per_m
        self.turning_in_place = turning_in_place


STOP: Final = DriveCommand(0.0, 0.0, 0.0, False)


_Window = tuple[float, float | None, float, float, float, float, float]
"""(bias, yaw0, predicted turn, path, span, x0, y0) of the drift window."""


def _update_bias(
    state: DriveState, pose: Pose2, wheel_separation_m: float, dt_s: float, straight: bool
) -> _Window:
    """Account the last tick's motion (under the last sent speeds) in the drift window."""
    sl = state.sent_left_mps
    sr = state.sent_right_mps
    v = 0.5 * (sl + sr)
    bias = state.bias
    if not straight or v < 0.1 or state.holding:
        return (bias, None, 0.0, 0.0, 0.0, 0.0, 0.0)
    yaw0 = state.window_yaw0_rad
    if yaw0 is None:
        return (bias, pose.yaw_rad, 0.0, 0.0, 0.0, pose.x_m, pose.y_m)
    pred = state.window_pred_rad + (sr - sl) / wheel_separation_m * dt_s
    path = state.window_path_m + v * dt_s
    span = state.window_s + dt_s
    if span < BIAS_WINDOW_S:
        return (bias, yaw0, pred, path, span, state.window_x0_m, state.window_y0_m)
    moved = hypot(pose.x_m - state.window_x0_m, pose.y_m - state.window_y0_m)
    if moved >= 0.5 * path:
        # Otherwise the robot was held back (by the leash, a wall, a hand): the wheels did
        # not move it as commanded, so this window says nothing about wheel bias.
        beta = (wrap_angle(pose.yaw_rad - yaw0) - pred) * wheel_separation_m / path
        beta = max(-BIAS_LIMIT, min(BIAS_LIMIT, beta))
        bias += BIAS_FILTER * (beta - bias)
    return (bias, pose.yaw_rad, 0.0, 0.0, 0.0, pose.x_m, pose.y_m)


GOAL_VELOCITY_TAU_S: Final = 0.1
"""Time constant of the low-pass on the goal's velocity (feed-forward): a few ticks,
so tracker noise on the user (which moves a follow goal) is not fed to the wheels."""
GOAL_JUMP_M: Final = 0.25
"""A goal that moved farther than this in one tick jumped (a new mode, a clamp
switching): its velocity estimate restarts at zero rather than feeding a spike."""
GOAL_MOVING_MPS: Final = 0.1
"""Above this goal speed the stop band does not hold the robot (feed-forward on)."""


def goal_velocity(
    state: DriveState, goal_xy: tuple[float, float], dt_s: float, max_speed_mps: float
) -> tuple[float, float]:
    """The goal's filtered velocity (m/s, frame P) from its previous position.

    Low-passed with ``GOAL_VELOCITY_TAU_S`` and limited to ``max_speed_mps``
    (the robot cannot follow faster anyway); zero after a jump, at the first
    goal and when ``dt_s`` is not positive.
    """
    if not (dt_s > 0.0) or math.isnan(state.goal_x_m):
        return (0.0, 0.0)
    dx = goal_xy[0] - state.goal_x_m
    dy = goal_xy[1] - state.goal_y_m
    if hypot(dx, dy) > GOAL_JUMP_M:
        return (0.0, 0.0)
    alpha = 1.0 - math.exp(-dt_s / GOAL_VELOCITY_TAU_S)
    vx = state.goal_vx_mps + alpha * (dx / dt_s - state.goal_vx_mps)
    vy = state.goal_vy_mps + alpha * (dy / dt_s - state.goal_vy_mps)
    speed = hypot(vx, vy)
    if speed > max_speed_mps:
        vx *= max_speed_mps / speed
        vy *= max_speed_mps / speed
    return (vx, vy)


def drive_step(
    state: DriveState,
    pose: Pose2 | None,
    goal_xy: tuple[float, float] | None,
    params: Params,
    wheel_separation_m: float,
    dt_s: float,
) -> tuple[DriveState, DriveCommand]:
    """Wheel speeds toward ``goal_xy`` (frame P) for a robot at tracked ``pose``.

    ``pose`` or ``goal_xy`` ``None`` (no fresh tracking, e-stop, no goal)
    stops at once: safety does not wait for the acceleration limit, and the
    drift window is discarded.
    """
    if pose is None or goal_xy is None:
        return DriveState(True, 0.0, 0.0, state.bias), STOP
    b = wheel_separation_m
    c = math.cos(pose.yaw_rad)
    s = math.sin(pose.yaw_rad)
    gvx, gvy = goal_velocity(state, goal_xy, dt_s, params.robot_max_speed_mps)
    aim_x, aim_y = goal_xy
    feedforward = 0.0
    moving_goal = False
    if params.drive_feedforward:
        # Aim where the goal will be when the wheels act, and add its pace along the heading.
        delay = params.pose_to_wheel_delay_s
        aim_x += gvx * delay
        aim_y += gvy * delay
        feedforward = max(0.0, c * gvx + s * gvy)
        moving_goal = hypot(gvx, gvy) > GOAL_MOVING_MPS
    dx = aim_x - pose.x_m
    dy = aim_y - pose.y_m
    x = c * dx + s * dy
    y = -s * dx + c * dy
    d2 = x * x + y * y
    d = math.sqrt(d2)
    tolerance = params.robot_goal_tolerance_m
    holding = state.holding
    if holding and (d > 2.0 * tolerance or (moving_goal and d > 0.5 * tolerance)):
        holding = False
    elif not holding and d < tolerance and not moving_goal:
        holding = True

    v_max = params.robot_max_speed_mps
    curvature = 0.0
    in_place = False
    if holding:
        left = right = 0.0
    else:
        bearing = atan2(y, x)
        if abs(bearing) > params.robot_turn_in_place_deg * DEG:
            in_place = True
            omega = math.copysign(min(2.0 * v_max / b, TURN_GAIN_PER_S * abs(bearing)), bearing)
            left = -0.5 * omega * b
            right = 0.5 * omega * b
        elif d2 > 0.0:
            curvature = 2.0 * y / d2
            v = min(v_max, params.robot_speed_gain_per_s * d + feedforward)
            k = 0.5 * curvature * b
            left = v * (1.0 - k)
            right = v * (1.0 + k)
        else:
            left = right = min(v_max, feedforward)
        peak = max(abs(left), abs(right))
        if peak > v_max:
            scale = v_max / peak
            left *= scale
            right *= scale

    # Acceleration limit, the same factor on both wheels so the arc is kept.
    dl = left - state.left_mps
    dr = right - state.right_mps
    step_max = params.robot_max_accel_mps2 * dt_s
    peak = max(abs(dl), abs(dr))
    if peak > step_max > 0.0:
        scale = step_max / peak
        left = state.left_mps + dl * scale
        right = state.right_mps + dr * scale

    bias, yaw0, pred, path, span, x0, y0 = _update_bias(
        state, pose, b, dt_s, straight=abs(curvature) < 1.0 and not in_place
    )
    nominal_left, nominal_right = left, right
    if params.drift_compensation and bias != 0.0:
        left = left / (1.0 - 0.5 * bias)
        right = right / (1.0 + 0.5 * bias)
        peak = max(abs(left), abs(right))
        if peak > v_max:
            left *= v_max / peak
            right *= v_max / peak
    new_state = DriveState(
        holding,
        nominal_left,
        nominal_right,
        bias,
        yaw0,
        pred,
        path,
        span,
        x0,
        y0,
        left,
        right,
        goal_xy[0],
        goal_xy[1],
        gvx,
        gvy,
    )
    return new_state, DriveCommand(left, right, curvature, in_place)


SAFETY_HORIZON_S: Final = 0.3
"""How far ahead :func:`keep_inside` looks: at 0.5 m/s the robot covers 15 cm, about
what it needs to stop from full speed at its acceleration limit (0.5 / 1.0 / 2 s x 0.5)."""


def keep_inside(
    command: DriveCommand,
    pose: Pose2,
    signed_distance: object,
    margin_m: float,
    wheel_separation_m: float,
) -> DriveCommand:
    """Safety supervisor: never drive toward the boundary once inside its margin.

    ``signed_distance(x, y)`` is the room's (positive inside). If the point the
    robot would reach in ``SAFETY_HORIZON_S`` at its commanded forward speed is
    within ``margin_m`` of a wall and closer to it than the robot is now, the
    forward part of the command is removed and only the turn is kept. The arc
    follower's goal is already inside the room; this catches arcs that bulge
    across a reflex corner, tracking noise and a goal that jumps.
    """
    v = 0.5 * (command.left_mps + command.right_mps)
    if v == 0.0:
        return command
    reach = v * SAFETY_HORIZON_S
    now = signed_distance(pose.x_m, pose.y_m)  # type: ignore[operator]
    if now - abs(reach) >= margin_m:
        return command  # the look-ahead point cannot be within the margin
    px = pose.x_m + reach * math.cos(pose.yaw_rad)
    py = pose.y_m + reach * math.sin(pose.yaw_rad)
    ahead = signed_distance(px, py)  # type: ignore[operator]
    if ahead >= margin_m or ahead >= now:
        return command
    half = 0.5 * (command.right_mps - command.left_mps)
    return DriveCommand(-half, half, 0.0, True)


def keep_clear(
    command: DriveCommand,
    pose: Pose2,
    users_xy: tuple[tuple[float, float], ...],
    user_distance_m: float,
    robots_xy: tuple[tuple[float, float], ...],
    robot_distance_m: float,
) -> DriveCommand:
    """Safety supervisor for a shared room: never drive toward another user or robot
    once inside its distance (centre to centre, frame P).

    The same look-ahead as :func:`keep_inside`: if the point reached in
    ``SAFETY_HORIZON_S`` is within the distance of an agent and closer to it
    than the robot is now, the forward part of the command is removed (the
    turn is kept, so the robot can turn away).
    """
    v = 0.5 * (command.left_mps + command.right_mps)
    if v == 0.0:
        return command
    reach = v * SAFETY_HORIZON_S
    px = pose.x_m + reach * math.cos(pose.yaw_rad)
    py = pose.y_m + reach * math.sin(pose.yaw_rad)
    for points, limit in ((users_xy, user_distance_m), (robots_xy, robot_distance_m)):
        for ox, oy in points:
            now = hypot(pose.x_m - ox, pose.y_m - oy)
            if now - abs(reach) >= limit:
                continue
            ahead = hypot(px - ox, py - oy)
            if ahead < limit and ahead < now:
                half = 0.5 * (command.right_mps - command.left_mps)
                return DriveCommand(-half, half, 0.0, True)
    return command


class Mover(Value):
    """A body the robot must not touch, as :func:`evade` predicts it (frame P): its
    tracked position (m), velocity (m/s) and the centre distance (m) below which the
    robot's body would be in contact with it or inside the gap kept."""

    _fields = ("x_m", "y_m", "vx_mps", "vy_mps", "distance_m")
    __slots__ = _fields
    x_m: Final[float]
    y_m: Final[float]
    vx_mps: Final[float]
    vy_mps: Final[float]
    distance_m: Final[float]

    def __init__(
        self, x_m: float, y_m: float, vx_mps: float, vy_mps: float, distance_m: float
    ) -> None:
        self.x_m = x_m
        self.y_m = y_m
        self.vx_mps = vx_mps
        self.vy_mps = vy_mps
        self.distance_m = distance_m


class Tether(Value):
    """The leash as :func:`evade` predicts it (frame P): the handle's position (m) and
    velocity (m/s), and the handle-robot distance (m) at which the leash is at its
    maximum tension and drags the robot after the hand instead of stretching."""

    _fields = ("x_m", "y_m", "vx_mps", "vy_mps", "reach_m")
    __slots__ = _fields
    x_m: Final[float]
    y_m: Final[float]
    vx_mps: Final[float]
    vy_mps: Final[float]
    reach_m: Final[float]

    def __init__(
        self, x_m: float, y_m: float, vx_mps: float, vy_mps: float, reach_m: float
    ) -> None:
        self.x_m = x_m
        self.y_m = y_m
        self.vx_mps = vx_mps
        self.vy_mps = vy_mps
        self.reach_m = reach_m


def _tethered(rx: float, ry: float, tether: Tether | None, t_s: float) -> tuple[float, float]:
    """A predicted robot position ``t_s`` ahead, pulled back within the leash's reach of
    the handle predicted straight on (where a leash at its maximum drags it)."""
    if tether is None:
        return rx, ry
    hx = tether.x_m + tether.vx_mps * t_s
    hy = tether.y_m + tether.vy_mps * t_s
    return within_disc(rx, ry, hx, hy, tether.reach_m)


EVADE_STEP_S: Final = 0.1
"""Sampling of :func:`evade`'s prediction (s): at a closing speed of 2 m/s a sample
every 0.2 m, well inside the 0.15-0.2 m gaps kept."""


def _travel_m(v0_mps: float, v_mps: float, accel_mps2: float, t_s: float) -> float:
    """Distance along the heading after ``t_s`` for a speed going from ``v0`` to ``v``
    at most ``accel_mps2`` (signed, m)."""
    dv = v_mps - v0_mps
    if accel_mps2 <= 0.0:
        return v_mps * t_s
    ramp = abs(dv) / accel_mps2
    a = math.copysign(accel_mps2, dv)
    if ramp >= t_s:
        return v0_mps * t_s + 0.5 * a * t_s * t_s
    return v0_mps * ramp + 0.5 * a * ramp * ramp + v_mps * (t_s - ramp)


def _smallest_gap(
    pose: Pose2,
    heading_rad: float,
    delay_s: float,
    v0_mps: float,
    v_mps: float,
    accel_mps2: float,
    movers: tuple[Mover, ...],
    horizon_s: float,
    tether: Tether | None = None,
) -> float:
    """The smallest predicted ``distance - distance_m`` (m) over twice the horizon
    (from the first sample on) with the robot standing for ``delay_s`` (turning in
    place), then driving straight along ``heading_rad`` at ``v_mps`` (from
    ``v0_mps``), and every mover going straight on. Sampled over the horizon, then
    the closest approach over one more horizon in closed form, both going on as they
    are at its end: an escape that only runs ahead of a faster walker (gaining time,
    not room) is not clear. With a ``tether`` the robot is also dragged after the
    handle wherever the leash would be past its reach (standing still next to a
    walker's path is not standing still when the own user walks away)."""
    c = math.cos(heading_rad)
    s = math.sin(heading_rad)
    n = max(1, math.ceil(horizon_s / EVADE_STEP_S - 1e-9))
    gap = math.inf
    for k in range(1, n + 1):
        t = horizon_s * k / n
        along = _travel_m(v0_mps, v_mps, accel_mps2, t - delay_s) if t > delay_s else 0.0
        rx, ry = _tethered(pose.x_m + along * c, pose.y_m + along * s, tether, t)
        for m in movers:
            d = hypot(m.x_m + m.vx_mps * t - rx, m.y_m + m.vy_mps * t - ry) - m.distance_m
            gap = min(gap, d)
    along = (
        _travel_m(v0_mps, v_mps, accel_mps2, horizon_s - delay_s) if horizon_s > delay_s else 0.0
    )
    speed = v_mps if horizon_s > delay_s + abs(v_mps - v0_mps) / max(accel_mps2, 1e-9) else 0.0
    ux = pose.x_m + along * c
    uy = pose.y_m + along * s
    rx, ry = _tethered(ux, uy, tether, horizon_s)
    vx = speed * c
    vy = speed * s
    if tether is not None and (rx != ux or ry != uy):
        vx, vy = tether.vx_mps, tether.vy_mps  # dragged: it goes on with the hand
    for m in movers:
        px = m.x_m + m.vx_mps * horizon_s - rx
        py = m.y_m + m.vy_mps * horizon_s - ry
        wx = m.vx_mps - vx
        wy = m.vy_mps - vy
        w2 = wx * wx + wy * wy
        t = 0.0 if w2 < 1e-12 else min(horizon_s, max(0.0, -(px * wx + py * wy) / w2))
        gap = min(gap, hypot(px + wx * t, py + wy * t) - m.distance_m)
    return gap


EVADE_HEADINGS: Final = 8
"""Escape directions :func:`evade` compares, evenly spaced (every 45°); each is driven
forward or backward, whichever needs the smaller turn (at most 90°)."""
EVADE_ALIGNED_DEG: Final = 10.0
"""An escape direction within this of the robot's axis is driven at once; farther, the
robot turns in place toward it first."""


def turn_time_s(angle_rad: float, wheel_separation_m: float, accel_mps2: float) -> float:
    """How long a turn in place through ``angle_rad`` takes from rest to rest with the
    wheels' speeds changing at most ``accel_mps2`` (bang-bang: ``sqrt(2 |a| d / accel)``;
    the ELEGOO at 1 m/s²: 0.55 s for 45°, 0.77 s for 90°)."""
    if accel_mps2 <= 0.0:
        return 0.0
    return math.sqrt(2.0 * abs(angle_rad) * wheel_separation_m / accel_mps2)


def evade(
    command: DriveCommand,
    pose: Pose2,
    speed_mps: float,
    movers: tuple[Mover, ...],
    horizon_s: float,
    max_speed_mps: float,
    accel_mps2: float,
    wheel_separation_m: float,
    tether: Tether | None = None,
) -> DriveCommand:
    """The last supervisor: keep the robot's body out of every user and robot it
    could meet within ``horizon_s``.

    ``speed_mps`` is the robot's forward speed now. Each mover is predicted
    straight on at its tracked velocity, the robot along its heading under the
    command's forward speed (reached at ``accel_mps2``). A command whose
    prediction keeps every gap open is returned unchanged. Otherwise the first
    of these that keeps every gap open is taken: stopping; driving straight
    ahead or back at ``max_speed_mps``; turning in place toward one of
    :data:`EVADE_HEADINGS` directions (:func:`turn_time_s`) and then driving
    straight, the smaller turns first. When none does, the one whose smallest
    predicted gap is largest. This tick's command is that stop, straight drive
    or turn. A walker at 1.2 m/s outruns a 0.5 m/s robot, so what works is
    mostly getting sideways to them. Every robot runs this against the others
    at their tracked velocities, so two robots closing on each other both give
    way. Movers farther than they could close in the horizon are skipped (the
    common case costs a distance per mover). ``tether`` (the leash's handle and
    reach) adds the drag to every prediction: a robot the leash will pull after
    its user is predicted where it is pulled to, so it gets out of the way of a
    body on the hand's path instead of stopping and being dragged into it.
    """
    if horizon_s <= 0.0 or not movers:
        return command
    reach = max_speed_mps * horizon_s
    if tether is not None:  # it may also be dragged at the hand's pace
        reach += hypot(tether.vx_mps, tether.vy_mps) * horizon_s
    near = tuple(
        m
        for m in movers
        if hypot(m.x_m - pose.x_m, m.y_m - pose.y_m)
        < m.distance_m + reach + hypot(m.vx_mps, m.vy_mps) * horizon_s
    )
    if not near:
        return command
    yaw = pose.yaw_rad
    v_cmd = 0.5 * (command.left_mps + command.right_mps)
    if _smallest_gap(pose, yaw, 0.0, speed_mps, v_cmd, accel_mps2, near, horizon_s, tether) >= 0.0:
        return command
    aligned = EVADE_ALIGNED_DEG * DEG
    omega_max = 2.0 * max_speed_mps / wheel_separation_m
    # (turn, heading, forward speed) of every candidate, the smaller turns first.
    candidates = [(0.0, yaw, 0.0), (0.0, yaw, max_speed_mps), (0.0, yaw, -max_speed_mps)]
    for j in range(1, EVADE_HEADINGS):
        if 2 * j == EVADE_HEADINGS:
            continue  # straight back, above
        heading = wrap_angle(yaw + 2.0 * math.pi * j / EVADE_HEADINGS)
        turn = wrap_angle(heading - yaw)
        v = max_speed_mps
        if abs(turn) > 0.5 * math.pi + 1e-9:  # nearer backward
            turn = wrap_angle(turn - math.pi)
            v = -max_speed_mps
        candidates.append((turn, heading, v))
    candidates.sort(key=lambda c: abs(c[0]))
    best = command
    best_gap = -math.inf
    for turn, heading, v in candidates:
        turning = abs(turn) > aligned
        delay = turn_time_s(turn, wheel_separation_m, accel_mps2) if turning else 0.0
        v0 = 0.0 if turning else speed_mps
        gap = _smallest_gap(pose, heading, delay, v0, v, accel_mps2, near, horizon_s, tether)
        if gap > best_gap:
            best_gap = gap
            if turning:
                half = 0.5 * math.copysign(omega_max, turn) * wheel_separation_m
                best = DriveCommand(-half, half, 0.0, True)
            else:
                best = DriveCommand(v, v, 0.0, False)
            if gap >= 0.0:
                break
    return best
