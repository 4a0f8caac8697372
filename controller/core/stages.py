"""The typed stages one guidance tick is built from (docs/architecture.md).

One agent's tick runs, in order: a **redirector** (rotation injected into
``T_VP``), a **resetter** (the reorientation at the boundary), an **object
of interest** (the dog, a static prop: where it is in ``V``), **proxy
placement** (``r* = T_VP^-1 o_V`` and the robot's clamped goal), a **robot
model** (the drive that moves the robot toward that goal) and the **leash**.
The first four kinds are open registries (:mod:`controller.core.registry`);
:func:`controller.core.step.step` assembles them per agent from the names
in :class:`~controller.core.params.Params`.

Each stage owns its parameters (a stage may declare ``PARAMS``, a tuple of
:class:`~controller.core.params.ParamSpec` whose names are namespaced
``"<stage>.<name>"``; they join the one schema), its state (an opaque
``memory`` the step hands back next tick) and its output fields. Every stage
is pure: it reads its arguments and returns values.

Frames: everything physical is in ``P`` (the room, metres), everything
virtual in ``V`` (the city). ``others_xy`` are the *other* users' tracked
positions in ``P`` (empty for a single user); the multi-user redirectors
and the user-user reset read them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Final, Protocol

from controller.core.frames import Pose2, Transform2
from controller.core.mathfns import isfinite
from controller.core.values import Value
from controller.core.wheels import WheelMapping  # at run time: the compiled RobotModel needs it

# A field typed with a name imported only here is written as a string ("Params"): the compiled
# (mypyc) NamedTuple looks a bare name up among the module's globals when it loads, and these
# are not there at run time (importing them would close an import cycle through params).
# docs/architecture.md, "Compiled core".
if TYPE_CHECKING:
    from controller.core.drive import DriveCommand, DriveState
    from controller.core.events import Event
    from controller.core.params import Params, ParamSpec
    from controller.core.resets import ResetState
    from controller.core.room import Room

__all__ = [
    "NO_XY",
    "ObjectInput",
    "ObjectOfInterest",
    "ObjectState",
    "ObjectUpdate",
    "RedirectInput",
    "Redirection",
    "Redirector",
    "ResetInput",
    "Resetter",
    "RobotModel",
]

NO_XY: tuple[tuple[float, float], ...] = ()


class RedirectInput(Value):
    """What a redirector sees for one user in one tick.

    ``x_m, y_m, yaw_rad``: the user's tracked pose in P; ``moved_m`` and
    ``turned_rad`` the physical displacement and (wrapped) heading change
    since the previous tick, ``dt_s`` apart; ``others_xy`` the other users in P;
    ``distracting``: the object of interest distracted the user in the previous
    tick (steer-to-center's distraction boost, docs/guidance.md).
    """

    _fields = (
        "params",
        "room",
        "t_s",
        "x_m",
        "y_m",
        "yaw_rad",
        "moved_m",
        "turned_rad",
        "dt_s",
        "others_xy",
        "distracting",
    )
    __slots__ = _fields
    params: Final["Params"]
    room: Final["Room"]
    t_s: Final[float]
    x_m: Final[float]
    y_m: Final[float]
    yaw_rad: Final[float]
    moved_m: Final[float]
    turned_rad: Final[float]
    dt_s: Final[float]
    others_xy: Final[tuple[tuple[float, float], ...]]
    distracting: Final[bool]

    def __init__(
        self,
        params: "Params",
        room: "Room",
        t_s: float,
        x_m: float,
        y_m: float,
        yaw_rad: float,
        moved_m: float,
        turned_rad: float,
        dt_s: float,
        others_xy: tuple[tuple[float, float], ...] = NO_XY,
        distracting: bool = False,
    ) -> None:
        self.params = params
        self.room = room
        self.t_s = t_s
        self.x_m = x_m
        self.y_m = y_m
        self.yaw_rad = yaw_rad
        self.moved_m = moved_m
        self.turned_rad = turned_rad
        self.dt_s = dt_s
        self.others_xy = others_xy
        self.distracting = distracting


class Redirection(Value):
    """One tick's decision.

    ``delta_rad`` is the rotation to inject into ``T_VP`` about the user's
    virtual position; ``kind`` says which gain produced it (``INJECT_*``), for
    the g_r / g_c metrics; ``memory`` is the redirector's state for the next
    tick (S2C: its smoothed rate, rad/s); ``target_xy`` the steering target in
    P, for display; ``translation_gain`` shifts the virtual world by that
    fraction of this tick's virtual step (Thomas & Rosenberg's APF while the
    user walks against the gradient: 0.14), so the physical step shrinks.
    """

    _fields = ("delta_rad", "kind", "memory", "target_xy", "translation_gain")
    __slots__ = _fields
    delta_rad: Final[float]
    kind: Final[int]
    memory: Final[Any]
    target_xy: Final[tuple[float, float] | None]
    translation_gain: Final[float]

    def __init__(
        self,
        delta_rad: float,
        kind: int,
        memory: Any,
        target_xy: tuple[float, float] | None = None,
        translation_gain: float = 0.0,
    ) -> None:
        self.delta_rad = delta_rad
        self.kind = kind
        self.memory = memory
        self.target_xy = target_xy
        self.translation_gain = translation_gain


class Redirector(Protocol):
    """``ahg.redirectors``: how much rotation to inject each tick.

    ``memory`` is what the previous tick's :class:`Redirection` returned
    (``None`` at the start of a session and after a reset).
    """

    def redirect(self, ctx: RedirectInput, memory: Any) -> Redirection: ...


class ResetInput(Value):
    """What a resetter sees when a reset starts.

    ``cause``: ``"boundary"`` (the user reached the reset buffer),
    ``"manual"`` (the experimenter asked) or ``"user"`` (another user is too
    close: ``away_xy`` is their position in P and the user should turn away
    from it). ``virtual_yaw_rad`` is the heading in V to preserve.
    """

    _fields = (
        "params",
        "room",
        "t_s",
        "x_m",
        "y_m",
        "yaw_rad",
        "virtual_yaw_rad",
        "cause",
        "away_xy",
        "others_xy",
    )
    __slots__ = _fields
    params: Final["Params"]
    room: Final["Room"]
    t_s: Final[float]
    x_m: Final[float]
    y_m: Final[float]
    yaw_rad: Final[float]
    virtual_yaw_rad: Final[float]
    cause: Final[str]
    away_xy: Final[tuple[float, float] | None]
    others_xy: Final[tuple[tuple[float, float], ...]]

    def __init__(
        self,
        params: "Params",
        room: "Room",
        t_s: float,
        x_m: float,
        y_m: float,
        yaw_rad: float,
        virtual_yaw_rad: float,
        cause: str = "boundary",
        away_xy: tuple[float, float] | None = None,
        others_xy: tuple[tuple[float, float], ...] = NO_XY,
    ) -> None:
        self.params = params
        self.room = room
        self.t_s = t_s
        self.x_m = x_m
        self.y_m = y_m
        self.yaw_rad = yaw_rad
        self.virtual_yaw_rad = virtual_yaw_rad
        self.cause = cause
        self.away_xy = away_xy
        self.others_xy = others_xy


class Resetter(Protocol):
    """``ahg.resetters``: the reorientation of a user who reached a boundary.

    The step sets ``phi = virtual_yaw0 + virtual_turn(reset) - yaw_P`` every
    tick of a reset, so the mapping from physical turn progress to virtual
    heading change is the whole resetter; the reset ends when ``is_done``.
    """

    def start(self, ctx: ResetInput) -> ResetState: ...

    def virtual_turn(self, reset: ResetState, tolerance_rad: float) -> float: ...

    def is_done(self, reset: ResetState, yaw_rad: float, tolerance_rad: float) -> bool: ...


class ObjectState(Value):
    """An object of interest in frame V: pose, speed, mode and its current target.

    ``mode`` is the object's own word (the dog: ``follow`` / ``distract``;
    a prop: ``hold`` / ``idle``); ``target_*`` where it is heading in V;
    ``goal_name`` / ``goal_kind`` the labelled city object it is at or going to;
    ``memory`` the object's own extra state (the dog: its motion in P and a
    distract goal held in P, :class:`controller.core.companion.DogMemory`).
    """

    _fields = (
        "x_m",
        "y_m",
        "yaw_rad",
        "speed_mps",
        "mode",
        "mode_since_s",
        "target_x_m",
        "target_y_m",
        "goal_name",
        "goal_kind",
        "memory",
    )
    __slots__ = _fields
    x_m: Final[float]
    y_m: Final[float]
    yaw_rad: Final[float]
    speed_mps: Final[float]
    mode: Final[str]
    mode_since_s: Final[float]
    target_x_m: Final[float]
    target_y_m: Final[float]
    goal_name: Final[str | None]
    goal_kind: Final[str | None]
    memory: Final[Any]

    def __init__(
        self,
        x_m: float,
        y_m: float,
        yaw_rad: float,
        speed_mps: float,
        mode: str,
        mode_since_s: float,
        target_x_m: float,
        target_y_m: float,
        goal_name: str | None = None,
        goal_kind: str | None = None,
        memory: Any = None,
    ) -> None:
        self.x_m = x_m
        self.y_m = y_m
        self.yaw_rad = yaw_rad
        self.speed_mps = speed_mps
        self.mode = mode
        self.mode_since_s = mode_since_s
        self.target_x_m = target_x_m
        self.target_y_m = target_y_m
        self.goal_name = goal_name
        self.goal_kind = goal_kind
        self.memory = memory

    @property
    def pose(self) -> Pose2:
        return Pose2(self.x_m, self.y_m, self.yaw_rad)


class ObjectInput(Value):
    """What an object of interest sees each tick (the ``haptics`` condition only).

    ``moving``: the user walks (faster than the follow threshold);
    ``reset_started`` / ``resetting``: a reset began this tick / is running;
    ``guidance_wanted``: the guidance trigger fired (the user heads for a
    wall); ``distance_to_boundary_m`` the user's signed distance in P;
    ``reset_ended``: a reset ended this tick; ``user_velocity_mps`` the user's
    filtered walking velocity (frame P, :mod:`controller.core.trigger`);
    ``wheel_separation_m`` the robot's effective track (its turn-rate limit);
    ``robot_xy`` the robot's fresh tracked position (m, frame P; ``None``:
    untracked, stale or no robot), where a leashed object's body is.
    """

    _fields = (
        "params",
        "room",
        "city",
        "t_s",
        "dt_s",
        "user_P",
        "user_V",
        "T_VP",
        "moving",
        "reset_started",
        "resetting",
        "guidance_wanted",
        "distance_to_boundary_m",
        "reset_ended",
        "user_velocity_mps",
        "wheel_separation_m",
        "robot_xy",
    )
    __slots__ = _fields
    params: Final[Params]
    room: Final[Room]
    city: Final[object]
    t_s: Final[float]
    dt_s: Final[float]
    user_P: Final[Pose2]
    user_V: Final[Pose2]
    T_VP: Final[Transform2]
    moving: Final[bool]
    reset_started: Final[bool]
    resetting: Final[bool]
    guidance_wanted: Final[bool]
    distance_to_boundary_m: Final[float]
    reset_ended: Final[bool]
    user_velocity_mps: Final[tuple[float, float]]
    wheel_separation_m: Final[float]
    robot_xy: Final[tuple[float, float] | None]

    def __init__(
        self,
        params: Params,
        room: Room,
        city: object,
        t_s: float,
        dt_s: float,
        user_P: Pose2,
        user_V: Pose2,
        T_VP: Transform2,
        moving: bool,
        reset_started: bool,
        resetting: bool,
        guidance_wanted: bool,
        distance_to_boundary_m: float,
        reset_ended: bool = False,
        user_velocity_mps: tuple[float, float] = (0.0, 0.0),
        wheel_separation_m: float = 0.19,
        robot_xy: tuple[float, float] | None = None,
    ) -> None:
        self.params = params
        self.room = room
        self.city = city
        self.t_s = t_s
        self.dt_s = dt_s
        self.user_P = user_P
        self.user_V = user_V
        self.T_VP = T_VP
        self.moving = moving
        self.reset_started = reset_started
        self.resetting = resetting
        self.guidance_wanted = guidance_wanted
        self.distance_to_boundary_m = distance_to_boundary_m
        self.reset_ended = reset_ended
        self.user_velocity_mps = user_velocity_mps
        self.wheel_separation_m = wheel_separation_m
        self.robot_xy = robot_xy


class ObjectUpdate(Value):
    """An object's new state and the events it emitted.

    ``guiding``: the object is guiding the user (the dog distracting), which
    the outputs report as ``guidance_active``; ``present``: the robot should
    represent it now (a prop with nothing near is not present and the robot
    holds still); ``lead_xy``: where the robot is sent (frame V), when that is
    not where the object is drawn (``None``: the state's position; the dog drawn
    at its robot near its user, leading it from a little ahead).
    """

    _fields = ("state", "events", "guiding", "present", "lead_xy")
    __slots__ = _fields
    state: Final[ObjectState]
    events: Final[tuple[Event, ...]]
    guiding: Final[bool]
    present: Final[bool]
    lead_xy: Final[tuple[float, float] | None]

    def __init__(
        self,
        state: ObjectState,
        events: tuple[Event, ...] = (),
        guiding: bool = False,
        present: bool = True,
        lead_xy: tuple[float, float] | None = None,
    ) -> None:
        self.state = state
        self.events = events
        self.guiding = guiding
        self.present = present
        self.lead_xy = lead_xy


class ObjectOfInterest(Protocol):
    """``ahg.objects``: a virtual object the robot renders (paper section III, the set 𝒪).

    ``leashed`` says whether the robot is tethered to the user's hand (the
    dog) or free (a prop the user may touch): a leashed object's goal is
    kept within the leash's reach and the leash's force is computed.
    """

    leashed: bool

    def update(self, ctx: ObjectInput, state: ObjectState | None) -> ObjectUpdate: ...


@dataclass(frozen=True, slots=True)
class RobotModel:
    """``ahg.robots``: a robot body and the drive that moves it.

    ``mapping`` relates wheel speeds to the wire's commands (max wheel speed,
    deadband, effective wheel separation: :mod:`controller.core.wheels`); the
    simulator builds the robot's physics from it.
    ``drive(state, pose, goal_xy, params, wheel_separation_m, dt_s)`` returns
    the drive's new state and the wheel command (``pose`` ``None``: untracked,
    ``goal_xy`` ``None``: stop). ``defaults`` are parameter values the robot
    brings with it (its speed and acceleration limits, say), applied when a
    session selects the robot; ``radius_m`` is the body's footprint, used to
    keep robots clear of each other and of users.
    """

    name: str
    description: str
    mapping: WheelMapping
    radius_m: float
    drive: Callable[
        [DriveState, Pose2 | None, tuple[float, float] | None, Params, float, float],
        tuple[DriveState, DriveCommand],
    ]
    defaults: tuple[tuple[str, object], ...] = ()

    @property
    def wheel_separation_m(self) -> float:
        return self.mapping.wheel_separation_m


def stage_params(stage: object) -> tuple[ParamSpec, ...]:
    """The parameters a stage declares (``PARAMS``), empty when it declares none."""
    return tuple(getattr(stage, "PARAMS", ()))


def finite_xy(xy: tuple[float, float]) -> bool:
    return isfinite(xy[0]) and isfinite(xy[1])
