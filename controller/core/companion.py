"""The virtual dog companion (paper section IV-C-1), in the city frame V.

Two modes:

- *follow*: the dog walks slightly ahead of the user (``dog_lead_m`` ahead,
  ``dog_side_offset_m`` to the left) and stays put while the user stands
  still (below ``FOLLOW_MOVE_MPS``);
- *distract*: entered when a reset starts or guidance triggers; the dog runs
  to a goal chosen as in the paper's figure 4 (:func:`choose_distract_goal`)
  and returns to follow once it is there and the user is safe again, or after
  ``DISTRACT_TIMEOUT_S``.

The dog moves at its own limits (``dog_speed_mps``, ``dog_accel_mps2``) and
decelerates to arrive at its target rather than overshoot it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

from controller.core.events import EV_DOG_MODE, EV_GUIDANCE, Event
from controller.core.frames import (
    Pose2,
    Transform2,
    transform_point,
    transform_point_inverse,
    transform_pose,
    within_disc,
    wrap_angle,
)
from controller.core.mathfns import atan2, hypot
from controller.core.params import Params
from controller.core.stages import ObjectInput, ObjectState, ObjectUpdate
from controller.core.values import Value

__all__ = [
    "DISTRACT",
    "FOLLOW",
    "DistractGoal",
    "Dog",
    "DogMemory",
    "DogState",
    "PaceState",
    "RobotLimits",
    "centre_side_m",
    "choose_distract_goal",
    "follow_target",
    "held_to",
    "inward_of",
    "move_dog",
    "move_within_limits",
    "robot_limits",
]

FOLLOW: Final = "follow"
DISTRACT: Final = "distract"
FOLLOW_MOVE_MPS: Final = 0.2
"""Below this user speed the user is standing still and the follow target is frozen
(the same threshold S2C uses for walking)."""
DISTRACT_TIMEOUT_S: Final = 10.0
"""Longest distraction: a dog that cannot reach its goal gives up and follows again."""
ARRIVE_M: Final = 0.3
"""The dog is at its goal within this distance."""


DogState = ObjectState
"""The dog in frame V (an :class:`~controller.core.stages.ObjectState`); ``goal_*``
describe the current distract goal."""


@dataclass(frozen=True, slots=True)
class DistractGoal:
    """A distract goal in V. ``how``: ``"object"`` (snapped to a labelled potential
    goal), ``"free"`` (the vector's end, unobstructed) or ``"blocked"`` (the
    furthest free point along the vector, kept ``goal_clearance_m`` from geometry)."""

    x_m: float
    y_m: float
    how: str
    name: str | None = None
    kind: str | None = None


def follow_target(
    user_V: Pose2, params: Params, side_m: float | None = None
) -> tuple[float, float]:
    """Where the dog walks in follow mode: ahead of and beside the user (frame V).

    ``side_m`` (positive: the user's left) replaces ``dog_side_offset_m``
    when given (:func:`centre_side_m`).
    """
    c = math.cos(user_V.yaw_rad)
    s = math.sin(user_V.yaw_rad)
    lead = params.dog_lead_m
    side = params.dog_side_offset_m if side_m is None else side_m
    return (user_V.x_m + c * lead - s * side, user_V.y_m + s * lead + c * side)


CENTRE_SIDE_BLEND_M: Final = 0.5
"""Lateral offset of the room centre (from the user's line of walking) over which the
dog's side blends from one side to the other, so it never flips at the centre line."""


def centre_side_m(user_P: Pose2, centre_xy: tuple[float, float], offset_m: float) -> float:
    """The follow side offset (m, positive left) that puts the dog on the user's
    room-centre side: ``|offset_m|`` toward the centre, blended linearly to 0 while
    the centre is within ``CENTRE_SIDE_BLEND_M`` of the user's line of walking.

    Left in P is left in V (``T_VP`` is a rigid rotation), so the side found in
    the room is the side the dog takes in the city.
    """
    lateral = -math.sin(user_P.yaw_rad) * (centre_xy[0] - user_P.x_m) + math.cos(user_P.yaw_rad) * (
        centre_xy[1] - user_P.y_m
    )
    share = max(-1.0, min(1.0, lateral / CENTRE_SIDE_BLEND_M))
    return abs(offset_m) * share


class RobotLimits(Value):
    """What the dog may do in frame P so the robot can be where it is.

    ``speed_mps``: the dog's top speed (a share of the robot's, the rest is the
    drive's headroom); ``accel_mps2``: its acceleration; ``wheel_speed_mps``
    and ``wheel_separation_m``: the robot's wheel limit and effective track,
    which bound the turn rate at speed ``v`` to ``2 (wheel_speed - v) / d``
    (both wheels within their limit).
    """

    _fields = ("speed_mps", "accel_mps2", "wheel_speed_mps", "wheel_separation_m")
    __slots__ = _fields
    speed_mps: Final[float]
    accel_mps2: Final[float]
    wheel_speed_mps: Final[float]
    wheel_separation_m: Final[float]

    def __init__(
        self, speed_mps: float, accel_mps2: float, wheel_speed_mps: float, wheel_separation_m: float
    ) -> None:
        self.speed_mps = speed_mps
        self.accel_mps2 = accel_mps2
        self.wheel_speed_mps = wheel_speed_mps
        self.wheel_separation_m = wheel_separation_m

    def turn_rate_rad_s(self, speed_mps: float) -> float:
        """Largest turn rate (rad/s) a differential drive has at ``speed_mps``."""
        return max(0.0, 2.0 * (self.wheel_speed_mps - abs(speed_mps)) / self.wheel_separation_m)


def robot_limits(params: Params, wheel_separation_m: float) -> RobotLimits:
    """The limits :func:`move_within_limits` keeps, from the robot's parameters."""
    return RobotLimits(
        params.robot_max_speed_mps * params.companion_speed_fraction,
        params.robot_max_accel_mps2,
        params.robot_max_speed_mps,
        wheel_separation_m,
    )


class PaceState(Value):
    """The dog's motion in frame P: position (m), heading (rad), speed (m/s)."""

    _fields = ("x_m", "y_m", "yaw_rad", "speed_mps")
    __slots__ = _fields
    x_m: Final[float]
    y_m: Final[float]
    yaw_rad: Final[float]
    speed_mps: Final[float]

    def __init__(self, x_m: float, y_m: float, yaw_rad: float, speed_mps: float) -> None:
        self.x_m = x_m
        self.y_m = y_m
        self.yaw_rad = yaw_rad
        self.speed_mps = speed_mps


PACE_TURN_GAIN_PER_S: Final = 4.0
"""Heading rate per radian of bearing to the target (rad/s per rad), before the limit."""
PACE_TURN_FIRST_RAD: Final = 70.0 * math.pi / 180.0
"""Beyond this bearing to its target the dog stops and turns first, as the robot's
arc follower does (``robot_turn_in_place_deg``'s default)."""


def move_within_limits(
    pace: PaceState,
    target_x_m: float,
    target_y_m: float,
    limits: RobotLimits,
    dt_s: float,
) -> PaceState:
    """Move the dog toward a target in P as a differential-drive robot could.

    A unicycle: the heading turns toward the target at most at the turn rate
    the wheels allow at the current speed; the speed approaches the fastest
    from which it can still stop at the target (``sqrt(2 a d)``), capped at
    ``limits.speed_mps`` and scaled by ``cos`` of the bearing (zero beyond
    ``PACE_TURN_FIRST_RAD``), changing at most by ``limits.accel_mps2``. So
    speed, acceleration and turn rate stay within the robot's limits.
    """
    dx = target_x_m - pace.x_m
    dy = target_y_m - pace.y_m
    d = hypot(dx, dy)
    speed = pace.speed_mps
    yaw = pace.yaw_rad
    bearing = wrap_angle(atan2(dy, dx) - yaw) if d > 1e-6 else 0.0
    wanted = 0.0
    if d >= 0.02 and abs(bearing) < PACE_TURN_FIRST_RAD:
        wanted = min(limits.speed_mps, math.sqrt(2.0 * limits.accel_mps2 * d)) * math.cos(bearing)
    change = limits.accel_mps2 * dt_s
    new_speed = max(0.0, speed + max(-change, min(change, wanted - speed)))
    # The turn rate bound of the faster of the two speeds holds over the whole tick.
    limit = limits.turn_rate_rad_s(max(speed, new_speed))
    rate = max(-limit, min(limit, PACE_TURN_GAIN_PER_S * bearing))
    if dt_s > 0.0 and abs(rate * dt_s) > abs(bearing):
        rate = bearing / dt_s
    yaw = wrap_angle(yaw + rate * dt_s)
    speed = new_speed
    travel = speed * dt_s
    x = pace.x_m + math.cos(yaw) * travel
    y = pace.y_m + math.sin(yaw) * travel
    return PaceState(x, y, yaw, speed)


def choose_distract_goal(
    city: object,
    T_VP: Transform2,
    user_P_xy: tuple[float, float],
    center_P_xy: tuple[float, float],
    params: Params,
) -> DistractGoal:
    """The paper's figure 4.

    Take the vector from the physical user to the centre of the physical
    room, lay it at the user's virtual position (rotate it by ``T_VP``'s
    yaw). If a labelled potential goal lies within ``goal_snap_radius_m`` of
    its end and can be seen from the user, the nearest such object is the
    goal; otherwise the goal is the vector's end if the way is free, or the
    furthest point along it that does not intersect city geometry, kept
    ``goal_clearance_m`` away from it. Ray queries go to the city's mesh
    (trimesh), at the dog's height.
    """
    ux, uy = transform_point(T_VP, *user_P_xy)
    px = center_P_xy[0] - user_P_xy[0]
    py = center_P_xy[1] - user_P_xy[1]
    c = math.cos(T_VP.yaw_rad)
    s = math.sin(T_VP.yaw_rad)
    vx = c * px - s * py
    vy = s * px + c * py
    length = hypot(vx, vy)
    ex, ey = ux + vx, uy + vy
    snap = params.goal_snap_radius_m
    candidates = []
    for goal in city.goals:  # type: ignore[attr-defined]
        d = hypot(goal.x_m - ex, goal.y_m - ey)
        if d <= snap:
            candidates.append((d, goal))
    candidates.sort(key=lambda item: item[0])
    for _, goal in candidates:
        gx = goal.x_m - ux
        gy = goal.y_m - uy
        gd = hypot(gx, gy)
        if gd < 1e-6 or city.ray_free_distance(ux, uy, gx, gy, gd) >= gd - 0.3:  # type: ignore[attr-defined]
            return DistractGoal(float(goal.x_m), float(goal.y_m), "object", goal.name, goal.kind)
    if length < 1e-6:
        return DistractGoal(ux, uy, "free")
    free = city.ray_free_distance(ux, uy, vx, vy, length + params.goal_clearance_m)  # type: ignore[attr-defined]
    if free >= length + params.goal_clearance_m:
        return DistractGoal(ex, ey, "free")
    reach = max(0.0, min(length, free - params.goal_clearance_m))
    return DistractGoal(ux + vx * reach / length, uy + vy * reach / length, "blocked")


def move_dog(
    dog: DogState, target_x_m: float, target_y_m: float, params: Params, dt_s: float
) -> DogState:
    """Move toward the target within the dog's speed and acceleration limits."""
    dx = target_x_m - dog.x_m
    dy = target_y_m - dog.y_m
    d = hypot(dx, dy)
    accel = params.dog_accel_mps2
    # Fastest speed from which the dog can still stop at the target.
    wanted = min(params.dog_speed_mps, math.sqrt(2.0 * accel * d))
    if d < 0.02:
        wanted = 0.0
    change = accel * dt_s
    speed = dog.speed_mps + max(-change, min(change, wanted - dog.speed_mps))
    travel = min(speed * dt_s, d)
    if d > 1e-9:
        x = dog.x_m + dx / d * travel
        y = dog.y_m + dy / d * travel
        yaw = atan2(dy, dx) if travel > 1e-4 else dog.yaw_rad
    else:
        x, y, yaw = dog.x_m, dog.y_m, dog.yaw_rad
    return DogState(
        x,
        y,
        yaw,
        speed,
        dog.mode,
        dog.mode_since_s,
        target_x_m,
        target_y_m,
        dog.goal_name,
        dog.goal_kind,
    )


def held_to(
    point_xy: tuple[float, float], anchor_xy: tuple[float, float], gap_m: float
) -> tuple[float, float]:
    """``point_xy`` moved straight toward ``anchor_xy`` until it is at most ``gap_m``
    from it (unchanged when already that near; m, any one frame):
    :func:`~controller.core.frames.within_disc`."""
    return within_disc(point_xy[0], point_xy[1], anchor_xy[0], anchor_xy[1], gap_m)


def inward_of(robot_xy: tuple[float, float], user: Pose2, gap_m: float) -> tuple[float, float]:
    """Where a held dog is drawn near its user (m, frame P): ``gap_m`` from the robot
    straight toward the user's heading line (no farther than the line), so it is nearer
    the middle of the walker's view than the robot and a walker who passes it on the
    line's side passes the robot farther off (docs/guidance.md, "A dog held to its
    robot"). A robot behind the user, or on the line, has its dog drawn toward the user."""
    c = math.cos(user.yaw_rad)
    s = math.sin(user.yaw_rad)
    rx = robot_xy[0] - user.x_m
    ry = robot_xy[1] - user.y_m
    along = c * rx + s * ry
    lateral = -s * rx + c * ry
    if along > 0.0 and lateral != 0.0:
        k = math.copysign(min(gap_m, abs(lateral)), lateral)
        return robot_xy[0] + k * s, robot_xy[1] - k * c
    d = hypot(rx, ry)
    if d == 0.0:
        return robot_xy
    k = min(gap_m, d) / d
    return robot_xy[0] - k * rx, robot_xy[1] - k * ry


class DogMemory(Value):
    """The dog's own state beyond its pose in V (``ObjectState.memory``).

    ``pace``: its motion in P when paced within the robot's limits (``None``
    until then, or when not paced); ``goal_P``: the distract goal held in the
    room (``distract_goal_frame = "P"``), ``None`` otherwise.
    """

    _fields = ("pace", "goal_P")
    __slots__ = _fields
    pace: Final[PaceState | None]
    goal_P: Final[tuple[float, float] | None]

    def __init__(
        self,
        pace: PaceState | None = None,
        goal_P: tuple[float, float] | None = None,
    ) -> None:
        self.pace = pace
        self.goal_P = goal_P


NO_MEMORY: Final = DogMemory()


class Dog:
    """``ahg.objects`` ``dog``: the paper's leashed companion (section IV-C-1), with the
    guidance behaviours of docs/guidance.md.

    Mode logic: a new dog starts following; a following dog is sent to
    distract when a reset starts or guidance triggers (goal of figure 4, held
    in P or in V: ``distract_goal_frame``; held in P it is chosen again when a
    reset ends); a distracting dog follows again once it is at its goal (or
    gave up after ``DISTRACT_TIMEOUT_S``) and the user is safe. It follows
    ahead of the user (``pose_to_wheel_delay_s`` ahead, on the room-centre side
    with ``dog_side = "centre"``) and moves toward the mode's target within its
    own limits in V, or within the robot's in P
    (``companion_within_robot_limits``).
    """

    leashed = True

    def update(self, ctx: ObjectInput, state: ObjectState | None) -> ObjectUpdate:
        dog, tx, ty, events = self._mode(ctx, state)
        dog, lead = self._move(ctx, dog, tx, ty)
        return ObjectUpdate(dog, events, dog.mode == DISTRACT, True, lead)

    @staticmethod
    def _follow(ctx: ObjectInput, predicted: bool) -> tuple[float, float]:
        """The follow target in V."""
        params = ctx.params
        user = ctx.user_P
        delay = params.pose_to_wheel_delay_s
        if predicted and params.drive_feedforward and delay > 0.0:
            vx, vy = ctx.user_velocity_mps
            user = Pose2(user.x_m + vx * delay, user.y_m + vy * delay, user.yaw_rad)
        side = None
        if params.dog_side == "centre":
            side = centre_side_m(user, ctx.room.center_xy, params.dog_side_offset_m)
        return follow_target(transform_pose(ctx.T_VP, user), params, side)

    @staticmethod
    def _goal(ctx: ObjectInput) -> tuple[DistractGoal, DogMemory]:
        """Figure 4's goal for the user's pose now, and the memory holding it."""
        goal = choose_distract_goal(
            ctx.city, ctx.T_VP, ctx.user_P.xy, ctx.room.center_xy, ctx.params
        )
        held = None
        if ctx.params.distract_goal_frame == "P":
            held = transform_point_inverse(ctx.T_VP, goal.x_m, goal.y_m)
        return goal, DogMemory(None, held)

    def _mode(
        self, ctx: ObjectInput, dog: ObjectState | None
    ) -> tuple[ObjectState, float, float, tuple[Event, ...]]:
        t_s = ctx.t_s
        if dog is None:
            fx, fy = self._follow(ctx, False)
            yaw = ctx.user_V.yaw_rad
            return ObjectState(fx, fy, yaw, 0.0, FOLLOW, t_s, fx, fy), fx, fy, ()
        memory: DogMemory = dog.memory if isinstance(dog.memory, DogMemory) else NO_MEMORY
        if dog.mode == FOLLOW:
            if ctx.reset_started or ctx.guidance_wanted:
                goal, held = self._goal(ctx)
                dog = ObjectState(
                    dog.x_m,
                    dog.y_m,
                    dog.yaw_rad,
                    dog.speed_mps,
                    DISTRACT,
                    t_s,
                    goal.x_m,
                    goal.y_m,
                    goal.name,
                    goal.kind,
                    DogMemory(memory.pace, held.goal_P),
                )
                data = {
                    "mode": DISTRACT,
                    "reason": "reset" if ctx.reset_started else "guidance",
                    "goal_x_m": goal.x_m,
                    "goal_y_m": goal.y_m,
                    "goal": goal.name,
                    "goal_kind": goal.kind,
                    "how": goal.how,
                }
                events: tuple[Event, ...] = (Event(EV_DOG_MODE, t_s, data),)
                if not ctx.reset_started:
                    events = (
                        *events,
                        Event(
                            EV_GUIDANCE, t_s, {"distance_to_boundary_m": ctx.distance_to_boundary_m}
                        ),
                    )
                return dog, goal.x_m, goal.y_m, events
            if ctx.moving:
                fx, fy = self._follow(ctx, True)
                return dog, fx, fy, ()
            return dog, dog.target_x_m, dog.target_y_m, ()
        if ctx.reset_ended and memory.goal_P is not None:
            # Held in P, the goal is where the user now faces; figure 4 again from the new
            # pose makes it a free (or labelled) place of the city as the user sees it now.
            goal, held = self._goal(ctx)
            memory = DogMemory(memory.pace, held.goal_P)
            dog = dog._replace(goal_name=goal.name, goal_kind=goal.kind, memory=memory)
        # Distracting: back to follow once at the goal (or given up) and the user is safe.
        lx, ly = dog.x_m, dog.y_m
        if memory.pace is not None and ctx.params.companion_drawn_inward_m > 0.0:
            # The dog that leads, which may not be where it was drawn (inward_of).
            lx, ly = transform_point(ctx.T_VP, memory.pace.x_m, memory.pace.y_m)
        arrived = hypot(dog.target_x_m - lx, dog.target_y_m - ly) < ARRIVE_M
        if (
            not ctx.resetting
            and not ctx.guidance_wanted
            and (arrived or t_s - dog.mode_since_s > DISTRACT_TIMEOUT_S)
        ):
            fx, fy = self._follow(ctx, True)
            event = Event(EV_DOG_MODE, t_s, {"mode": FOLLOW, "reason": "safe"})
            dog = ObjectState(
                dog.x_m,
                dog.y_m,
                dog.yaw_rad,
                dog.speed_mps,
                FOLLOW,
                t_s,
                fx,
                fy,
                memory=DogMemory(memory.pace, None),
            )
            return dog, fx, fy, (event,)
        if memory.goal_P is not None:
            tx, ty = transform_point(ctx.T_VP, *memory.goal_P)
            return dog, tx, ty, ()
        return dog, dog.target_x_m, dog.target_y_m, ()

    @staticmethod
    def _move(
        ctx: ObjectInput, dog: ObjectState, tx: float, ty: float
    ) -> tuple[ObjectState, tuple[float, float] | None]:
        """Move toward the target (V): in V at the dog's own limits, or planned in P
        within the robot's and mapped into V through the current ``T_VP``, so
        ``r* = T_VP^-1 dog_V`` moves only as the robot can.

        Returns the dog as drawn and, when the robot is sent elsewhere, where (V):
        paced and held within ``companion_robot_gap_m`` of the tracked robot, the dog
        leads the robot; while its user is within ``companion_drawn_inward_m`` of the
        robot it is drawn :func:`inward_of` the robot instead, and the robot is still
        sent to the paced dog."""
        params = ctx.params
        memory: DogMemory = dog.memory if isinstance(dog.memory, DogMemory) else NO_MEMORY
        T = ctx.T_VP
        gap = params.companion_robot_gap_m
        robot = ctx.robot_xy if gap > 0.0 else None
        if not params.companion_within_robot_limits:
            moved = move_dog(dog, tx, ty, params, ctx.dt_s)
            if robot is not None:
                px, py = held_to(transform_point_inverse(T, moved.x_m, moved.y_m), robot, gap)
                hx, hy = transform_point(T, px, py)
                moved = moved._replace(x_m=hx, y_m=hy)
            return moved._replace(memory=DogMemory(None, memory.goal_P)), None
        pace = memory.pace
        if pace is None:
            px, py = transform_point_inverse(T, dog.x_m, dog.y_m)
            pace = PaceState(px, py, wrap_angle(dog.yaw_rad - T.yaw_rad), dog.speed_mps)
        ptx, pty = transform_point_inverse(T, tx, ty)
        limits = robot_limits(params, ctx.wheel_separation_m)
        pace = move_within_limits(pace, ptx, pty, limits, ctx.dt_s)
        lead: tuple[float, float] | None = None
        dx = pace.x_m
        dy = pace.y_m
        if robot is not None:
            px, py = held_to((pace.x_m, pace.y_m), robot, gap)
            pace = PaceState(px, py, pace.yaw_rad, pace.speed_mps)
            dx, dy = px, py
            user = ctx.user_P
            if hypot(robot[0] - user.x_m, robot[1] - user.y_m) < params.companion_drawn_inward_m:
                dx, dy = inward_of(robot, user, gap)
                lead = transform_point(T, px, py)
        x, y = transform_point(T, dx, dy)
        return ObjectState(
            x,
            y,
            wrap_angle(pace.yaw_rad + T.yaw_rad),
            pace.speed_mps,
            dog.mode,
            dog.mode_since_s,
            tx,
            ty,
            dog.goal_name,
            dog.goal_kind,
            DogMemory(pace, memory.goal_P),
        ), lead
