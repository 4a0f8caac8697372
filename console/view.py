"""The console's view-model: what the scene shows at one instant, from either source.

The scene (:class:`console.scene.SceneRenderer`) draws a :class:`SceneFrame`;
it never looks at a :class:`~controller.ports.control.Snapshot` or a recording. Two pure
functions make frames:

- :func:`frame_from_state`: a decoded ``state`` message (the live console, in
  its own process: :class:`console.remote.LiveState`);
- :func:`frame_from_snapshot`: a controller's snapshot in the same process;
- :func:`frame_from_replay`: a :class:`~controller.study.replay.ReplayState`,
  the recorded state at a chosen time of a recording (``ahg replay``).

and :func:`replay_plot_data` gives the plots of a recording up to a time in the
shape the live plots use (time relative to now, <= 0). Frames: poses in ``P``
unless named ``_V`` (docs/architecture.md, "Frames and units"). Nothing here
imports viser.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from controller.core.frames import Pose2, Transform2

if TYPE_CHECKING:
    from console.remote import LiveState
    from controller.ports.control import Snapshot
    from controller.study.replay import ReplayState, Timeline

__all__ = [
    "PLOT_KEYS",
    "DogFrame",
    "OtherUserFrame",
    "SceneFrame",
    "frame_from_replay",
    "frame_from_snapshot",
    "frame_from_state",
    "replay_plot_data",
    "room_frame",
]

PLOT_KEYS = ("boundary", "rc", "tension", "injected")
"""The console's four plots: distance to boundary (m), RC error (m), leash tension (N),
injected rotation (deg/s, resets included)."""

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class DogFrame:
    """The dog in frame V; ``target_xy_V`` is where it runs (``None``: not known, e.g. in a
    recording, which does not store the dog's target)."""

    x_m: float
    y_m: float
    yaw_rad: float
    mode: str
    target_xy_V: tuple[float, float] | None = None


@dataclass(frozen=True, slots=True)
class OtherUserFrame:
    """A user of a shared room other than the followed one, drawn in frame P: their
    position, robot, leash handle and dog (brought into P through their own ``T_VP``:
    the city under the room is the followed user's). ``index`` is their place in the
    controller's user order (their colour)."""

    user_id: str
    index: int
    user_P: Pose2 | None
    robot: Pose2 | None
    hand: Pose2 | None
    dog_P: Pose2 | None
    resetting: bool = False
    leash_on: bool = True


@dataclass(frozen=True, slots=True)
class SceneFrame:
    """Everything the 3D view draws at one instant. ``None``: not available (hidden).

    ``hand`` is where the leash starts (the tracked handle, else the user);
    ``leash_on`` says whether the condition has a leash at all; ``trail_key``
    changes when the trails must start afresh (a new live session).
    """

    t_s: float
    T_VP: Transform2 | None
    user_P: Pose2 | None
    user_V: Pose2 | None
    resetting: bool
    robot: Pose2 | None
    r_star_xy: tuple[float, float] | None
    robot_goal_xy: tuple[float, float] | None
    drive_left_mps: float
    drive_right_mps: float
    drive_curvature_per_m: float
    turning_in_place: bool
    estop: bool
    hand: Pose2 | None
    leash_on: bool
    tension_n: float
    dog: DogFrame | None
    reset_buffer_m: float
    guidance_trigger_distance_m: float
    tug_tension_n: float
    leash_max_tension_n: float
    distance_to_boundary_m: float = math.nan
    rc_error_m: float = math.nan
    trail_key: int = 0
    user_id: str = "u1"
    user_index: int = 0
    """The followed user and their place in the user order (their colour)."""
    others: tuple[OtherUserFrame, ...] = ()
    """The room's other users (empty for one user)."""
    record: Mapping[str, float] = field(default_factory=dict)
    """Every declared field of the tick by name (:mod:`controller.core.record_fields`:
    the recording's columns, ``state.record``); the console's Record panel lists them."""

    @property
    def moving(self) -> bool:
        """The robot drives along an arc (so the planned arc is drawn)."""
        return (
            self.robot is not None
            and self.robot_goal_xy is not None
            and not self.estop
            and (self.drive_left_mps != 0.0 or self.drive_right_mps != 0.0)
            and not self.turning_in_place
        )


def frame_from_snapshot(snap: Snapshot) -> SceneFrame:
    """The live controller's snapshot as a frame."""
    out = snap.outputs
    p = snap.params
    user = out.user_P if out is not None and out.user_P is not None else snap.tracking.hmd
    dog = out.dog if out is not None else None
    return SceneFrame(
        t_s=snap.t_s,
        T_VP=out.T_VP if out is not None else None,
        user_P=user,
        user_V=out.user_V if out is not None else None,
        resetting=out is not None and out.reset is not None,
        robot=snap.tracking.robot,
        r_star_xy=out.r_star_xy if out is not None else None,
        robot_goal_xy=out.robot_goal_xy if out is not None else None,
        drive_left_mps=out.drive.left_mps if out is not None else 0.0,
        drive_right_mps=out.drive.right_mps if out is not None else 0.0,
        drive_curvature_per_m=out.drive.curvature_per_m if out is not None else 0.0,
        turning_in_place=out is not None and out.drive.turning_in_place,
        estop=snap.estop,
        hand=snap.tracking.leash or user,
        leash_on=p.condition == "haptics",
        tension_n=out.leash.tension_n if out is not None else 0.0,
        dog=None
        if dog is None
        else DogFrame(dog.x_m, dog.y_m, dog.yaw_rad, dog.mode, (dog.target_x_m, dog.target_y_m)),
        reset_buffer_m=p.reset_buffer_m,
        guidance_trigger_distance_m=p.guidance_trigger_distance_m,
        tug_tension_n=p.tug_tension_n,
        leash_max_tension_n=p.leash_max_tension_n,
        distance_to_boundary_m=out.distance_to_boundary_m if out is not None else math.nan,
        rc_error_m=out.rc_error_m if out is not None else math.nan,
        trail_key=snap.session.number,
        record={}
        if out is None or snap.inputs is None
        else _record_of(snap.inputs, out, snap.dt_s),
    )


def _dog_in_room(out: Any) -> Pose2 | None:
    dog = out.dog if out is not None else None
    if dog is None:
        return None
    T_PV: Transform2 = out.T_VP.inverse()
    return T_PV.apply_pose(Pose2(dog.x_m, dog.y_m, dog.yaw_rad))


def frame_from_state(state: LiveState) -> SceneFrame:
    """A decoded ``state`` message as a frame (what the live console draws), following
    ``state.user`` (:func:`console.remote.follow`); the other users of
    ``state.users`` become :attr:`SceneFrame.others`."""
    ids = [u.user for u in state.users]
    leash_on = state.params.condition == "haptics"
    others = tuple(
        OtherUserFrame(
            u.user,
            k,
            u.outputs.user_P if u.outputs is not None and u.outputs.user_P else u.tracking.hmd,
            u.tracking.robot,
            u.tracking.leash
            or (u.outputs.user_P if u.outputs is not None else None)
            or u.tracking.hmd,
            _dog_in_room(u.outputs),
            u.outputs is not None and u.outputs.reset_active,
            leash_on,
        )
        for k, u in enumerate(state.users)
        if u.user != state.user
    )
    out = state.outputs
    p = state.params
    tr = state.tracking
    user = out.user_P if out is not None and out.user_P is not None else tr.hmd
    dog = out.dog if out is not None else None
    return SceneFrame(
        t_s=state.t_s,
        T_VP=out.T_VP if out is not None else None,
        user_P=user,
        user_V=out.user_V if out is not None else None,
        resetting=out is not None and out.reset_active,
        robot=tr.robot,
        r_star_xy=out.r_star_xy if out is not None else None,
        robot_goal_xy=out.robot_goal_xy if out is not None else None,
        drive_left_mps=out.drive_left_mps if out is not None else 0.0,
        drive_right_mps=out.drive_right_mps if out is not None else 0.0,
        drive_curvature_per_m=out.drive_curvature_per_m if out is not None else 0.0,
        turning_in_place=out is not None and out.turning_in_place,
        estop=state.estop,
        hand=tr.leash or user,
        leash_on=p.condition == "haptics",
        tension_n=out.tension_n if out is not None else 0.0,
        dog=None
        if dog is None
        else DogFrame(dog.x_m, dog.y_m, dog.yaw_rad, dog.mode, dog.target_xy_V),
        reset_buffer_m=p.reset_buffer_m,
        guidance_trigger_distance_m=p.guidance_trigger_distance_m,
        tug_tension_n=p.tug_tension_n,
        leash_max_tension_n=p.leash_max_tension_n,
        distance_to_boundary_m=out.distance_to_boundary_m if out is not None else math.nan,
        rc_error_m=out.rc_error_m if out is not None else math.nan,
        # A new session or another user followed starts the trails afresh.
        trail_key=state.session.number
        + 100_000 * (ids.index(state.user) if state.user in ids else 0),
        user_id=state.user,
        user_index=ids.index(state.user) if state.user in ids else 0,
        others=others,
        record=state.record,
    )


def room_frame(state: LiveState) -> SceneFrame:
    """``state`` following no user: every user among :attr:`SceneFrame.others` (drawn
    alike in frame P), no followed user's body, robot or dog, and no ``T_VP`` (no
    city is drawn under the room)."""
    frame = frame_from_state(state._replace(user=""))
    return replace(
        frame,
        T_VP=None,
        user_P=None,
        user_V=None,
        robot=None,
        r_star_xy=None,
        robot_goal_xy=None,
        hand=None,
        dog=None,
        user_id="",
        trail_key=-1,
    )


def _record_of(inputs: Any, outputs: Any, dt_s: float) -> dict[str, float]:
    from controller.core.record_fields import record_of

    return record_of(inputs, outputs, dt_s)


def _param(params: Mapping[str, Any], name: str) -> Any:
    from controller.core.params import SCHEMA

    value = params.get(name)
    return SCHEMA[name].default if value is None else value


def frame_from_replay(state: ReplayState, condition: str | None = None) -> SceneFrame:
    """The recorded state at a time as a frame. ``condition`` defaults to the parameters
    in force (a recording's ``condition`` parameter)."""
    params = state.params
    left, right = state.drive_mps
    tension = state.leash_tension_n
    dog = state.dog_V
    return SceneFrame(
        t_s=state.t_s,
        T_VP=state.T_VP,
        user_P=state.user_P,
        user_V=state.user_V,
        resetting=state.resetting,
        robot=state.robot,
        r_star_xy=state.r_star_xy,
        robot_goal_xy=state.robot_goal_xy,
        drive_left_mps=left,
        drive_right_mps=right,
        drive_curvature_per_m=(
            state.drive_curvature_per_m if math.isfinite(state.drive_curvature_per_m) else 0.0
        ),
        # The drive turns in place with opposite wheel speeds (core/drive.py).
        turning_in_place=left != 0.0 and math.isclose(left, -right, rel_tol=1e-6),
        estop=state.estop,
        hand=state.leash or state.user_P,
        leash_on=(condition or str(_param(params, "condition"))) == "haptics",
        tension_n=tension if math.isfinite(tension) else 0.0,
        dog=None if dog is None else DogFrame(dog.x_m, dog.y_m, dog.yaw_rad, dog.mode),
        reset_buffer_m=float(_param(params, "reset_buffer_m")),
        guidance_trigger_distance_m=float(_param(params, "guidance_trigger_distance_m")),
        tug_tension_n=float(_param(params, "tug_tension_n")),
        leash_max_tension_n=float(_param(params, "leash_max_tension_n")),
        distance_to_boundary_m=state.distance_to_boundary_m,
        rc_error_m=state.rc_error_m,
        record=state.record,
    )


def replay_plot_data(
    timeline: Timeline, t_s: float, window_s: float = 30.0, max_points: int = 600
) -> dict[str, tuple[FloatArray, FloatArray]]:
    """The four plots (:data:`PLOT_KEYS`) of a recording over the ``window_s`` seconds up
    to ``t_s``: (time relative to ``t_s`` (s, <= 0), values), at most ``max_points``
    (every k-th tick). Injected rotation is ``injected_rad / dt_s`` in deg/s, the
    live plot's quantity (the rate of change of ``T_VP``'s yaw, resets included)."""
    s = timeline.series(
        ("distance_to_boundary_m", "rc_error_m", "leash_tension_n", "injected_rad", "dt_s"),
        t_s,
        window_s,
    )
    t = s["t_s"]
    step = max(1, math.ceil(len(t) / max_points))
    # Take every step-th tick counting back from the newest, so the newest is always shown.
    sl = slice((len(t) - 1) % step, None, step)
    t_now = float(t[-1]) if len(t) else t_s
    dt = s["dt_s"][sl]
    with np.errstate(divide="ignore", invalid="ignore"):
        injected = np.where(dt > 0, np.degrees(s["injected_rad"][sl]) / dt, np.nan)
    rel = t[sl] - t_now
    return {
        "boundary": (rel, np.array(s["distance_to_boundary_m"][sl])),
        "rc": (rel, np.array(s["rc_error_m"][sl])),
        "tension": (rel, np.array(s["leash_tension_n"][sl])),
        "injected": (rel, injected),
    }
