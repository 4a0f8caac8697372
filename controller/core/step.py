"""The one guidance step shared by the live loop and the simulator.

``step(state, inputs, params, dt_s) -> (state, outputs)`` is pure: it reads
its arguments, returns new values and does no I/O. The live loop calls it at
90 Hz against wall-clock deadlines; the simulator calls it with a virtual
clock as fast as it can. One tick is a pipeline of stages
(docs/architecture.md, "One tick"), assembled from the registries by the
names in ``Params`` (:mod:`controller.core.registry`):

1. redirector (``params.redirector``) injects rotation into ``T_VP``; the
   reset trigger (boundary, manual, or another user too close) and the
   resetter (``params.resetter``); BiP events;
2. object of interest (``params.object_of_interest``: the dog follows, or is
   sent to distract when a reset starts or guidance triggers; a prop holds
   its place);
3. proxy placement: ``r* = T_VP^-1 o_V``, clamped into leash reach (leashed
   objects), off every user's feet, clear of other robots, out of the strip
   every walker sweeps in the next moment (:mod:`controller.core.clearance`),
   inside the room;
4. robot model (``params.robot``): the drive's wheel speeds toward that goal,
   then the supervisors (evasion of every user and robot that could meet it,
   :func:`controller.core.drive.evade`; room margin; other users and robots);
5. leash: tension and the force on the user's hand.

Stages 2-5 run in the ``haptics`` condition; in ``none`` (the paper's
control) there is no object and the robot is held stopped.

Several users share one room through :func:`step_agents`: each agent (a
user with their own ``T_VP``, object and robot) runs the same pipeline and
sees the others' tracked positions (:class:`Others`) from this tick's
inputs.

Tracking that is missing, stale or non-finite freezes the redirection (no
injection, no reset detection) and stops the robot; so does a robot pose
that is stale, and so does the e-stop. A stop never waits for the
acceleration limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Final, NamedTuple

from controller.core import registry, resets
from controller.core.clearance import (
    Corridor,
    GoalLimits,
    Walker,
    clear_of_walkers,
    corridor_velocity,
)
from controller.core.companion import DISTRACT, FOLLOW_MOVE_MPS
from controller.core.drive import (
    STOP,
    DriveCommand,
    DriveState,
    Mover,
    Tether,
    evade,
    keep_clear,
    keep_inside,
)
from controller.core.events import EV_BIP, EV_ERROR, EV_RESET_END, EV_RESET_START, Event
from controller.core.frames import (
    Pose2,
    Transform2,
    rotate_about,
    transform_point,
    transform_point_inverse,
    transform_pose,
    wrap_angle,
)
from controller.core.leash import SLACK, LeashForce, leash_force, max_stretch_m
from controller.core.mathfns import hypot, isfinite
from controller.core.params import Params
from controller.core.proxy import behind_own_user, keep_apart, leash_reach_m, robot_target
from controller.core.redirection import INJECT_NONE
from controller.core.room import Room
from controller.core.stages import (
    NO_XY,
    ObjectInput,
    ObjectOfInterest,
    ObjectState,
    RedirectInput,
    Redirector,
    ResetInput,
    Resetter,
    RobotModel,
)
from controller.core.trigger import TriggerState, frozen, update_trigger
from controller.core.values import Value
from controller.core.walls import boundary_reset_wanted

__all__ = [
    "INJECT_RESET",
    "NO_OTHERS",
    "Inputs",
    "Others",
    "Outputs",
    "Pipeline",
    "State",
    "World",
    "initial_state",
    "pipeline",
    "step",
    "step_agents",
]

DEG: Final = math.pi / 180.0
INJECT_RESET: Final = 3
LINE_OF_SIGHT_MARGIN_M: Final = 0.05
"""Clearance the straight robot-goal line must keep in a non-convex room."""
USER_RADIUS_M: Final = 0.25
"""A standing adult's footprint as a circle (shoulder width ~0.45 m, so ~0.25 m
radius): a robot keeps its body this far plus its own radius from another user."""

NO_EVENTS: tuple[Event, ...] = ()


@dataclass(frozen=True, slots=True)
class World:
    """What the session takes place in: the physical room, the city and the robot's
    effective wheel separation (m; ``controller.core.wheels`` documents the ELEGOO figure)."""

    room: Room
    city: object | None = None
    wheel_separation_m: float = 0.19


class Inputs(Value):
    """One tick's inputs, all in frame P.

    ``hmd`` is the user's tracked head pose projected on the floor (``None``
    before tracking starts); ``tracking_ok`` is False when the edge found the
    tracking stale (older than ``Params.tracking_timeout_s``).
    ``reset_requested`` asks for a manual reset (console or ``cmd/reset``).
    ``leash`` is the tracked leash handle (``None``: assume the hand is at the
    head); ``robot`` the tracked robot, ``robot_ok`` False when that pose is
    stale; ``estop`` is the latched e-stop.
    """

    _fields = (
        "t_s",
        "hmd",
        "tracking_ok",
        "reset_requested",
        "leash",
        "robot",
        "robot_ok",
        "estop",
    )
    __slots__ = _fields
    t_s: Final[float]
    hmd: Final[Pose2 | None]
    tracking_ok: Final[bool]
    reset_requested: Final[bool]
    leash: Final[Pose2 | None]
    robot: Final[Pose2 | None]
    robot_ok: Final[bool]
    estop: Final[bool]

    def __init__(
        self,
        t_s: float,
        hmd: Pose2 | None,
        tracking_ok: bool = True,
        reset_requested: bool = False,
        leash: Pose2 | None = None,
        robot: Pose2 | None = None,
        robot_ok: bool = True,
        estop: bool = False,
    ) -> None:
        self.t_s = t_s
        self.hmd = hmd
        self.tracking_ok = tracking_ok
        self.reset_requested = reset_requested
        self.leash = leash
        self.robot = robot
        self.robot_ok = robot_ok
        self.estop = estop


IDENTITY_T: Final = Transform2()
DRIVE_START: Final = DriveState()
TRIGGER_START: Final = TriggerState()
"""A fresh :class:`State`'s ``T_VP``, ``drive`` and ``trigger`` (shared: values are immutable)."""


class State(Value):
    """Everything the step remembers between ticks, for one agent.

    ``redirect_memory`` is the redirector's own state (S2C: its smoothed rate);
    ``dog`` the object of interest in V (the dog, or a prop); ``user_id`` names
    the agent (``u1`` for a single user: today's MQTT topics); ``trigger`` the
    guidance trigger's memory and the user's filtered walking velocity
    (:mod:`controller.core.trigger`); ``robot_P`` the last fresh tracked robot
    pose and ``robot_vxy`` the robot's velocity filtered from it (m/s, frame P:
    what the drive's evasion predicts another robot with, dragged or driven).
    """

    _fields = (
        "world",
        "t_s",
        "T_VP",
        "user_P",
        "redirect_memory",
        "reset",
        "dog",
        "drive",
        "user_id",
        "trigger",
        "robot_P",
        "robot_vxy",
    )
    __slots__ = _fields
    world: Final[World]
    t_s: Final[float]
    T_VP: Final[Transform2]
    user_P: Final[Pose2 | None]
    redirect_memory: Final[Any]
    reset: Final[resets.ResetState | None]
    dog: Final[ObjectState | None]
    drive: Final[DriveState]
    user_id: Final[str]
    trigger: Final[TriggerState]
    robot_P: Final[Pose2 | None]
    robot_vxy: Final[tuple[float, float]]

    def __init__(
        self,
        world: World,
        t_s: float = 0.0,
        T_VP: Transform2 = IDENTITY_T,
        user_P: Pose2 | None = None,
        redirect_memory: Any = None,
        reset: resets.ResetState | None = None,
        dog: ObjectState | None = None,
        drive: DriveState = DRIVE_START,
        user_id: str = "u1",
        trigger: TriggerState = TRIGGER_START,
        robot_P: Pose2 | None = None,
        robot_vxy: tuple[float, float] = (0.0, 0.0),
    ) -> None:
        self.world = world
        self.t_s = t_s
        self.T_VP = T_VP
        self.user_P = user_P
        self.redirect_memory = redirect_memory
        self.reset = reset
        self.dog = dog
        self.drive = drive
        self.user_id = user_id
        self.trigger = trigger
        self.robot_P = robot_P
        self.robot_vxy = robot_vxy


ROBOT_VELOCITY_TAU_S: Final = 0.1
"""Time constant of the low-pass on the tracked robot's velocity: 2 mm tracker noise
per 90 Hz tick is 0.18 m/s differentiated, about 0.04 m/s after it."""
ROBOT_JUMP_M: Final = 0.25
"""A tracked robot that moved farther than this in one tick jumped (tracking lost and
found): its velocity estimate restarts at zero."""


class Others(NamedTuple):
    """The rest of the room as one agent sees it this tick (frame P).

    ``users_xy``: the other users' tracked positions; ``users_vxy`` the
    velocities their corridors are swept at (m/s, the same order,
    :func:`controller.core.clearance.corridor_velocity`; empty: unknown, taken
    as standing); ``robots_xy`` the other robots' tracked positions;
    ``users_walk_vxy`` and ``robots_vxy`` the users' filtered walking velocities
    and the robots' tracked velocities (m/s, the orders of ``users_xy`` and
    ``robots_xy``; empty: unknown, taken as standing), which the drive's evasion
    predicts them with. Empty for a single user.
    """

    users_xy: tuple[tuple[float, float], ...] = NO_XY
    robots_xy: tuple[tuple[float, float], ...] = NO_XY
    users_vxy: tuple[tuple[float, float], ...] = NO_XY
    users_walk_vxy: tuple[tuple[float, float], ...] = NO_XY
    robots_vxy: tuple[tuple[float, float], ...] = NO_XY


NO_OTHERS: Final = Others()


class Pipeline(NamedTuple):
    """The stages one agent's tick runs, resolved from the registries."""

    redirector: Redirector
    resetter: Resetter
    object_of_interest: ObjectOfInterest
    robot: RobotModel


_PIPELINES: dict[tuple[str, str, str, str], Pipeline] = {}
_LAST: list[tuple[Params, Pipeline]] = []
"""The last ``(params, pipeline)`` pair: the same ``Params`` object tick after tick
(it is frozen) skips building the key."""


def pipeline(params: Params) -> Pipeline:
    """The stages ``params`` names (cached: a lookup per tick)."""
    if _LAST and _LAST[0][0] is params:
        return _LAST[0][1]
    key = (params.redirector, params.resetter, params.object_of_interest, params.robot)
    found = _PIPELINES.get(key)
    if found is None:
        found = Pipeline(
            registry.redirectors.get(key[0]),
            registry.resetters.get(key[1]),
            registry.objects.get(key[2]),
            registry.robots.get(key[3]),
        )
        _PIPELINES[key] = found
    _LAST[:] = [(params, found)]
    return found


class Outputs(Value):
    """One tick's results.

    ``injected_rad`` is the rotation added to ``T_VP`` this tick and
    ``inject_kind`` what produced it (``redirection.INJECT_*`` or
    :data:`INJECT_RESET`); ``distance_to_boundary_m`` is the user's signed
    distance to the nearest wall or obstacle (``nan`` without tracking).
    ``r_star_xy`` is the RC target, ``robot_goal_xy`` the clamped goal the
    robot drives to and ``rc_error_m`` the robot's distance from ``r*``
    (frame P; ``None``/``nan`` when there is no dog or no robot pose);
    ``drive`` the wheel speeds to send; ``guidance_active`` whether the
    object is guiding (the dog distracting); ``user_id`` the agent.
    """

    _fields = (
        "t_s",
        "T_VP",
        "user_P",
        "user_V",
        "injected_rad",
        "inject_kind",
        "distance_to_boundary_m",
        "reset",
        "s2c_target_xy",
        "events",
        "dog",
        "r_star_xy",
        "robot_goal_xy",
        "rc_error_m",
        "drive",
        "leash",
        "guidance_active",
        "user_id",
    )
    __slots__ = _fields
    t_s: Final[float]
    T_VP: Final[Transform2]
    user_P: Final[Pose2 | None]
    user_V: Final[Pose2 | None]
    injected_rad: Final[float]
    inject_kind: Final[int]
    distance_to_boundary_m: Final[float]
    reset: Final[resets.ResetState | None]
    s2c_target_xy: Final[tuple[float, float] | None]
    events: Final[tuple[Event, ...]]
    dog: Final[ObjectState | None]
    r_star_xy: Final[tuple[float, float] | None]
    robot_goal_xy: Final[tuple[float, float] | None]
    rc_error_m: Final[float]
    drive: Final[DriveCommand]
    leash: Final[LeashForce]
    guidance_active: Final[bool]
    user_id: Final[str]

    def __init__(
        self,
        t_s: float,
        T_VP: Transform2,
        user_P: Pose2 | None,
        user_V: Pose2 | None,
        injected_rad: float,
        inject_kind: int,
        distance_to_boundary_m: float,
        reset: resets.ResetState | None,
        s2c_target_xy: tuple[float, float] | None,
        events: tuple[Event, ...],
        dog: ObjectState | None = None,
        r_star_xy: tuple[float, float] | None = None,
        robot_goal_xy: tuple[float, float] | None = None,
        rc_error_m: float = math.nan,
        drive: DriveCommand = STOP,
        leash: LeashForce = SLACK,
        guidance_active: bool = False,
        user_id: str = "u1",
    ) -> None:
        self.t_s = t_s
        self.T_VP = T_VP
        self.user_P = user_P
        self.user_V = user_V
        self.injected_rad = injected_rad
        self.inject_kind = inject_kind
        self.distance_to_boundary_m = distance_to_boundary_m
        self.reset = reset
        self.s2c_target_xy = s2c_target_xy
        self.events = events
        self.dog = dog
        self.r_star_xy = r_star_xy
        self.robot_goal_xy = robot_goal_xy
        self.rc_error_m = rc_error_m
        self.drive = drive
        self.leash = leash
        self.guidance_active = guidance_active
        self.user_id = user_id


def initial_state(world: World, T_VP: Transform2 | None = None, user_id: str = "u1") -> State:
    """A fresh state; ``T_VP`` places the physical room in the city."""
    return State(
        world=world, T_VP=T_VP if T_VP is not None else Transform2.identity(), user_id=user_id
    )


def _finite_pose(pose: Pose2) -> bool:
    return isfinite(pose.x_m) and isfinite(pose.y_m) and isfinite(pose.yaw_rad)


def _approaching_user(
    x: float, y: float, yaw: float, others_xy: tuple[tuple[float, float], ...], limit_m: float
) -> tuple[float, float] | None:
    """The nearest other user within ``limit_m`` that this user is heading toward."""
    best = None
    best_d = limit_m
    c = math.cos(yaw)
    s = math.sin(yaw)
    for ox, oy in others_xy:
        dx = ox - x
        dy = oy - y
        d = hypot(dx, dy)
        if d < best_d and c * dx + s * dy > 0.0:
            best, best_d = (ox, oy), d
    return best


def step(
    state: State, inputs: Inputs, params: Params, dt_s: float, others: Others = NO_OTHERS
) -> tuple[State, Outputs]:
    """Advance one agent by one tick of ``dt_s`` seconds. Pure.

    ``others`` is the rest of the room (other users and robots, frame P);
    :func:`step_agents` fills it for several agents.
    """
    t_s = inputs.t_s
    user = inputs.hmd
    T = state.T_VP
    uid = state.user_id
    events: tuple[Event, ...] = NO_EVENTS
    if user is not None and not _finite_pose(user):
        events = (Event(EV_ERROR, t_s, {"source": "tracking/hmd", "problem": "non-finite pose"}),)
        user = None
    if user is None or not inputs.tracking_ok:
        new_state = State(
            state.world,
            t_s,
            T,
            None,
            None,
            state.reset,
            state.dog,
            DriveState(True, 0.0, 0.0, state.drive.bias),
            uid,
            frozen(state.trigger),
            state.robot_P,
            state.robot_vxy,
        )
        return new_state, Outputs(
            t_s,
            T,
            user,
            None,
            0.0,
            INJECT_NONE,
            math.nan,
            state.reset,
            None,
            events,
            state.dog,
            user_id=uid,
        )
    if not (dt_s > 0.0 and isfinite(dt_s)):
        dt_s = 0.0

    stages = pipeline(params)
    room = state.world.room
    x = user.x_m
    y = user.y_m
    yaw = user.yaw_rad
    signed = room.signed_distance(x, y)
    haptics = params.condition == "haptics" and state.world.city is not None
    guidance_wanted = False
    reset = state.reset
    reset_started = False
    # The walking velocity and the time-to-boundary trigger (docs/guidance.md).
    time_trigger = haptics and params.guidance_trigger == "time"
    trigger = update_trigger(
        state.trigger, room.signed_distance, x, y, dt_s, params, signed, time_trigger
    )
    if reset is None:
        cause = "manual" if inputs.reset_requested else ""
        away = None
        if time_trigger:
            guidance_wanted = trigger.active
        if signed < max(params.reset_buffer_m, params.guidance_trigger_distance_m):
            wx, wy, _ = room.nearest_wall_point(x, y)
            if not cause and boundary_reset_wanted(
                params.reset_check, room, params.reset_buffer_m, signed, x, y, yaw, wx, wy
            ):
                cause = "boundary"
            if params.guidance_trigger == "distance":
                guidance_wanted = haptics and resets.wants_reset(
                    signed, x, y, yaw, wx, wy, params.guidance_trigger_distance_m
                )
        if not cause and others.users_xy:
            away = _approaching_user(x, y, yaw, others.users_xy, params.user_collision_distance_m)
            if away is not None:
                cause = "user"
        if cause:
            reset_started = True
            reset = stages.resetter.start(
                ResetInput(
                    params,
                    room,
                    t_s,
                    x,
                    y,
                    yaw,
                    yaw + T.yaw_rad,
                    cause,
                    away,
                    others.users_xy,
                )
            )
            ux, uy = transform_point(T, x, y)
            place = {
                "x_m": x,
                "y_m": y,
                "virtual_x_m": ux,
                "virtual_y_m": uy,
                "kind": reset.kind,
                "manual": reset.manual,
                "cause": cause,
                "target_yaw_rad": reset.target_yaw_rad,
                "user": uid,
            }
            events = (*events, Event(EV_RESET_START, t_s, place), Event(EV_BIP, t_s, place))

    target_xy: tuple[float, float] | None = None
    memory = state.redirect_memory
    if reset is not None:
        tolerance = params.reset_end_tolerance_deg * DEG
        reset = resets.advance(reset, yaw)
        resetter = stages.resetter
        desired_phi = reset.virtual_yaw0_rad + resetter.virtual_turn(reset, tolerance) - yaw
        injected = wrap_angle(desired_phi - T.yaw_rad)
        kind = INJECT_RESET
        memory = None
        if resetter.is_done(reset, yaw, tolerance):
            events = (
                *events,
                Event(
                    EV_RESET_END,
                    t_s,
                    {
                        "duration_s": t_s - reset.started_t_s,
                        "kind": reset.kind,
                        "turned_rad": reset.progress_rad,
                        "user": uid,
                    },
                ),
            )
            reset = None
    else:
        previous = state.user_P
        if previous is None or dt_s == 0.0:
            moved = 0.0
            turned = 0.0
        else:
            moved = hypot(x - previous.x_m, y - previous.y_m)
            turned = wrap_angle(yaw - previous.yaw_rad)
        decision = stages.redirector.redirect(
            RedirectInput(
                params,
                room,
                t_s,
                x,
                y,
                yaw,
                moved,
                turned,
                dt_s,
                others.users_xy,
                # The dog distracted in the previous tick (paper IV-B: stronger redirection).
                state.dog is not None and state.dog.mode == DISTRACT,
            ),
            memory,
        )
        injected = decision.delta_rad
        kind = decision.kind
        memory = decision.memory
        target_xy = decision.target_xy
        gain = decision.translation_gain
        if gain != 0.0 and previous is not None and moved > 0.0:
            # Translation gain: V shifts by gain times this tick's virtual step.
            c = math.cos(T.yaw_rad)
            s = math.sin(T.yaw_rad)
            dx = x - previous.x_m
            dy = y - previous.y_m
            T = Transform2(
                T.yaw_rad, T.x_m + gain * (c * dx - s * dy), T.y_m + gain * (s * dx + c * dy)
            )
    if injected != 0.0:
        ux, uy = transform_point(T, x, y)
        T = rotate_about(T, injected, ux, uy)
    user_V = transform_pose(T, user)

    dog = state.dog
    drive_state = state.drive
    command = STOP
    leash = SLACK
    r_star: tuple[float, float] | None = None
    goal_xy: tuple[float, float] | None = None
    rc_error = math.nan
    guiding = False
    if haptics:
        previous = state.user_P
        moving = (
            previous is not None
            and dt_s > 0.0
            and hypot(x - previous.x_m, y - previous.y_m) > FOLLOW_MOVE_MPS * dt_s
        )
        obj = stages.object_of_interest
        robot = inputs.robot
        if robot is not None and not (inputs.robot_ok and _finite_pose(robot)):
            robot = None
        update = obj.update(
            ObjectInput(
                params,
                room,
                state.world.city,
                t_s,
                dt_s,
                user,
                user_V,
                T,
                moving,
                reset_started,
                reset is not None,
                guidance_wanted,
                signed,
                state.reset is not None and reset is None,
                (trigger.vx_mps, trigger.vy_mps),
                state.world.wheel_separation_m,
                None if robot is None else (robot.x_m, robot.y_m),
            ),
            dog,
        )
        dog = update.state
        guiding = update.guiding
        if update.events:
            events = (*events, *update.events)
        hand = inputs.leash
        if hand is None or not _finite_pose(hand):
            hand = user
        leashed = obj.leashed
        # The robot is sent where the object leads, which may not be where it is drawn.
        lead_x, lead_y = (dog.x_m, dog.y_m) if update.lead_xy is None else update.lead_xy
        rc_now = math.nan
        if robot is not None:
            sx, sy = transform_point_inverse(T, lead_x, lead_y)
            rc_now = hypot(robot.x_m - sx, robot.y_m - sy)
        walking = hypot(trigger.vx_mps, trigger.vy_mps) >= params.movement_threshold_mps
        target = robot_target(
            T,
            lead_x,
            lead_y,
            (hand.x_m, hand.y_m),
            (user.x_m, user.y_m),
            room,
            params,
            leashed,
            # The tug cone follows a walking user (not one turning in place in a reset).
            user.yaw_rad if walking and reset is None else None,
            rc_now,
        )
        r_star = target.r_star_xy
        goal_xy = target.goal_xy
        robot_model = stages.robot
        clearance = 2.0 * robot_model.radius_m + params.robot_clearance_m
        if others.users_xy or others.robots_xy:
            if leashed:
                goal_xy = behind_own_user(
                    goal_xy, user.xy, others.users_xy, params.robot_other_user_side_m
                )
            goal_xy = keep_apart(
                goal_xy,
                others.users_xy,
                params.robot_other_user_distance_m,
                others.robots_xy,
                clearance,
                room,
                params.robot_room_margin_m,
                (user.x_m, user.y_m),
                params.robot_min_user_distance_m,
            )
        # Out of every walker's way, its own user's too (controller/core/clearance.py).
        goal_xy = clear_of_walkers(
            goal_xy,
            (robot.x_m, robot.y_m) if robot is not None else None,
            _robot_velocity(robot, drive_state),
            _walkers(user, trigger, reset, others, params.movement_threshold_mps),
            Corridor(
                robot_model.radius_m + USER_RADIUS_M + params.robot_walker_gap_m,
                params.robot_walker_horizon_s,
                params.movement_threshold_mps,
            ),
            GoalLimits(
                room,
                params.robot_room_margin_m,
                (hand.x_m, hand.y_m) if leashed else None,
                leash_reach_m(params, rc_now),
            ),
        )
        drive_goal: tuple[float, float] | None = goal_xy if update.present else None
        if (
            drive_goal is not None
            and robot is not None
            and not room.convex
            and not room.segment_clear(
                robot.x_m, robot.y_m, drive_goal[0], drive_goal[1], LINE_OF_SIGHT_MARGIN_M
            )
        ):
            # The straight way to the goal leaves the room (a reflex corner): go by the centre.
            drive_goal = room.center_xy
        separation = state.world.wheel_separation_m
        drive_state, command = robot_model.drive(
            drive_state, robot, None if inputs.estop else drive_goal, params, separation, dt_s
        )
        robot_P, robot_vxy = _robot_motion(state, robot, dt_s)
        if robot is not None and not inputs.estop:
            # Out of the way of every body it could meet in the next moment
            # (controller/core/drive.py, evade); the room supervisor still has the last word.
            evaded = evade(
                command,
                robot,
                0.5 * (state.drive.sent_left_mps + state.drive.sent_right_mps),
                _movers(user, trigger, others, robot_model.radius_m, clearance),
                params.robot_evade_horizon_s,
                params.robot_max_speed_mps,
                params.robot_max_accel_mps2,
                separation,
                Tether(
                    hand.x_m,
                    hand.y_m,
                    trigger.vx_mps,
                    trigger.vy_mps,
                    max_stretch_m(
                        params.leash_slack_m,
                        params.leash_stiffness_n_per_m,
                        params.leash_max_tension_n,
                    ),
                )
                if leashed and params.robot_evade_leash
                else None,
            )
            if evaded is not command:
                command = evaded
                drive_state = drive_state._replace(
                    left_mps=evaded.left_mps,
                    right_mps=evaded.right_mps,
                    sent_left_mps=evaded.left_mps,
                    sent_right_mps=evaded.right_mps,
                )
        if robot is not None:
            command = keep_inside(
                command,
                robot,
                room.signed_distance,
                0.5 * params.robot_room_margin_m,
                separation,
            )
            if others.users_xy or others.robots_xy:
                # In a shared room every user's body is kept clear, its own user's
                # too (a single user's robot is kept off their feet by its goal alone).
                command = keep_clear(
                    command,
                    robot,
                    ((user.x_m, user.y_m), *others.users_xy),
                    robot_model.radius_m + USER_RADIUS_M,
                    others.robots_xy,
                    clearance,
                )
            rc_error = hypot(robot.x_m - r_star[0], robot.y_m - r_star[1])
            if leashed:
                leash = leash_force(
                    hand.x_m,
                    hand.y_m,
                    robot.x_m,
                    robot.y_m,
                    params.leash_slack_m,
                    params.leash_stiffness_n_per_m,
                    params.leash_max_tension_n,
                )
    else:
        dog = None
        drive_state = DriveState(True, 0.0, 0.0, drive_state.bias)
        robot_P, robot_vxy = _robot_motion(state, inputs.robot if inputs.robot_ok else None, dt_s)
    new_state = State(
        state.world,
        t_s,
        T,
        user,
        memory,
        reset,
        dog,
        drive_state,
        uid,
        trigger,
        robot_P,
        robot_vxy,
    )
    return new_state, Outputs(
        t_s,
        T,
        user,
        user_V,
        injected,
        kind,
        signed,
        reset,
        target_xy,
        events,
        dog,
        r_star,
        goal_xy,
        rc_error,
        command,
        leash,
        guiding,
        uid,
    )


def step_agents(
    states: tuple[State, ...], inputs: tuple[Inputs, ...], params: Params, dt_s: float
) -> tuple[tuple[State, ...], tuple[Outputs, ...]]:
    """Advance several agents sharing one room by one tick. Pure.

    ``inputs[i]`` are agent ``i``'s tracking inputs; each agent sees the others'
    tracked user and robot positions of this tick (untracked or non-finite
    ones are left out). One agent is exactly :func:`step` with no others.
    """
    if len(states) != len(inputs):
        raise ValueError(f"{len(states)} agent states but {len(inputs)} inputs")
    if len(states) == 1:
        new, out = step(states[0], inputs[0], params, dt_s)
        return (new,), (out,)
    users = [_xy(i.hmd if i.tracking_ok else None) for i in inputs]
    robots = [_xy(i.robot if i.robot_ok else None) for i in inputs]
    # The velocities each user's corridor is swept at (controller/core/clearance.py),
    # from the walking velocity their trigger estimated last tick.
    velocities = [
        _corridor_velocity(s.trigger, i.hmd, s.reset, params.movement_threshold_mps)
        for s, i in zip(states, inputs, strict=True)
    ]
    walking = [(s.trigger.vx_mps, s.trigger.vy_mps) for s in states]
    robot_vxy = [s.robot_vxy for s in states]
    new_states = []
    outputs = []
    for k, (state, inp) in enumerate(zip(states, inputs, strict=True)):
        others = Others(
            tuple(u for j, u in enumerate(users) if j != k and u is not None),
            tuple(r for j, r in enumerate(robots) if j != k and r is not None),
            tuple(v for j, v in enumerate(velocities) if j != k and users[j] is not None),
            tuple(v for j, v in enumerate(walking) if j != k and users[j] is not None),
            tuple(v for j, v in enumerate(robot_vxy) if j != k and robots[j] is not None),
        )
        new, out = step(state, inp, params, dt_s, others)
        new_states.append(new)
        outputs.append(out)
    return tuple(new_states), tuple(outputs)


def _robot_motion(
    state: State, robot: Pose2 | None, dt_s: float
) -> tuple[Pose2 | None, tuple[float, float]]:
    """The tracked robot pose to remember and its velocity (m/s, frame P), low-passed
    with :data:`ROBOT_VELOCITY_TAU_S`; zero without a previous pose, after a jump or
    a tick of no time, and ``(None, 0)`` without a fresh pose."""
    if robot is None or not _finite_pose(robot):
        return None, (0.0, 0.0)
    previous = state.robot_P
    if previous is None or not dt_s > 0.0:
        return robot, (0.0, 0.0)
    dx = robot.x_m - previous.x_m
    dy = robot.y_m - previous.y_m
    if hypot(dx, dy) > ROBOT_JUMP_M:
        return robot, (0.0, 0.0)
    alpha = 1.0 - math.exp(-dt_s / ROBOT_VELOCITY_TAU_S)
    vx, vy = state.robot_vxy
    return robot, (vx + alpha * (dx / dt_s - vx), vy + alpha * (dy / dt_s - vy))


def _movers(
    user: Pose2,
    trigger: TriggerState,
    others: Others,
    robot_radius_m: float,
    robot_distance_m: float,
) -> tuple[Mover, ...]:
    """Every body the robot's evasion keeps clear of (frame P): its own user and the
    others at their walking velocities, a user's body plus the robot's apart
    (touching), and the other robots at their tracked velocities, ``robot_distance_m``
    apart (centre to centre)."""
    touch = robot_radius_m + USER_RADIUS_M
    movers = [Mover(user.x_m, user.y_m, trigger.vx_mps, trigger.vy_mps, touch)]
    walking = others.users_walk_vxy
    if len(walking) != len(others.users_xy):
        walking = ((0.0, 0.0),) * len(others.users_xy)
    # Indexed, not zip(..., strict=True) (a generic call when compiled); equal lengths above.
    users_xy = others.users_xy
    for k in range(len(users_xy)):
        x, y = users_xy[k]
        vx, vy = walking[k]
        movers.append(Mover(x, y, vx, vy, touch))
    moving = others.robots_vxy
    if len(moving) != len(others.robots_xy):
        moving = ((0.0, 0.0),) * len(others.robots_xy)
    robots_xy = others.robots_xy
    for k in range(len(robots_xy)):
        x, y = robots_xy[k]
        vx, vy = moving[k]
        movers.append(Mover(x, y, vx, vy, robot_distance_m))
    return tuple(movers)


def _robot_velocity(robot: Pose2 | None, drive: DriveState) -> tuple[float, float]:
    """The robot's velocity (m/s, frame P) from its last command and tracked heading."""
    if robot is None:
        return (0.0, 0.0)
    v = 0.5 * (drive.left_mps + drive.right_mps)
    return (v * math.cos(robot.yaw_rad), v * math.sin(robot.yaw_rad))


def _walkers(
    user: Pose2,
    trigger: TriggerState,
    reset: resets.ResetState | None,
    others: Others,
    min_speed_mps: float,
) -> tuple[Walker, ...]:
    """This agent's user and the others as walkers (frame P), each with the velocity
    its corridor is swept at."""
    own = Walker(user.x_m, user.y_m, *_corridor_velocity(trigger, user, reset, min_speed_mps))
    if not others.users_xy:
        return (own,)
    velocities = others.users_vxy
    if len(velocities) != len(others.users_xy):
        velocities = ((0.0, 0.0),) * len(others.users_xy)
    return (
        own,
        *(
            Walker(x, y, vx, vy)
            for (x, y), (vx, vy) in zip(others.users_xy, velocities, strict=True)
        ),
    )


def _corridor_velocity(
    trigger: TriggerState,
    user: Pose2 | None,
    reset: resets.ResetState | None,
    min_speed_mps: float,
) -> tuple[float, float]:
    """A user's corridor velocity: a user in a reset will walk off along its target
    heading, one standing along their heading."""
    if reset is not None:
        # From the reset's start, not once they have stopped: they turn to the target
        # heading and walk off along it (controller/core/clearance.py's docstring).
        return corridor_velocity(0.0, 0.0, reset.target_yaw_rad, min_speed_mps)
    heading = None
    if user is not None and _finite_pose(user):
        heading = user.yaw_rad
    return corridor_velocity(trigger.vx_mps, trigger.vy_mps, heading, min_speed_mps)


def _xy(pose: Pose2 | None) -> tuple[float, float] | None:
    if pose is None or not _finite_pose(pose):
        return None
    return (pose.x_m, pose.y_m)
