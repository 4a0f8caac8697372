"""Exact replay of a recorded virtual path, with OpenRDW's semantics (docs/openrdw.md).

OpenRDW's ``MovementManager`` and ``SimulatedWalker`` replay a real user's
path as a function of *path time*, which runs while no reset is in progress:

- the virtual position is interpolated linearly between the recorded
  samples: leg ``i`` (sample ``i-1`` to ``i``) takes the recorded interval
  ``i`` (interval 0 is ignored), so positions and timing are the recording's
  whatever the tick rate;
- the virtual heading is the direction of the current leg; a leg of length
  zero (a repeated sample) keeps the previous heading, so a change of
  direction between legs is an in-place turn at the tick the new leg starts,
  which the redirector sees as a head turn (rotation gain);
- the physical pose follows from the redirection: ``p_P = T_VP^-1 p_V``;
- when the reset trigger fires the walker stops, and during the reset it
  turns in place at :data:`RESET_TURN_RATE_DEG_S` (OpenRDW's
  ``rotationSpeed``) in the direction the resetter asks, until the reset
  ends; path time stands still meanwhile, so the path resumes exactly where
  it stopped;
- the start is aligned as OpenRDW's ``alignToInitialForward`` and
  ``firstWayPointIsStartPoint``: the first sample at the physical start
  position, the first (non-zero) leg along the physical start heading.

Nothing here is random: a replay gives the same numbers for every seed.

A run ends when the path is complete, or at the time limit: the recorded
duration plus :data:`TIME_MARGIN_S` plus :data:`RESET_ALLOWANCE_S` per reset
(resets stop path time), or after :data:`MAX_RESETS` resets (OpenRDW's
``MaxResetCount``, beyond which it calls a trial invalid).

Two drivers share :class:`PathWalker`: :class:`ReplayParticipant`, the
participant of an ``ahg sim --virtual-path`` session (every tick through the
one ``step``), and :func:`run_replay`, the benchmark's loop, which runs the
same redirector and resetter functions without the step's companion, proxy,
drive and leash (they do not run in the ``none`` condition anyway) and
without building its outputs, for the 14.5 million ticks of
``ahg bench openrdw``. A test checks that both count the same resets.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Final, NamedTuple

from controller.core.frames import Pose2, Transform2, wrap_angle
from controller.core.mathfns import atan2, hypot
from controller.core.params import Params
from controller.core.resets import ResetState
from controller.core.room import Room
from controller.sim.pathfile import RecordedPath

__all__ = [
    "MAX_RESETS",
    "RESET_ALLOWANCE_S",
    "RESET_TURN_RATE_DEG_S",
    "START_POSES",
    "TIME_MARGIN_S",
    "PathWalker",
    "ReplayParticipant",
    "ReplayTrack",
    "ResetTrigger",
    "kernel_redirector",
    "kernel_resetter",
    "kernel_trigger",
    "run_replay",
    "start_pose",
]

DEG: Final = math.pi / 180.0

RESET_TURN_RATE_DEG_S: Final = 90.0
"""OpenRDW's ``rotationSpeed``: how fast the simulated user turns in place in a reset."""

TIME_MARGIN_S: Final = 60.0
"""Slack beyond the recorded duration (plus the reset allowance) before a replay is cut."""

RESET_ALLOWANCE_S: Final = 5.0
"""Time limit allowance per reset: a 360° APF reset takes 4 s at 90°/s."""

MAX_RESETS: Final = 1000
"""OpenRDW's ``MaxResetCount``: more resets than this end the replay (not completed)."""

START_POSES: Final = ("center", "openrdw")
"""``center``: the room centre facing +y (OpenRDW's default initial configuration,
``(0, 0)`` facing up); ``openrdw``: OpenRDW's start in a square room, 2 m from two
walls (x = y = -w/2 + 2 from the centre) facing the centre, which is the centre
itself, facing +y, in a 4 m room."""


def start_pose(room: Room, option: str) -> Pose2:
    """The physical start pose for a replay (:data:`START_POSES`)."""
    cx, cy = room.center_xy
    if option == "center":
        return Pose2(cx, cy, math.pi / 2.0)
    if option == "openrdw":
        x0, y0, x1, y1 = room.bounds
        ox = -(x1 - x0) / 2.0 + 2.0
        oy = -(y1 - y0) / 2.0 + 2.0
        if hypot(ox, oy) < 1e-9:
            return Pose2(cx, cy, math.pi / 2.0)
        return Pose2(cx + ox, cy + oy, atan2(-oy, -ox))
    raise ValueError(f"unknown start pose {option!r}; expected one of {list(START_POSES)}")


class ReplayTrack:
    """A recorded path prepared for replay: samples, leg times (``leg_s[i]`` is the
    leg from sample ``i-1`` to ``i``; ``leg_s[0] = 0``, OpenRDW's ignored interval 0)
    and cumulative length (m) at each sample."""

    __slots__ = ("cum_m", "duration_s", "leg_s", "length_m", "name", "start_yaw_rad", "xs", "ys")

    def __init__(self, path: RecordedPath) -> None:
        self.name = path.name
        self.xs = [p[0] for p in path.positions]
        self.ys = [p[1] for p in path.positions]
        self.leg_s = [0.0, *path.intervals_s]
        cum = [0.0]
        yaw0: float | None = None
        for i in range(1, len(self.xs)):
            dx = self.xs[i] - self.xs[i - 1]
            dy = self.ys[i] - self.ys[i - 1]
            cum.append(cum[-1] + hypot(dx, dy))
            if yaw0 is None and (dx != 0.0 or dy != 0.0):
                yaw0 = atan2(dy, dx)
        self.cum_m = cum
        self.length_m = cum[-1]
        self.duration_s = math.fsum(path.intervals_s)
        self.start_yaw_rad = 0.0 if yaw0 is None else yaw0

    def virtual_start(self) -> Pose2:
        """The first sample, heading along the first leg of non-zero length."""
        return Pose2(self.xs[0], self.ys[0], self.start_yaw_rad)

    def time_limit_s(self, resets: int) -> float:
        """When a replay with ``resets`` resets so far is cut (module docstring)."""
        return self.duration_s + TIME_MARGIN_S + RESET_ALLOWANCE_S * resets


class PathWalker:
    """The virtual pose along a :class:`ReplayTrack` as a function of path time.

    :meth:`advance` moves path time on (call it only outside resets);
    :meth:`virtual_pose` is the pose at the current path time and ``walked_m`` the
    path length up to it. ``complete`` once path time passes the last sample,
    whose pose it then is.
    """

    __slots__ = ("_acc", "_heading", "index", "path_t_s", "track")

    def __init__(self, track: ReplayTrack) -> None:
        self.track = track
        self.index = 0
        self._acc = 0.0
        self.path_t_s = 0.0
        self._heading = track.start_yaw_rad

    @property
    def complete(self) -> bool:
        return self.index >= len(self.track.xs)

    def advance(self, dt_s: float) -> None:
        """Move path time on by ``dt_s`` and find the leg it falls in."""
        self.path_t_s += dt_s
        track = self.track
        legs = track.leg_s
        n = len(legs)
        t = self.path_t_s
        i = self.index
        acc = self._acc
        while i < n and t > acc + legs[i]:
            acc += legs[i]
            i += 1
        self.index = i
        self._acc = acc

    def virtual_pose(self) -> tuple[float, float, float, float]:
        """``(x, y, yaw, walked_m)`` at the current path time."""
        track = self.track
        i = self.index
        if i >= len(track.xs):
            return (track.xs[-1], track.ys[-1], self._heading, track.length_m)
        if i == 0:
            return (track.xs[0], track.ys[0], self._heading, 0.0)
        ax = track.xs[i - 1]
        ay = track.ys[i - 1]
        ex = track.xs[i] - ax
        ey = track.ys[i] - ay
        f = (self.path_t_s - self._acc) / track.leg_s[i]
        if ex != 0.0 or ey != 0.0:
            self._heading = atan2(ey, ex)
        walked = track.cum_m[i - 1] + f * (track.cum_m[i] - track.cum_m[i - 1])
        return (ax + f * ex, ay + f * ey, self._heading, walked)


ResetTrigger = Callable[[float, float, float], bool]
"""``(x_m, y_m, yaw_rad) -> bool``: whether the reset trigger fires there (frame P)."""


class ReplayParticipant:
    """The participant of a replayed session: what :class:`~controller.sim.session.SimWorld`
    asks of a participant (``pose``, ``update``, ``arrived``), driven by a
    :class:`PathWalker` (module docstring).

    ``trigger`` is the step's reset trigger for the session's room and
    parameters: the walker does not step into a pose where it fires (OpenRDW's
    walker checks for a collision before it moves).
    """

    def __init__(
        self, track: ReplayTrack, pose_P: Pose2, T_VP: Transform2, trigger: ResetTrigger
    ) -> None:
        self.track = track
        self.walker = PathWalker(track)
        self.trigger = trigger
        self.x_m = pose_P.x_m
        self.y_m = pose_P.y_m
        self.yaw_rad = pose_P.yaw_rad
        self.walked_m = 0.0
        self.pulled = False
        self.waypoints: list[tuple[float, float]] = []
        self.index = 0
        self._T_VP = T_VP

    @property
    def pose(self) -> Pose2:
        return Pose2(self.x_m, self.y_m, self.yaw_rad)

    @property
    def arrived(self) -> bool:
        return self.walker.complete

    def set_route(self, waypoints_V: list[tuple[float, float]]) -> None:
        """A replay follows its recording; there is no route to set."""

    def update(
        self,
        dt_s: float,
        T_VP: Transform2,
        reset: ResetState | None,
        pull: tuple[float, float] | None = None,
    ) -> Pose2:
        """One tick: turn in place during a reset, else walk the recording."""
        if reset is not None:
            remaining = max(reset.required_rad - reset.progress_rad, 0.0)
            turn = min(RESET_TURN_RATE_DEG_S * DEG * dt_s, remaining)
            self.yaw_rad = wrap_angle(self.yaw_rad + reset.direction * turn)
            return self.pose
        walker = self.walker
        walker.advance(dt_s)
        if walker.complete:
            # The path is done: stand (as the benchmark loop, which stops here).
            self.walked_m = self.track.length_m
            return self.pose
        if self.trigger(self.x_m, self.y_m, self.yaw_rad):
            return self.pose  # blocked: the step starts a reset here
        vx, vy, vyaw, walked = walker.virtual_pose()
        self.walked_m = walked
        self.x_m, self.y_m = T_VP.apply_inverse(vx, vy)
        self.yaw_rad = wrap_angle(vyaw - T_VP.yaw_rad)
        return self.pose


class ReplayResult(NamedTuple):
    """One benchmark replay: resets, recorded virtual distance walked (m), whether the
    path was completed, simulated time (s) and ticks."""

    name: str
    resets: int
    virtual_distance_m: float
    completed: bool
    sim_time_s: float
    ticks: int


def start_transform(pose_P: Pose2, start_V: Pose2) -> Transform2:
    """The ``T_VP`` that maps the physical start pose onto the virtual one."""
    phi = wrap_angle(start_V.yaw_rad - pose_P.yaw_rad)
    c = math.cos(phi)
    s = math.sin(phi)
    return Transform2(
        phi,
        start_V.x_m - (c * pose_P.x_m - s * pose_P.y_m),
        start_V.y_m - (s * pose_P.x_m + c * pose_P.y_m),
    )


class KernelRedirector(NamedTuple):
    """A redirector as the benchmark loop calls it:
    ``redirect(x, y, yaw, moved_m, turned_rad, dt_s, memory) -> (delta_rad,
    translation_gain, memory)``, frame P."""

    redirect: Callable[
        [float, float, float, float, float, float, object], tuple[float, float, object]
    ]


class KernelResetter(NamedTuple):
    """A resetter as the benchmark loop calls it: ``start(t, x, y, yaw, virtual_yaw)``,
    ``virtual_turn(reset)``, ``is_done(reset, yaw)``."""

    start: Callable[[float, float, float, float, float], ResetState]
    virtual_turn: Callable[[ResetState], float]
    is_done: Callable[[ResetState, float], bool]


def run_replay(
    track: ReplayTrack,
    pose_P: Pose2,
    redirector: KernelRedirector,
    resetter: KernelResetter,
    trigger: ResetTrigger,
    dt_s: float,
) -> ReplayResult:
    """Replay ``track`` from the physical start ``pose_P`` (module docstring).

    The tick is ``step``'s with the ``none`` condition: the walker moves (or
    turns in place in a reset), then either a reset starts (``trigger``), a
    reset advances (the virtual heading set from the resetter's mapping of the
    physical turn), or the redirector injects rotation about the user's
    virtual position (and translation, for Thomas & Rosenberg's APF).
    """
    walker = PathWalker(track)
    T = start_transform(pose_P, track.virtual_start())
    phi = T.yaw_rad
    tx = T.x_m
    ty = T.y_m
    x = pose_P.x_m
    y = pose_P.y_m
    yaw = pose_P.yaw_rad
    blocked = trigger(x, y, yaw)
    memory: object = None
    reset: ResetState | None = None
    resets = 0
    t = 0.0
    ticks = 0
    walked = 0.0
    turn_step = RESET_TURN_RATE_DEG_S * DEG * dt_s
    limit = track.time_limit_s(0)
    redirect = redirector.redirect
    cos = math.cos
    sin = math.sin
    pi = math.pi
    tau = 2.0 * pi
    while True:
        t += dt_s
        ticks += 1
        if reset is None:
            walker.advance(dt_s)
            if walker.complete:
                walked = track.length_m
                break
            px = x
            py = y
            pyaw = yaw
            if not blocked:
                vx, vy, vyaw, walked = walker.virtual_pose()
                c = cos(phi)
                s = sin(phi)
                dx = vx - tx
                dy = vy - ty
                x = c * dx + s * dy
                y = -s * dx + c * dy
                yaw = (vyaw - phi + pi) % tau - pi
            if trigger(x, y, yaw):
                resets += 1
                if resets > MAX_RESETS:
                    break
                limit = track.time_limit_s(resets)
                virtual_yaw = yaw + phi
                reset = resetter.start(t, x, y, yaw, virtual_yaw)
                blocked = True
                memory = None  # the step clears the redirector's memory in a reset
            else:
                blocked = False
                moved = hypot(x - px, y - py)
                turned = (yaw - pyaw + pi) % tau - pi
                delta, gain, memory = redirect(x, y, yaw, moved, turned, dt_s, memory)
                if delta != 0.0 or gain != 0.0:
                    c = cos(phi)
                    s = sin(phi)
                    ux = c * x - s * y + tx
                    uy = s * x + c * y + ty
                    if gain != 0.0:
                        # Translation gain: shift V by gain times this tick's virtual step.
                        tx += gain * (c * (x - px) - s * (y - py))
                        ty += gain * (s * (x - px) + c * (y - py))
                        ux = c * x - s * y + tx
                        uy = s * x + c * y + ty
                    if delta != 0.0:
                        cd = cos(delta)
                        sd = sin(delta)
                        ox = tx - ux
                        oy = ty - uy
                        tx = cd * ox - sd * oy + ux
                        ty = sd * ox + cd * oy + uy
                        phi = (phi + delta + pi) % tau - pi
        else:
            remaining = reset.required_rad - reset.progress_rad
            turn = turn_step if turn_step < remaining else max(remaining, 0.0)
            yaw = (yaw + reset.direction * turn + pi) % tau - pi
            turned = (yaw - reset.last_yaw_rad + pi) % tau - pi
            reset = reset._replace(
                progress_rad=reset.progress_rad + turned * reset.direction, last_yaw_rad=yaw
            )
            new_phi = reset.virtual_yaw0_rad + resetter.virtual_turn(reset) - yaw
            delta = (new_phi - phi + pi) % tau - pi
            if delta != 0.0:
                c = cos(phi)
                s = sin(phi)
                ux = c * x - s * y + tx
                uy = s * x + c * y + ty
                cd = cos(delta)
                sd = sin(delta)
                ox = tx - ux
                oy = ty - uy
                tx = cd * ox - sd * oy + ux
                ty = sd * ox + cd * oy + uy
                phi = (phi + delta + pi) % tau - pi
            if resetter.is_done(reset, yaw):
                reset = None
                blocked = trigger(x, y, yaw)
        if t > limit:
            break
    return ReplayResult(track.name, resets, walked, walker.complete, t, ticks)


def kernel_trigger(room: Room, params: Params, check: str | None = None) -> ResetTrigger:
    """The step's boundary reset trigger (``controller.core.walls.boundary_reset_wanted``)
    for ``room`` and ``params``; ``check`` overrides ``params.reset_check``."""
    from controller.core.walls import boundary_reset_wanted

    check = params.reset_check if check is None else check
    if check not in ("every-wall", "nearest-wall"):
        raise ValueError(f"unknown reset check {check!r}; expected 'every-wall' or 'nearest-wall'")
    buffer_m = params.reset_buffer_m
    signed_distance = room.signed_distance
    nearest = room.nearest_wall_point

    def trigger(x: float, y: float, yaw: float) -> bool:
        signed = signed_distance(x, y)
        if signed >= buffer_m:
            return False
        wx, wy, _ = nearest(x, y)
        return boundary_reset_wanted(check, room, buffer_m, signed, x, y, yaw, wx, wy)

    return trigger


def kernel_redirector(name: str, room: Room, params: Params) -> KernelRedirector:
    """The benchmark loop's form of the registered redirector ``name`` (the same stage
    object the step runs)."""
    from controller.core import registry
    from controller.core.stages import RedirectInput

    stage = registry.redirectors.get(name)
    params = params.updated({"redirector": name})
    stage_redirect = stage.redirect

    def redirect(
        x: float, y: float, yaw: float, moved: float, turned: float, dt: float, mem: object
    ) -> tuple[float, float, object]:
        d = stage_redirect(RedirectInput(params, room, 0.0, x, y, yaw, moved, turned, dt), mem)
        return d.delta_rad, d.translation_gain, d.memory

    return KernelRedirector(redirect)


def kernel_resetter(
    name: str, room: Room, params: Params, redirector: str | None = None
) -> KernelResetter:
    """The benchmark loop's form of the registered resetter ``name``; ``redirector`` is
    the session's (the APF reset takes its force from it)."""
    from controller.core import registry
    from controller.core.stages import ResetInput, Resetter

    stage: Resetter = registry.resetters.get(name)
    params = params.updated(
        {
            "resetter": name,
            "redirector": redirector if redirector is not None else params.redirector,
        }
    )
    tolerance = params.reset_end_tolerance_deg * DEG

    def start(t: float, x: float, y: float, yaw: float, vyaw: float) -> ResetState:
        return stage.start(ResetInput(params, room, t, x, y, yaw, vyaw))

    def virtual_turn(reset: ResetState) -> float:
        return stage.virtual_turn(reset, tolerance)

    def is_done(reset: ResetState, yaw: float) -> bool:
        return stage.is_done(reset, yaw, tolerance)

    return KernelResetter(start, virtual_turn, is_done)
