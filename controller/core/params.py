"""The one parameter schema: names, units, bounds, defaults, labels.

Every consumer reads this module: the console builds its sliders from
:data:`SCHEMA` (label, bounds, step), MQTT ``cmd/params`` and lab config files
are validated by :meth:`Params.updated`, recordings store
:meth:`Params.as_dict`. A parameter is one field of :class:`Params`; its
metadata is given with :func:`param` next to the field so the two cannot drift
apart.

Gains are *absolute* (virtual rotation / physical rotation), not OpenRDW's
offsets: OpenRDW's +0.49 / -0.20 are the absolute gains 1.49 / 0.80.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

from controller.core.errors import InputError

__all__ = ["SCHEMA", "ParamError", "ParamSpec", "Params", "stage_param"]


class ParamError(InputError):
    """A parameter update was refused; nothing of it was applied.

    ``problems`` lists one human-readable sentence per offending parameter,
    each naming the parameter and what was wrong (value, type or bounds).
    """

    def __init__(self, problems: list[str]) -> None:
        super().__init__("; ".join(problems))
        self.problems = tuple(problems)


@dataclass(frozen=True)
class ParamSpec:
    """Metadata of one parameter.

    ``kind`` is ``"float"``, ``"int"``, ``"bool"`` or ``"choice"``. Numeric
    parameters have inclusive bounds ``[lo, hi]`` and a slider ``step``;
    choices list their allowed strings in ``choices``; a choice backed by a
    stage registry (``registry``, e.g. ``"ahg.redirectors"``) gets the
    registered names as its choices when the schema is completed.
    """

    name: str
    label: str
    unit: str
    group: str
    kind: str
    default: Any
    lo: float | None = None
    hi: float | None = None
    step: float | None = None
    choices: tuple[str, ...] = ()
    doc: str = ""
    live: bool = True  # may change while a session runs (console slider)
    registry: str = ""  # entry-point group whose names are the choices

    def check(self, value: object) -> tuple[object, str | None]:
        """Coerce ``value`` to this parameter's type; return (value, problem)."""
        if self.kind == "bool":
            if isinstance(value, bool):
                return value, None
            return value, f"{self.name}: expected true or false, got {value!r}"
        if self.kind == "choice":
            if isinstance(value, str) and value in self.choices:
                return value, None
            return value, f"{self.name}: expected one of {list(self.choices)}, got {value!r}"
        if isinstance(value, bool) or not isinstance(value, int | float):
            return value, f"{self.name}: expected a number, got {type(value).__name__} {value!r}"
        try:
            number = float(value)
        except OverflowError:  # an int beyond float range (JSON allows any length)
            bounds = f"[{self.lo:g}, {self.hi:g}] {self.unit}".rstrip()
            return value, f"{self.name}: {str(value)[:20]}... is outside its bounds {bounds}"
        if not math.isfinite(number):
            return value, f"{self.name}: expected a finite number, got {value!r}"
        if self.kind == "int" and number != int(number):
            return value, f"{self.name}: expected an integer, got {value!r}"
        assert self.lo is not None
        assert self.hi is not None
        if not self.lo <= number <= self.hi:
            bounds = f"[{self.lo:g}, {self.hi:g}] {self.unit}".rstrip()
            return value, f"{self.name}: {value!r} is outside its bounds {bounds}"
        # an int parameter's value is an int (compiled, a float variable cannot hold one)
        return (int(number) if self.kind == "int" else number), None


def param(
    default: Any,
    *,
    label: str,
    unit: str = "",
    group: str,
    lo: float | None = None,
    hi: float | None = None,
    step: float | None = None,
    choices: tuple[str, ...] = (),
    doc: str = "",
    live: bool = True,
    registry: str = "",
) -> Any:
    """Declare a :class:`Params` field together with its :class:`ParamSpec`."""
    if isinstance(default, bool):
        kind = "bool"
    elif choices or registry:
        kind = "choice"
    elif isinstance(default, int):
        kind = "int"
    else:
        kind = "float"
    meta = {
        "spec": {
            "label": label,
            "unit": unit,
            "group": group,
            "kind": kind,
            "default": default,
            "lo": lo,
            "hi": hi,
            "step": step,
            "choices": choices,
            "doc": doc,
            "live": live,
            "registry": registry,
        }
    }
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class Params:
    """All tunable parameters. Units are in the names; see :data:`SCHEMA`."""

    condition: str = param(
        "haptics",
        label="Condition",
        group="session",
        choices=("haptics", "none"),
        live=False,
        doc="haptics: S2C with the dog, robot and leash guidance (the paper's treatment); "
        "none: S2C and resets only, no dog guidance and no robot (its control).",
    )
    # --- stages: names in the registries (controller.core.registry) ----------------
    redirector: str = param(
        "s2c",
        label="Redirector",
        group="redirection",
        registry="ahg.redirectors",
        live=False,
        doc="A registered redirector (ahg.redirectors). s2c: steer-to-center (Razzaque 2005, "
        "as in OpenRDW); none: no redirection; s2c-openrdw, s2o (steer-to-orbit), apf-thomas, "
        "apf-messinger: OpenRDW's (docs/openrdw.md).",
    )
    resetter: str = param(
        "freeze-turn",
        label="Resetter",
        group="redirection",
        registry="ahg.resetters",
        live=False,
        doc="A registered resetter (ahg.resetters). freeze-turn: the virtual world is frozen "
        "while the user turns (the paper's control condition); two-one-turn: OpenRDW's 2:1 "
        "turn, 180° physically, 360° virtually; two-one-center: the world turns 360° during "
        "the physical turn to face the room centre; apf: OpenRDW's APF reset "
        "(docs/openrdw.md).",
    )
    object_of_interest: str = param(
        "dog",
        label="Object of interest",
        group="companion",
        registry="ahg.objects",
        live=False,
        doc="The virtual object the robot renders (ahg.objects). dog: the leashed companion "
        "(the paper's); prop: the robot holds the physical place of a nearby virtual object.",
    )
    robot: str = param(
        "elegoo-v4",
        label="Robot",
        group="robot",
        registry="ahg.robots",
        live=False,
        doc="The robot model and drive (ahg.robots). elegoo-v4: the ELEGOO Smart Robot Car V4 "
        "with the arc follower.",
    )
    # --- redirection: steer-to-center (OpenRDW defaults) -------------------------

    curvature_radius_m: float = param(
        7.5,
        label="Curvature radius (m)",
        unit="m",
        group="redirection",
        lo=1.0,
        hi=50.0,
        step=0.5,
        doc="Radius of the physical arc walked while the virtual path is straight. "
        "OpenRDW uses 7.5 m; Steinicke et al. 2010 found 22 m undetectable.",
    )
    max_rotation_gain: float = param(
        1.49,
        label="Max rotation gain",
        group="redirection",
        lo=1.0,
        hi=3.0,
        step=0.01,
        doc="Absolute gain applied when the user turns away from the steering direction "
        "(OpenRDW offset +0.49).",
    )
    min_rotation_gain: float = param(
        0.80,
        label="Min rotation gain",
        group="redirection",
        lo=0.1,
        hi=1.0,
        step=0.01,
        doc="Absolute gain applied when the user turns toward the steering direction "
        "(OpenRDW offset -0.20).",
    )
    curvature_cap_deg_s: float = param(
        15.0,
        label="Curvature cap (deg/s)",
        unit="deg/s",
        group="redirection",
        lo=0.0,
        hi=90.0,
        step=0.5,
        doc="Upper bound on rotation injected by curvature gain.",
    )
    rotation_cap_deg_s: float = param(
        30.0,
        label="Rotation cap (deg/s)",
        unit="deg/s",
        group="redirection",
        lo=0.0,
        hi=180.0,
        step=1.0,
        doc="Upper bound on rotation injected by rotation gain.",
    )
    movement_threshold_mps: float = param(
        0.2,
        label="Movement threshold (m/s)",
        unit="m/s",
        group="redirection",
        lo=0.0,
        hi=2.0,
        step=0.05,
        doc="Below this walking speed no curvature gain is applied.",
    )
    rotation_threshold_deg_s: float = param(
        1.5,
        label="Rotation threshold (deg/s)",
        unit="deg/s",
        group="redirection",
        lo=0.0,
        hi=90.0,
        step=0.5,
        doc="Below this turning rate no rotation gain is applied.",
    )
    bearing_threshold_deg: float = param(
        160.0,
        label="Temporary-target bearing (deg)",
        unit="deg",
        group="redirection",
        lo=90.0,
        hi=180.0,
        step=1.0,
        doc="Bearing to the centre beyond which S2C steers to a temporary target instead.",
    )
    temp_target_distance_m: float = param(
        4.0,
        label="Temporary-target distance (m)",
        unit="m",
        group="redirection",
        lo=0.5,
        hi=20.0,
        step=0.5,
        doc="Distance of the temporary target, 90° off the heading.",
    )
    damping_distance_m: float = param(
        1.25,
        label="Damping distance (m)",
        unit="m",
        group="redirection",
        lo=0.0,
        hi=5.0,
        step=0.05,
        doc="Redirection is scaled down linearly within this distance of the target.",
    )
    damping_bearing_deg: float = param(
        45.0,
        label="Damping bearing (deg)",
        unit="deg",
        group="redirection",
        lo=0.0,
        hi=180.0,
        step=1.0,
        doc="Redirection is scaled by sin(90° b / this) for bearings b below it.",
    )
    smoothing_time_s: float = param(
        0.0832,
        label="Smoothing time constant (s)",
        unit="s",
        group="redirection",
        lo=0.0,
        hi=2.0,
        step=0.01,
        doc="First-order smoothing of injected rotation, in time so it does "
        "not depend on the tick rate. 0.0832 s equals OpenRDW's 0.125 per frame at 90 Hz: "
        "-(1/90) / ln(1 - 0.125).",
    )
    # --- resets ------------------------------------------------------------------
    reset_buffer_m: float = param(
        0.5,
        label="Reset buffer (m)",
        unit="m",
        group="resets",
        lo=0.1,
        hi=2.0,
        step=0.05,
        doc="A reset starts when the user is this close to a boundary and heading into it.",
    )
    reset_end_tolerance_deg: float = param(
        10.0,
        label="Reset end tolerance (deg)",
        unit="deg",
        group="resets",
        lo=1.0,
        hi=60.0,
        step=1.0,
        doc="A reset ends when the physical heading is this close to the reset heading "
        "(the heading-target resetters; OpenRDW's two-one-turn and apf end when their turn "
        "is complete).",
    )
    reset_check: str = param(
        "nearest-wall",
        label="Reset trigger",
        group="resets",
        choices=("nearest-wall", "every-wall"),
        live=False,
        doc="nearest-wall: within the reset buffer of the nearest wall point and heading "
        "into it (this project's original trigger); every-wall: OpenRDW's, within the buffer "
        "of any wall segment or corner (or another user) and heading into it "
        "(docs/openrdw.md).",
    )
    # --- companion (dog) ---------------------------------------------------------
    dog_lead_m: float = param(
        0.9,
        label="Dog lead distance (m)",
        unit="m",
        group="companion",
        lo=0.2,
        hi=3.0,
        step=0.05,
        doc="How far ahead of the user the dog walks in follow mode (virtual).",
    )
    dog_side_offset_m: float = param(
        0.3,
        label="Dog side offset (m)",
        unit="m",
        group="companion",
        lo=-1.5,
        hi=1.5,
        step=0.05,
        doc="Lateral offset of the dog in follow mode; positive is to the user's left.",
    )
    dog_speed_mps: float = param(
        1.6,
        label="Dog max speed (m/s)",
        unit="m/s",
        group="companion",
        lo=0.1,
        hi=4.0,
        step=0.05,
        doc="Top speed of the virtual dog.",
    )
    dog_accel_mps2: float = param(
        2.0,
        label="Dog acceleration (m/s²)",
        unit="m/s²",
        group="companion",
        lo=0.1,
        hi=10.0,
        step=0.1,
        doc="Acceleration limit of the virtual dog.",
    )
    goal_snap_radius_m: float = param(
        2.0,
        label="Goal snap radius (m)",
        unit="m",
        group="companion",
        lo=0.0,
        hi=10.0,
        step=0.1,
        doc="A labelled potential goal this close to the distract vector's end is "
        "taken as the dog's goal (paper fig. 4).",
    )
    goal_clearance_m: float = param(
        0.5,
        label="Goal clearance (m)",
        unit="m",
        group="companion",
        lo=0.0,
        hi=3.0,
        step=0.05,
        doc="Distance kept from city geometry when the distract ray is blocked.",
    )
    # --- leash and guidance --------------------------------------------------------
    leash_slack_m: float = param(
        1.0,
        label="Leash slack (m)",
        unit="m",
        group="leash",
        lo=0.2,
        hi=3.0,
        step=0.05,
        doc="Rest length of the elastic leash: no tension below it.",
    )
    leash_stiffness_n_per_m: float = param(
        20.0,
        label="Leash stiffness (N/m)",
        unit="N/m",
        group="leash",
        lo=1.0,
        hi=200.0,
        step=1.0,
        doc="Spring constant of the elastic leash beyond its slack length.",
    )
    leash_max_tension_n: float = param(
        15.0,
        label="Leash max tension (N)",
        unit="N",
        group="leash",
        lo=1.0,
        hi=50.0,
        step=0.5,
        doc="Tension is limited to this (the robot's traction limit).",
    )
    tug_tension_n: float = param(
        3.0,
        label="Tug tension (N)",
        unit="N",
        group="leash",
        lo=0.0,
        hi=30.0,
        step=0.1,
        doc="Tension the robot aims to render when it tugs the user away from a wall.",
    )
    guidance_trigger_distance_m: float = param(
        1.0,
        label="Guidance trigger distance (m)",
        unit="m",
        group="leash",
        lo=0.2,
        hi=3.0,
        step=0.05,
        doc="Guidance (dog distract + tug) starts this close to a boundary when the "
        "user heads toward it.",
    )
    # --- guidance (docs/guidance.md; the paper's values are the "paper" preset) ------
    guidance_trigger: str = param(
        "time",
        label="Guidance trigger",
        group="guidance",
        choices=("time", "distance"),
        doc="time: guidance starts when the predicted time to reach the reset buffer at the "
        "current walking velocity drops below guidance_lead_s; distance: within "
        "guidance_trigger_distance_m of a wall and heading toward it (the paper's).",
    )
    guidance_lead_s: float = param(
        6.0,
        label="Guidance lead time (s)",
        unit="s",
        group="guidance",
        lo=0.2,
        hi=10.0,
        step=0.1,
        doc="Time trigger: guidance starts this long before the user would reach the reset "
        "buffer. 6 s: tuned on seeds 101-120 (docs/guidance.md; 2.5 s, two steps of reaction "
        "plus the time a 0.4 m/s robot needs to move 0.5 m aside, left the dog distracting "
        "too briefly for the distraction's redirection to turn the walker).",
    )
    guidance_release_s: float = param(
        1.0,
        label="Guidance release margin (s)",
        unit="s",
        group="guidance",
        lo=0.0,
        hi=5.0,
        step=0.1,
        doc="Time trigger hysteresis: guidance stops once the predicted time exceeds "
        "guidance_lead_s plus this.",
    )
    guidance_velocity_tau_s: float = param(
        0.3,
        label="Walking velocity filter (s)",
        unit="s",
        group="guidance",
        lo=0.0,
        hi=2.0,
        step=0.05,
        doc="Time constant of the low-pass on tracked walking velocity (time trigger, user "
        "prediction). 0.3 s smooths the head's step-to-step sway (about 0.5 s per step).",
    )
    distract_goal_frame: str = param(
        "P",
        label="Distract goal held in",
        group="guidance",
        choices=("P", "V"),
        doc="P: the distract goal is held in the room (chosen by figure 4, then fixed in P; "
        "chosen again when a reset ends), so the dog is ahead of a user who has turned to "
        "the centre; V: held in the city (the paper's), so a freeze-turn reset carries it "
        "round with the user, behind them.",
    )
    companion_within_robot_limits: bool = param(
        True,
        label="Dog within robot limits",
        group="guidance",
        doc="The dog's speed, acceleration and turn rate in the room frame P never exceed "
        "what the robot can do (robot_max_speed_mps x companion_speed_fraction, "
        "robot_max_accel_mps2, the wheel-speed bound on turning), so r* stays reachable.",
    )
    companion_speed_fraction: float = param(
        0.8,
        label="Dog speed share of robot max",
        group="guidance",
        lo=0.1,
        hi=1.0,
        step=0.05,
        doc="The dog moves in P at most at this fraction of robot_max_speed_mps; the rest is "
        "the headroom the drive needs to correct errors and to turn (a differential drive "
        "at full speed cannot turn).",
    )
    companion_robot_gap_m: float = param(
        0.15,
        label="Dog held to robot (m)",
        unit="m",
        group="guidance",
        lo=0.0,
        hi=3.0,
        step=0.05,
        doc="The dog is never drawn farther than this from the tracked robot (frame P, "
        "centre to centre): the robot is the dog's body, so a user who walks round the dog "
        "they see walks round the robot, and a distract run starts from where the robot "
        "is. 0.15 m: a walker keeps its centre 0.55 m from a dog's (0.25 m body plus "
        "the 0.3 m dog), and a robot closer than 0.41 m to a user's centre touches them "
        "(0.25 + 0.16 m), so the robot must be within 0.14 m of the dog drawn. 0 turns "
        "it off (the dog runs on its own and the robot follows as it can).",
    )
    companion_drawn_inward_m: float = param(
        0.75,
        label="Dog drawn inward of robot within (m)",
        unit="m",
        group="guidance",
        lo=0.0,
        hi=10.0,
        step=0.25,
        doc="While its user is within this of the robot (centre to centre), the held dog "
        "is drawn up to companion_robot_gap_m from the tracked robot toward the user's "
        "heading line (companion.inward_of) instead of ahead of the robot toward its "
        "target; the robot is still sent to the dog that leads it. The walker walks round "
        "the dog it sees only while it is in view, and a walker setting off after a reset "
        "keeps a dog at the edge of its view as it turns toward it: drawn ahead, the dog "
        "was just out of view and the robot, inside it, unavoided (session 8, lab-6x6, "
        "two users). Drawn inward it is seen first and passed on the walker's side. 0.75 m: "
        "chosen of 0.5, 0.75, 1.0, 1.5, 2.5 m on seeds 1..10 and 101..110 by all contacts "
        "(own user / other user / robot-robot, 9 / 18 / 3 with it off; 0.75 m 1 / 14 / 0, "
        "1.0 m 0 / 21 / 1, 0.5 m 10 / 15 / 1: too late), the holdout 11..20 agreeing "
        "(0.75 m 0 / 6 / 0, 1.0 m 1 / 9 / 0); alone in lab-6x6 2.25 BiPs against 1.0 m's "
        "2.15 (seeds 1..20, sd about 2). 0 turns it off.",
    )
    dog_side: str = param(
        "centre",
        label="Dog side",
        group="guidance",
        choices=("centre", "fixed"),
        doc="centre: the dog walks |dog_side_offset_m| to the side of the user that faces the "
        "room centre (blended over 0.5 m of lateral offset, so it does not flip); fixed: "
        "dog_side_offset_m as given (the paper's).",
    )
    tug_max_bearing_deg: float = param(
        100.0,
        label="Tug max bearing (deg)",
        unit="deg",
        group="guidance",
        lo=30.0,
        hi=180.0,
        step=5.0,
        doc="The robot's goal is kept within this bearing of the walking user's heading, so "
        "the leash pulls from ahead or the side, never from behind (a pull from behind slows "
        "a walker, it does not steer). 180: anywhere (the paper's).",
    )
    tug_max_rc_error_m: float = param(
        0.6,
        label="Tug only within RC error (m)",
        unit="m",
        group="guidance",
        lo=0.05,
        hi=20.0,
        step=0.05,
        doc="While the robot is farther than this from r*, its goal stays within the leash's "
        "slack (no tug: a tug from a robot that is not where the dog is tells the user "
        "nothing). 20: always tug (the paper's).",
    )
    drive_feedforward: bool = param(
        True,
        label="Drive feed-forward",
        group="guidance",
        doc="The drive adds the goal's own velocity (along the robot's heading) to its "
        "distance-proportional speed, and aims at where the goal will be after "
        "pose_to_wheel_delay_s; off: v = robot_speed_gain_per_s x distance (the paper's).",
    )
    pose_to_wheel_delay_s: float = param(
        0.02,
        label="Pose-to-wheel delay (s)",
        unit="s",
        group="guidance",
        lo=0.0,
        hi=0.5,
        step=0.005,
        doc="Time from a tracked pose to the wheels acting on it; the user and the goal are "
        "predicted this far ahead. 0.02 s: half a 90 Hz tick on average (5.6 ms), the 7-byte "
        "serial frame at 9600 baud with its decode (ahg bench serial p99 8-9 ms) and the "
        "MQTT hop (ahg bench mqtt, under 1 ms), rounded up.",
    )
    distract_redirection_gain: float = param(
        1.0,
        label="Redirection gain while distracting",
        group="guidance",
        lo=1.0,
        hi=10.0,
        step=0.1,
        doc="While the dog distracts, steer-to-center's injected rotation is multiplied by this "
        "(capped at distract_redirection_cap_deg_s). The paper's reason for distract mode "
        "(section IV-B): attention on the dog 'allows the system to apply stronger redirection' "
        "(Peck et al. 2009). 1: the same gains as without the dog. The size is a controller "
        "choice: the simulated participant does not perceive redirection (docs/guidance.md).",
    )
    distract_baseline_deg_s: float = param(
        30.0,
        label="Baseline rotation while distracting (deg/s)",
        unit="deg/s",
        group="guidance",
        lo=0.0,
        hi=90.0,
        step=1.0,
        doc="While the dog distracts and the user walks, steer-to-center injects at least this "
        "rate toward its steering direction, whatever the walking speed (a rate, not a "
        "curvature: a walker slowed by the leash still turns). 0: none (the paper's). 30: tuned "
        "on seeds 101-120 within the cap (docs/guidance.md).",
    )
    distract_redirection_cap_deg_s: float = param(
        30.0,
        label="Redirection cap while distracting (deg/s)",
        unit="deg/s",
        group="guidance",
        lo=0.0,
        hi=180.0,
        step=1.0,
        doc="Upper bound on the boosted injection while the dog distracts (never below what "
        "steer-to-center injects without the boost). 30 deg/s: steer-to-center's own rotation "
        "cap (rotation_cap_deg_s), the largest rate this controller injects outside resets.",
    )
    # --- robot -------------------------------------------------------------------
    robot_max_speed_mps: float = param(
        0.5,
        label="Robot max speed (m/s)",
        unit="m/s",
        group="robot",
        lo=0.05,
        hi=3.0,
        step=0.01,
        doc="Upper bound on each wheel's commanded speed (the robot profile sets it).",
    )
    robot_max_accel_mps2: float = param(
        1.0,
        label="Robot max acceleration (m/s²)",
        unit="m/s²",
        group="robot",
        lo=0.1,
        hi=5.0,
        step=0.1,
        doc="Upper bound on the change of commanded wheel speed.",
    )
    robot_room_margin_m: float = param(
        0.3,
        label="Robot room margin (m)",
        unit="m",
        group="robot",
        lo=0.05,
        hi=1.5,
        step=0.05,
        doc="The robot's goal is kept at least this far inside the room boundary.",
    )
    robot_goal_tolerance_m: float = param(
        0.08,
        label="Robot goal tolerance (m)",
        unit="m",
        group="robot",
        lo=0.01,
        hi=0.5,
        step=0.01,
        doc="The robot stops within this distance of its goal (with hysteresis).",
    )
    robot_speed_gain_per_s: float = param(
        1.5,
        label="Robot speed gain (1/s)",
        unit="1/s",
        group="robot",
        lo=0.1,
        hi=10.0,
        step=0.1,
        doc="Commanded speed per metre of distance to the goal, before the limit.",
    )
    robot_turn_in_place_deg: float = param(
        70.0,
        label="Robot turn-in-place bearing (deg)",
        unit="deg",
        group="robot",
        lo=10.0,
        hi=180.0,
        step=1.0,
        doc="Beyond this bearing to its goal the robot turns in place first.",
    )
    robot_min_user_distance_m: float = param(
        0.45,
        label="Robot min distance to user (m)",
        unit="m",
        group="robot",
        lo=0.2,
        hi=1.5,
        step=0.05,
        doc="The robot's goal is kept at least this far from the user's feet.",
    )
    robot_walker_gap_m: float = param(
        0.15,
        label="Robot gap to walkers (m)",
        unit="m",
        group="robot",
        lo=0.0,
        hi=1.0,
        step=0.05,
        doc="Gap kept between the robot's body and a user's body (0.25 m radius) when the "
        "robot steps out of a walker's way (controller/core/clearance.py).",
    )
    robot_walker_horizon_s: float = param(
        1.5,
        label="Robot look-ahead for walkers (s)",
        unit="s",
        group="robot",
        lo=0.0,
        hi=5.0,
        step=0.1,
        doc="The robot keeps out of the strip each walker sweeps over this time: the ELEGOO "
        "needs about 1.1 s to turn and move aside 0.4 m (controller/core/clearance.py); "
        "0 keeps only the user's body clear.",
    )
    robot_evade_horizon_s: float = param(
        1.5,
        label="Robot evasion look-ahead (s)",
        unit="s",
        group="robot",
        lo=0.0,
        hi=3.0,
        step=0.1,
        doc="The drive's last supervisor predicts every user and other robot at their "
        "tracked velocity this far ahead; a command that would bring the robot's body "
        "into one (touching a user, within robot_clearance_m of a robot) is "
        "replaced by a stop, a straight drive or a turn toward an escape direction, "
        "whichever keeps the gaps open (controller/core/drive.py, evade). 1.5 s, as "
        "robot_walker_horizon_s: the ELEGOO needs about 1.1 s to turn and move 0.4 m "
        "aside; 0 turns it off.",
    )
    robot_evade_leash: bool = param(
        True,
        label="Evasion predicts the leash's drag",
        group="robot",
        doc="The drive's evasion predicts the robot dragged after the leash's handle "
        "wherever the leash would be past its maximum stretch (the handle straight on at "
        "the user's walking velocity), so a robot about to be pulled along its user's "
        "path gets out of the way of a body on it instead of stopping there.",
    )
    drift_compensation: bool = param(
        True,
        label="Drift compensation",
        group="robot",
        doc="Estimate wheel bias from tracked vs commanded motion and compensate it.",
    )
    # --- several users in one room --------------------------------------------------
    user_collision_distance_m: float = param(
        1.0,
        label="User-user reset distance (m)",
        unit="m",
        group="agents",
        lo=0.3,
        hi=3.0,
        step=0.05,
        doc="A user heading toward another user closer than this is reset (a BiP of cause "
        "'user'), turning away from them. 1.0 m is two body widths of clearance: an "
        "assumption, not a published threshold.",
    )
    robot_other_user_distance_m: float = param(
        1.0,
        label="Robot distance to other users (m)",
        unit="m",
        group="agents",
        lo=0.3,
        hi=3.0,
        step=0.05,
        doc="A robot's goal is kept this far from users other than its own: they do not "
        "see it (it is not in their virtual world), so it keeps out of their way.",
    )
    robot_other_user_side_m: float = param(
        3.0,
        label="Robot behind its user from others within (m)",
        unit="m",
        group="agents",
        lo=0.0,
        hi=6.0,
        step=0.1,
        doc="While another user is within this of a robot's own user (centre to centre), "
        "the robot's goal is kept on its own user's far side from them (no nearer to them "
        "along the line between the two users than its own user is), so the robot, and "
        "its path when the leash drags it after its user, is never between the two. "
        "robot_other_user_distance_m acts only within 1 m of the other user, too late "
        "for a robot at the leash's end (1.75 m) whose user walks away at twice its "
        "speed: in session 6 that dragged 9 robots into the other user (lab-6x6, two "
        "users, seeds 1..10). 3.0 m: a robot within the leash's maximum stretch of its "
        "user's hand (1.75 m) touches someone within 0.41 m of it, 2.16 m from the user, "
        "plus the 0.8 m two walkers close in about 0.3 s; 2.0 m was too late (17 robots "
        "into the other user over seeds 1..10) and 2.5 m drew more walkers into their own "
        "robot (10). 0 turns it off.",
    )
    robot_clearance_m: float = param(
        0.2,
        label="Robot clearance (m)",
        unit="m",
        group="agents",
        lo=0.0,
        hi=1.5,
        step=0.05,
        doc="Gap kept between two robots' bodies (goals and the drive supervisor).",
    )
    # --- safety ------------------------------------------------------------------
    tracking_timeout_s: float = param(
        0.1,
        label="Tracking timeout (s)",
        unit="s",
        group="safety",
        lo=0.02,
        hi=1.0,
        step=0.01,
        doc="Tracking older than this stops the robot until fresh poses return.",
    )

    extra: Mapping[str, Any] = field(default_factory=dict)
    """Values of stage-declared parameters (``"<stage>.<name>"``) that differ from
    their defaults; read them with :meth:`value`."""

    def value(self, name: str) -> Any:
        """Any parameter by name: a field, or a stage-declared one (its default if unset)."""
        if "." in name:
            found = self.extra.get(name)
            return SCHEMA[name].default if found is None else found
        return getattr(self, name)

    def updated(self, changes: Mapping[str, object]) -> Params:
        """Return a copy with ``changes`` applied, all or nothing.

        Raises :class:`ParamError` naming every unknown parameter, wrong type,
        non-finite value, out-of-bounds value and violated cross-constraint.
        """
        problems: list[str] = []
        clean: dict[str, object] = {}
        for name, value in changes.items():
            spec = SCHEMA.get(name)
            if spec is None:
                problems.append(f"{name}: unknown parameter")
                continue
            coerced, problem = spec.check(value)
            if problem:
                problems.append(problem)
            else:
                clean[name] = coerced
        if problems:
            raise ParamError(problems)
        staged = {n: v for n, v in clean.items() if "." in n}
        fields_ = {n: v for n, v in clean.items() if "." not in n}
        if staged:
            extra = {**self.extra, **staged}
            fields_["extra"] = {n: v for n, v in extra.items() if v != SCHEMA[n].default}
        new = dataclasses.replace(self, **fields_)  # type: ignore[arg-type]
        if new.min_rotation_gain > new.max_rotation_gain:
            raise ParamError(
                [
                    f"min_rotation_gain ({new.min_rotation_gain:g}) must not exceed "
                    f"max_rotation_gain ({new.max_rotation_gain:g})"
                ]
            )
        return new

    def as_dict(self) -> dict[str, object]:
        """All parameters by name (JSON-ready)."""
        return {name: self.value(name) for name in SCHEMA}

    @classmethod
    def from_dict(cls, values: Mapping[str, object]) -> Params:
        """Defaults updated with ``values`` (validated as :meth:`updated`)."""
        return cls().updated(values)


class _Schema(Mapping[str, ParamSpec]):
    """Parameter name -> :class:`ParamSpec`: the fields of :class:`Params`, then
    every registered stage's declared parameters.

    Completed on first use (not at import), because the stage registries load
    entry points: choices backed by a registry get its names then, and stage
    parameters are appended in registry order.
    """

    def __init__(self) -> None:
        self._specs: dict[str, ParamSpec] = {}
        for f in dataclasses.fields(Params):
            meta = f.metadata.get("spec")
            if meta is not None:
                self._specs[f.name] = ParamSpec(name=f.name, **meta)
        self._complete = False

    def _completed(self) -> dict[str, ParamSpec]:
        if not self._complete:
            self._complete = True  # first, so a stage module importing params cannot recurse
            from controller.core import registry

            registry.on_schema_change(self.refresh)
            specs = self._specs
            for name, spec in list(specs.items()):
                if spec.registry:
                    names = registry.by_group(spec.registry).names()
                    specs[name] = dataclasses.replace(spec, choices=names)
            for group in registry.GROUPS:
                for stage_name, stage in registry.by_group(group).items().items():
                    for spec in getattr(stage, "PARAMS", ()):
                        problem = _stage_param_problem(spec, stage_name, specs)
                        if problem is not None:
                            registry.report(f"{group} {stage_name}: {problem}")
                            continue
                        specs[spec.name] = spec
        return self._specs

    def __getitem__(self, name: str) -> ParamSpec:
        return self._completed()[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._completed())

    def __len__(self) -> int:
        return len(self._completed())

    def refresh(self) -> None:
        """Complete again on next use (after a stage was added or removed in-process)."""
        self.__init__()  # type: ignore[misc]

    def fields(self) -> tuple[str, ...]:
        """The names that are fields of :class:`Params` (no stage parameters)."""
        return tuple(n for n in self._completed() if "." not in n)


def _stage_param_problem(
    spec: ParamSpec, stage_name: str, specs: Mapping[str, ParamSpec]
) -> str | None:
    if not spec.name.startswith(stage_name + "."):
        return f"parameter {spec.name!r} must be namespaced {stage_name + '.'!r}"
    if spec.name in specs:
        return f"parameter {spec.name!r} is declared twice"
    if spec.kind not in {"choice", "bool"} and (spec.lo is None or spec.hi is None):
        return f"parameter {spec.name!r} needs bounds lo and hi"
    return None


def stage_param(
    name: str,
    default: Any,
    *,
    label: str,
    unit: str = "",
    group: str,
    lo: float | None = None,
    hi: float | None = None,
    step: float | None = None,
    choices: tuple[str, ...] = (),
    doc: str = "",
    live: bool = True,
) -> ParamSpec:
    """Declare a stage's own parameter (for its ``PARAMS``); ``name`` is ``"<stage>.<x>"``."""
    spec = param(
        default,
        label=label,
        unit=unit,
        group=group,
        lo=lo,
        hi=hi,
        step=step,
        choices=choices,
        doc=doc,
        live=live,
    ).metadata["spec"]
    return ParamSpec(name=name, **spec)


SCHEMA: Mapping[str, ParamSpec] = _Schema()
"""Parameter name -> :class:`ParamSpec`, in declaration order (fields, then stages')."""
