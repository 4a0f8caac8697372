"""The simulated participant: a walker with a virtual intention and a physical body.

A *model*, not a claim about people. Every parameter of
:class:`ParticipantModel` has its published source or is marked an
ASSUMPTION with the range ``ahg sweep`` covers (assets/sweeps/participant.toml);
the table, the sources and what could not be verified are in
docs/participant-model.md.

What the walker does, each tick (frame P is the room, V the city):

- **Route.** It wants to go along a planned route in the city; it turns its
  physical heading toward the direction that makes its *virtual* heading
  point at the next waypoint (``yaw_P* = yaw_V* - phi``), so redirection
  injected into ``T_VP`` bends its physical path as RDW assumes.
- **Speed.** Comfortable walking speed (Bohannon 1997) times a factor for
  walking in an HMD (slower: Mohler et al. 2007, Janeh et al. 2017, Horsak et
  al. 2021; no difference: Canessa et al. 2019), with a slow Ornstein-Uhlenbeck
  fluctuation; it slows for sharp turns.
- **Boundary.** It sees the boundary's proximity indicator within
  ``boundary_anticipation_m`` of a wall and approaches no faster than would
  let it react and stop ``stop_margin_m`` short of the wall.
- **Resets** as the paper's control participants were told to do them
  (appendix A): after a reaction time it stops, then turns in place in the
  direction the system asks until the indicator disappears (the reset ends),
  reacting to that with the same reaction time, then walks on.
- **Leash.** It feels the pull on its hand one step late (a change of
  direction must be planned in the previous step: Patla et al. 1991; the
  follower of a rein is a lagged reactive system: Ranasinghe et al. 2015). A
  pull from ahead or the side above ``perceptible_tension_n`` turns it toward
  the pull (a leash-guiding robot leads its human: Xiao et al. 2021); from
  ahead it is *led* and matches the leader's pace (Rio, Rhea & Warren 2014);
  a pull from behind slows it and, by default, does not steer it (no
  published data: ASSUMPTION, swept).
- **Dog.** It reacts to the dog it sees (in its field of view, one step
  late): a dog that runs off to distract draws its heading toward it by
  ``dog_attraction``.
- **Bodies it sees.** It walks round what the VE shows it with Moussaïd,
  Helbing & Theraulaz's (2011) two heuristics: of the directions in its
  field it takes the one that brings it nearest its destination given the
  first predicted near-collision on the way, and it walks no faster than
  keeps that near-collision ``user_avoid_tau_s`` away. What it sees
  (:class:`~controller.core.shared_view.ShownBody`, frame V): its own dog
  where the renderer draws it, and with several users the others' avatars
  and their robots drawn as their dogs, each where the body physically is,
  through the viewer's own ``T_VP`` (:func:`controller.core.shared_view.shown_to`).
  A near-collision with an avatar is a predicted distance below
  ``user_avoid_distance_m`` (walkers adapt only when the minimal predicted
  distance is below about 1 m: Olivier et al. 2012); with a dog, bodies
  touching (``dog_body_radius_m``). Moussaïd et al. define the heuristic over
  the first collision with any obstacle in the vision field, so a dog is one.

Walking into a virtual wall is refused: a pull or a dog whose direction leads
into a building ``LOOKAHEAD_M`` ahead is ignored for that tick. ``pulled``
tells the session the walker left its route, so it plans again from where it
is once the pull is over.

:func:`draw_model` draws one participant from a seeded ``random.Random``: the
parameters that vary between people are drawn, the others are the defaults,
and ``overrides`` (from ``ahg sweep`` grids) replace any of them.
"""

from __future__ import annotations

import dataclasses
import math
import random
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Final

from controller.core.frames import Pose2, Transform2, transform_point, wrap_angle
from controller.core.mathfns import atan2, hypot
from controller.core.resets import ResetState
from controller.core.shared_view import AVATAR, ShownBody
from controller.core.values import Value
from controller.sim.normals import normals_of

if TYPE_CHECKING:
    from controller.core.room import Room

__all__ = [
    "DRAWN",
    "DogPercept",
    "Participant",
    "ParticipantModel",
    "draw_model",
    "model_fields",
]

DEG: Final = math.pi / 180.0
LOOKAHEAD_M: Final = 0.8
"""How far ahead (m, V) a pulled or dog-drawn heading is checked for buildings."""
LEADER_MIN_SPEED_MPS: Final = 0.2
"""A dog slower than this is standing, not leading: no pace matching to it
(else a walker and a dog that waits for it would stop each other for good)."""
TURN_WHEN_SLOWER_MPS: Final = 0.3
"""In a reset, the walker turns in place once it has slowed below this."""
BODIES_TOUCH_M: Final = 0.5
"""Centre distance at which two walkers' bodies touch: Moussaïd et al. 2011 take
a body radius of mass / 320 (0.19-0.31 m for 60-100 kg); 2 x 0.25 m, the
project's user footprint (controller.core.step.USER_RADIUS_M). A walker already
closer than ``user_avoid_distance_m`` avoids only touching (their original
rule), so it can still walk past or away."""
AVOID_STEP_DEG: Final = 2.5
"""Spacing of the candidate directions the avoidance compares (Moussaïd et al.
2011 compare a discretised field; reimplementations use 1-3°)."""


@dataclass(frozen=True, slots=True)
class ParticipantModel:
    """One participant's parameters (SI units; angles in degrees where named so).

    Sources per field in docs/participant-model.md; "ASSUMPTION" marks a value
    with no published figure behind it, swept by assets/sweeps/participant.toml.
    Fields in :data:`DRAWN` are drawn per participant by :func:`draw_model`.
    """

    # --- walking -------------------------------------------------------------------
    comfortable_speed_mps: float = 1.39
    """Comfortable walking speed without an HMD. Bohannon 1997 (Age and Ageing
    26:15-19): group means 1.27-1.46 m/s for adults 20-79; the paper's
    participants were 24.6 years old on average. Drawn U(1.27, 1.46)."""
    hmd_speed_factor: float = 0.9
    """Walking speed in the HMD / without it. Slower in an HMD (Mohler et al.
    2007; Janeh et al. 2017; Horsak et al. 2021), no difference in Canessa et
    al. 2019. Magnitude: ASSUMPTION, drawn U(0.80, 1.00), swept 0.75-1.0."""
    speed_noise_fraction: float = 0.06
    """Std of the OU speed fluctuation, fraction of the HMD speed. ASSUMPTION."""
    speed_noise_tau_s: float = 2.0
    """Correlation time of the speed fluctuation. ASSUMPTION."""
    accel_mps2: float = 0.8
    """Speeding up (reaches 1.2 m/s in 1.5 s, about three steps). ASSUMPTION."""
    decel_mps2: float = 2.0
    """Ordinary slowing down (turns, being held back). ASSUMPTION."""
    stop_decel_mps2: float = 3.0
    """Deliberate stop (the reset instruction). ASSUMPTION, swept 2-4."""
    step_time_s: float = 0.55
    """One step (cadence ~110 steps/min). ASSUMPTION (typical adult cadence,
    not verified here), drawn U(0.50, 0.60). Sets the tug and dog lags."""
    heading_gain_per_s: float = 3.0
    """Turn rate per radian of heading error while walking. ASSUMPTION."""
    max_turn_rate_walking_deg_s: float = 90.0
    """ASSUMPTION, drawn U(70, 110)."""
    in_place_turn_rate_deg_s: float = 90.0
    """Turning in place during a reset. ASSUMPTION, drawn U(70, 110)."""
    sway_deg: float = 1.0
    """Std of a slow OU wobble of the intended heading. ASSUMPTION."""
    sway_tau_s: float = 1.5
    waypoint_radius_m: float = 1.0
    """A waypoint counts as reached within this distance (V). Planner detail."""
    slow_turn_deg: float = 50.0
    """Heading errors beyond this make the walker slow right down. ASSUMPTION."""

    # --- boundary and resets (paper appendix A) --------------------------------------
    reaction_time_s: float = 0.25
    """Reaction to the boundary indicator appearing or disappearing.
    ASSUMPTION (a simple visual reaction time), swept 0.2-0.6."""
    boundary_anticipation_m: float = 1.0
    """The proximity indicator is in view within this distance of a wall; the
    walker then approaches no faster than it could react and stop
    ``stop_margin_m`` short of the wall. ASSUMPTION, swept 0 (no anticipation)
    to 1.5."""
    stop_margin_m: float = 0.1
    """How far short of the wall an anticipating walker plans to be able to stop.
    ASSUMPTION."""

    # --- leash -----------------------------------------------------------------------
    perceptible_tension_n: float = 1.0
    """Tension (N) below which the pull is not acted on. ASSUMPTION, swept 0.5-3."""
    tug_lag_steps: float = 1.0
    """Lag of the response to a tug, in steps (Patla et al. 1991: a change of
    direction is planned one step ahead; Ranasinghe et al. 2015: a lagged,
    reactive follower). Swept 0.5-2."""
    tug_compliance_per_n: float = 0.35
    """Weight per newton above the threshold with which the intended heading turns
    toward a pull from ahead or the side. ASSUMPTION, swept 0.1-0.6."""
    max_compliance: float = 0.9
    """Cap of that weight (1 = walk straight along the pull). ASSUMPTION."""
    led_cone_deg: float = 45.0
    """A pull within this angle of the heading *leads*: pace matching applies.
    ASSUMPTION."""
    leader_speed_weight: float = 0.5
    """When led, the walking speed moves this far toward the leader's (the dog's)
    speed: Rio, Rhea & Warren 2014 (followers match a leader's speed; weight 1
    there, with followers told to follow). ASSUMPTION for a participant with a
    goal of its own, swept 0-1."""
    behind_steer_fraction: float = 0.0
    """Fraction of the side-pull steering that a pull from behind (beyond 90°)
    still produces. No published data: ASSUMPTION, swept 0-0.5."""
    behind_slow_per_n: float = 0.08
    """Speed reduction per newton above the threshold of the backward component of
    a pull. No published data: ASSUMPTION, swept 0-0.2."""
    behind_min_speed_fraction: float = 0.3
    """A pull from behind never slows the walker below this fraction. ASSUMPTION."""

    # --- the dog it sees ------------------------------------------------------------
    fov_half_deg: float = 55.0
    """Half the horizontal field of view in which the dog is seen (an HMD's
    ~110°). ASSUMPTION."""
    dog_visible_m: float = 10.0
    """The dog is noticed up to this far (V). ASSUMPTION."""
    dog_attraction: float = 0.25
    """Weight with which a distracting dog in view draws the intended heading
    toward it. ASSUMPTION, swept 0-0.75."""

    # --- bodies it sees: other users' avatars, its own and the others' dogs ------------
    user_avoid_horizon_m: float = 10.0
    """``d_max`` of Moussaïd, Helbing & Theraulaz 2011 (PNAS 108:6884): how far
    ahead (V) the walker looks for a near-collision with a body it is shown (an
    avatar or a dog); 10 m in their two-walker runs. 0 turns the avoidance off."""
    user_avoid_field_half_deg: float = 75.0
    """``phi``: the candidate directions lie within this angle of the current
    heading (75° in Moussaïd et al.'s two-walker runs)."""
    user_avoid_tau_s: float = 0.5
    """``tau``: the walker keeps the first near-collision in its chosen direction
    at least this far away in time, ``v = min(v0, d_h / tau)`` (Moussaïd et al. 2011)."""
    user_avoid_distance_m: float = 1.0
    """Predicted distance between the two centres below which a crossing counts
    as a near-collision to avoid. Olivier, Marin, Crétual & Pettré 2012 (Gait &
    Posture 36(3); abstract, HAL hal-00759480): walkers adapt only when the
    minimal predicted distance is below about 1 m. Moussaïd et al. use bodies
    touching (about 0.5 m); walkers in co-located VR keep more clearance than in
    the real world (Podkosova & Kaufmann 2018, magnitude not verified).
    ASSUMPTION within 0.5-1.5, the range swept."""
    dog_body_radius_m: float = 0.3
    """A dog's body as the walker avoids it, as a circle about its centre: a
    near-collision with a dog is a predicted centre distance below this plus the
    walker's own body radius (half :data:`BODIES_TOUCH_M`: bodies touching, as
    Moussaïd et al. 2011 define it). The dog the XR page draws has a 0.6 m body
    (participant/web/app.js; the console's is 0.55 m), so 0.3 m covers its trunk,
    not its head and tail. How much room people leave a dog is unpublished here:
    ASSUMPTION, swept 0.2-0.45."""

    @property
    def preferred_speed_mps(self) -> float:
        """Walking speed in the HMD (m/s): comfortable speed x HMD factor."""
        return self.comfortable_speed_mps * self.hmd_speed_factor

    @property
    def tug_lag_s(self) -> float:
        """The tug (and dog) response lag in seconds."""
        return self.tug_lag_steps * self.step_time_s


DRAWN: Mapping[str, tuple[float, float]] = {
    "comfortable_speed_mps": (1.27, 1.46),
    "hmd_speed_factor": (0.80, 1.00),
    "step_time_s": (0.50, 0.60),
    "max_turn_rate_walking_deg_s": (70.0, 110.0),
    "in_place_turn_rate_deg_s": (70.0, 110.0),
}
"""Fields drawn per participant, uniformly in these ranges (docs/participant-model.md)."""


def model_fields() -> tuple[str, ...]:
    """The names a grid or override may set."""
    return tuple(f.name for f in dataclasses.fields(ParticipantModel))


def draw_model(
    rng: random.Random, overrides: Mapping[str, float] | None = None
) -> ParticipantModel:
    """One participant: the :data:`DRAWN` fields drawn in order from ``rng`` (always
    all of them, so an override does not shift the others), then ``overrides``.

    Raises ``ValueError`` naming an override that is no model parameter.
    """
    drawn = {name: rng.uniform(lo, hi) for name, (lo, hi) in DRAWN.items()}
    if overrides:
        known = set(model_fields())
        for name, value in overrides.items():
            if name not in known:
                raise ValueError(
                    f"participant parameter {name!r} does not exist; known: {sorted(known)}"
                )
            drawn[name] = float(value)
    return ParticipantModel(**drawn)


class DogPercept(Value):
    """The dog as the renderer shows it: pose in V, speed (m/s) and mode.

    A native value class, not a ``NamedTuple``, for the per-tick cost
    (:class:`controller.core.clearance.Walker` says why); immutable (``Final``)."""

    _fields = ("x_m", "y_m", "speed_mps", "mode")
    __slots__ = _fields
    x_m: Final[float]
    y_m: Final[float]
    speed_mps: Final[float]
    mode: Final[str]

    def __init__(self, x_m: float, y_m: float, speed_mps: float, mode: str) -> None:
        self.x_m = x_m
        self.y_m = y_m
        self.speed_mps = speed_mps
        self.mode = mode


def near_collision_distance_m(
    rx_m: float, ry_m: float, ux_mps: float, uy_mps: float, speed_mps: float, limit_m: float
) -> float:
    """How far (m) a walker at ``speed_mps`` goes before another walker comes closer
    than ``limit_m``: the other is at ``(rx, ry)`` relative to it and moves at
    ``(ux, uy)`` relative to it (both straight on, as Moussaïd et al. 2011 predict).
    ``inf`` if that never happens; 0 when already closer and still approaching."""
    c = rx_m * rx_m + ry_m * ry_m - limit_m * limit_m
    b = rx_m * ux_mps + ry_m * uy_mps  # half of the quadratic's B
    if c <= 0.0:
        return 0.0 if b < 0.0 else math.inf
    a = ux_mps * ux_mps + uy_mps * uy_mps
    if b >= 0.0 or a <= 1e-12:
        return math.inf
    disc = b * b - a * c
    if disc < 0.0:
        return math.inf
    t = (-b - math.sqrt(disc)) / a
    return speed_mps * t


class _Delayed:
    """A value as seen ``lag_s`` late (a sample-and-hold delay line)."""

    def __init__(self, lag_s: float) -> None:
        self.lag_s = lag_s
        self._items: deque[tuple[float, object]] = deque()
        self._current: object = None

    def push(self, t_s: float, value: object) -> object:
        self._items.append((t_s, value))
        cutoff = t_s - self.lag_s + 1e-9
        while self._items and self._items[0][0] <= cutoff:
            self._current = self._items.popleft()[1]
        return self._current


class Participant:
    """A walker following virtual waypoints; owns its physical pose (frame P).

    ``waypoints_V`` is the route in the city; ``segment_speeds_mps``, when
    given (path replay), caps the walking speed on each leg to reproduce the
    recorded timing. ``room`` enables the boundary anticipation.
    """

    def __init__(
        self,
        model: ParticipantModel,
        rng: random.Random,
        pose_P: Pose2,
        waypoints_V: Sequence[tuple[float, float]],
        segment_speeds_mps: Sequence[float] | None = None,
        in_obstacle_V: Callable[[float, float], bool] | None = None,
        room: Room | None = None,
    ) -> None:
        self.model = model
        self.in_obstacle_V = in_obstacle_V
        self.room = room
        self.rng = rng
        self._normals = normals_of(rng)
        self.x_m = pose_P.x_m
        self.y_m = pose_P.y_m
        self.yaw_rad = pose_P.yaw_rad
        self.speed_mps = 0.0
        self.yaw_rate_rad_s = 0.0
        self.t_s = 0.0
        self._speed_noise = 0.0
        self._sway = 0.0
        self.pulled = False
        self._pull = _Delayed(model.tug_lag_s)
        self._dog = _Delayed(model.tug_lag_s)
        self._reset_seen = _Delayed(model.reaction_time_s)
        self._turn_direction = 1.0
        self.set_route(waypoints_V, segment_speeds_mps)

    def set_route(
        self,
        waypoints_V: Sequence[tuple[float, float]],
        segment_speeds_mps: Sequence[float] | None = None,
    ) -> None:
        self.waypoints = list(waypoints_V)
        self.segment_speeds = list(segment_speeds_mps) if segment_speeds_mps is not None else None
        self.index = 0

    @property
    def pose(self) -> Pose2:
        return Pose2(self.x_m, self.y_m, self.yaw_rad)

    @property
    def arrived(self) -> bool:
        return self.index >= len(self.waypoints)

    def update(
        self,
        dt_s: float,
        T_VP: Transform2,
        reset: ResetState | None,
        pull_n: tuple[float, float] | None = None,
        dog: DogPercept | None = None,
        shown: Sequence[ShownBody] = (),
    ) -> Pose2:
        """Move for ``dt_s`` given the current redirection, reset, leash force on the
        hand (N, frame P), the dog shown (V; what draws and leads it) and the bodies
        the VE shows it (V: its own dog, the other users' avatars and dogs), which it
        walks round; return the new pose."""
        m = self.model
        normals = self._normals
        self.t_s += dt_s
        decay = math.exp(-dt_s / m.speed_noise_tau_s)
        self._speed_noise = self._speed_noise * decay + m.speed_noise_fraction * math.sqrt(
            1.0 - decay * decay
        ) * normals.gauss(0.0, 1.0)
        decay = math.exp(-dt_s / m.sway_tau_s)
        self._sway = self._sway * decay + m.sway_deg * DEG * math.sqrt(
            1.0 - decay * decay
        ) * normals.gauss(0.0, 1.0)
        felt = self._pull.push(self.t_s, pull_n)
        seen_dog = self._dog.push(self.t_s, dog)
        seen_reset = self._reset_seen.push(self.t_s, reset is not None)
        if reset is not None:
            self._turn_direction = reset.direction

        if seen_reset:
            # Stop, then turn in place the way the system asks, until the indicator
            # disappears (seen one reaction time late).
            yaw_rate = 0.0
            if self.speed_mps < TURN_WHEN_SLOWER_MPS:
                yaw_rate = self._turn_direction * m.in_place_turn_rate_deg_s * DEG
            return self._integrate(dt_s, 0.0, yaw_rate, m.stop_decel_mps2)
        # A reset not yet noticed (within the reaction time): the walker walks on as before.
        if self.arrived:
            return self._integrate(dt_s, 0.0, 0.0)

        vx, vy = transform_point(T_VP, self.x_m, self.y_m)
        wx, wy = self.waypoints[self.index]
        if hypot(wx - vx, wy - vy) < m.waypoint_radius_m:
            self.index += 1
            if self.arrived:
                return self._integrate(dt_s, 0.0, 0.0)
            wx, wy = self.waypoints[self.index]
        phi = T_VP.yaw_rad
        desired_V = atan2(wy - vy, wx - vx) + self._sway
        target_speed = m.preferred_speed_mps * (1.0 + self._speed_noise)

        if isinstance(seen_dog, DogPercept) and seen_dog.mode == "distract":
            bearing_V = atan2(seen_dog.y_m - vy, seen_dog.x_m - vx)
            in_view = abs(wrap_angle(bearing_V - (self.yaw_rad + phi))) <= m.fov_half_deg * DEG
            near = hypot(seen_dog.x_m - vx, seen_dog.y_m - vy) <= m.dog_visible_m
            if in_view and near and m.dog_attraction > 0.0:
                drawn = desired_V + m.dog_attraction * wrap_angle(bearing_V - desired_V)
                if not self._blocked(vx, vy, drawn):
                    desired_V = drawn
                    self.pulled = True

        desired_P = desired_V - phi
        if isinstance(felt, tuple):
            desired_P, target_speed = self._respond_to_pull(
                felt, desired_P, target_speed, vx, vy, phi, seen_dog
            )
        if shown and m.user_avoid_horizon_m > 0.0:
            desired_P, target_speed = self._avoid_bodies(
                shown, desired_P, target_speed, vx, vy, phi
            )

        error = wrap_angle(desired_P - self.yaw_rad)
        limit = m.max_turn_rate_walking_deg_s * DEG
        yaw_rate = max(-limit, min(limit, m.heading_gain_per_s * error))
        if self.segment_speeds is not None and self.index > 0:
            target_speed = min(target_speed * 1.3, self.segment_speeds[self.index - 1])
        slow = m.slow_turn_deg * DEG
        if abs(error) > slow:
            target_speed *= 0.15
        else:
            target_speed *= 0.5 + 0.5 * math.cos(error * (0.5 * math.pi / slow))
        capped = self._anticipate_boundary(target_speed)
        if capped < target_speed:  # braking for the boundary ahead: a deliberate stop
            return self._integrate(dt_s, capped, yaw_rate, m.stop_decel_mps2)
        return self._integrate(dt_s, target_speed, yaw_rate)

    def _blocked(self, vx: float, vy: float, heading_V: float) -> bool:
        return self.in_obstacle_V is not None and self.in_obstacle_V(
            vx + LOOKAHEAD_M * math.cos(heading_V), vy + LOOKAHEAD_M * math.sin(heading_V)
        )

    def _respond_to_pull(
        self,
        pull_n: tuple[float, float],
        desired_P: float,
        target_speed: float,
        vx: float,
        vy: float,
        phi: float,
        dog: object,
    ) -> tuple[float, float]:
        """The direction-dependent response to the leash force felt (one step late)."""
        m = self.model
        excess = hypot(pull_n[0], pull_n[1]) - m.perceptible_tension_n
        if excess <= 0.0:
            return desired_P, target_speed
        pull_dir = atan2(pull_n[1], pull_n[0])
        theta = wrap_angle(pull_dir - self.yaw_rad)  # the pull relative to the heading
        w = min(m.max_compliance, m.tug_compliance_per_n * excess)
        if abs(theta) > 0.5 * math.pi:  # from behind: slows, steers only by the fraction
            w *= m.behind_steer_fraction
            backward = -math.cos(theta)
            target_speed *= max(
                m.behind_min_speed_fraction, 1.0 - m.behind_slow_per_n * excess * backward
            )
        elif (
            abs(theta) <= m.led_cone_deg * DEG
            and isinstance(dog, DogPercept)
            and dog.speed_mps >= LEADER_MIN_SPEED_MPS
        ):  # led from ahead: match the leader's pace (Rio, Rhea & Warren 2014)
            leader = min(dog.speed_mps, 1.25 * m.preferred_speed_mps)
            target_speed += m.leader_speed_weight * (leader - target_speed)
            self.pulled = True
        if w > 0.0:
            pulled_P = desired_P + w * wrap_angle(pull_dir - desired_P)
            if not self._blocked(vx, vy, pulled_P + phi):
                desired_P = pulled_P
                self.pulled = True
        return desired_P, target_speed

    def _avoid_bodies(
        self,
        shown: Sequence[ShownBody],
        desired_P: float,
        target_speed: float,
        vx: float,
        vy: float,
        phi: float,
    ) -> tuple[float, float]:
        """Moussaïd, Helbing & Theraulaz 2011's two heuristics against the bodies in
        view (frame V). ``f(a)``: the distance walked in direction ``a`` at the
        intended speed before the first near-collision (capped at ``d_max``); the
        direction taken minimises the distance left to a point ``d_max`` along the
        intended direction ``a0``, ``d_max^2 + f^2 - 2 d_max f cos(a0 - a)``; the
        speed is ``min(v0, f / tau)``. With ``a0`` itself clear, that is ``a0``."""
        m = self.model
        v0 = target_speed
        d_max = m.user_avoid_horizon_m
        if v0 <= 0.0:
            return desired_P, target_speed
        heading_V = self.yaw_rad + phi
        fov = m.fov_half_deg * DEG
        dog_touch = 0.5 * BODIES_TOUCH_M + m.dog_body_radius_m
        seen: list[tuple[ShownBody, float]] = []
        for body in shown:
            dx = body.x_m - vx
            dy = body.y_m - vy
            d = hypot(dx, dy)
            if body.kind == AVATAR:
                limit = m.user_avoid_distance_m
                # Already closer than that: only bodies touching (their original rule),
                # so it can still walk past or away.
                near = limit if d > limit else min(limit, BODIES_TOUCH_M)
            else:
                limit = near = dog_touch
            if d > d_max + limit:
                continue
            if abs(wrap_angle(atan2(dy, dx) - heading_V)) > fov:
                continue  # outside the HMD's field of view: not seen
            seen.append((body, near))
        if not seen:
            return desired_P, target_speed
        a0 = desired_P + phi
        f0 = self._free_distance(seen, a0, v0, vx, vy, d_max)
        if f0 >= d_max:
            return desired_P, min(target_speed, d_max / m.user_avoid_tau_s)
        field = m.user_avoid_field_half_deg * DEG
        n = max(1, math.ceil(m.user_avoid_field_half_deg / AVOID_STEP_DEG))
        best_a = a0
        best_f = f0
        best_d2 = d_max * d_max + f0 * f0 - 2.0 * d_max * f0
        for k in range(-n, n + 1):
            a = heading_V + field * k / n
            f = self._free_distance(seen, a, v0, vx, vy, d_max)
            d2 = d_max * d_max + f * f - 2.0 * d_max * f * math.cos(wrap_angle(a0 - a))
            if d2 < best_d2 - 1e-12 and not self._blocked(vx, vy, a):
                best_a, best_f, best_d2 = a, f, d2
        return best_a - phi, min(target_speed, best_f / m.user_avoid_tau_s)

    @staticmethod
    def _free_distance(
        seen: Sequence[tuple[ShownBody, float]],
        heading_V: float,
        speed_mps: float,
        vx: float,
        vy: float,
        d_max: float,
    ) -> float:
        """``f(a)``: distance walked along ``heading_V`` at ``speed_mps`` before the first
        near-collision with a body in ``seen`` (each with its near-collision distance,
        m), at most ``d_max``."""
        wx = speed_mps * math.cos(heading_V)
        wy = speed_mps * math.sin(heading_V)
        f = d_max
        for body, near in seen:
            d = near_collision_distance_m(
                body.x_m - vx, body.y_m - vy, body.vx_mps - wx, body.vy_mps - wy, speed_mps, near
            )
            f = min(f, d)
        return f

    def _anticipate_boundary(self, target_speed: float) -> float:
        """Cap the approach speed so the walker could react and stop short of the wall."""
        m = self.model
        room = self.room
        if room is None or m.boundary_anticipation_m <= 0.0 or target_speed <= 0.0:
            return target_speed
        px, py, d = room.nearest_wall_point(self.x_m, self.y_m)
        if d >= m.boundary_anticipation_m or d <= 1e-9:
            return target_speed
        if not room.contains(self.x_m, self.y_m):
            return target_speed
        approach = (
            math.cos(self.yaw_rad) * (px - self.x_m) + math.sin(self.yaw_rad) * (py - self.y_m)
        ) / d
        if approach <= 0.0:
            return target_speed
        room_m = max(0.0, d - m.stop_margin_m)
        a = m.stop_decel_mps2
        lag = m.reaction_time_s
        # v * lag + v^2 / (2 a) = room_m  ->  v = a (sqrt(lag^2 + 2 room_m / a) - lag)
        v_approach = a * (math.sqrt(lag * lag + 2.0 * room_m / a) - lag)
        return min(target_speed, v_approach / approach)

    def _integrate(
        self, dt_s: float, target_speed: float, yaw_rate: float, decel_mps2: float | None = None
    ) -> Pose2:
        m = self.model
        dv = target_speed - self.speed_mps
        if dv > 0.0:
            limit = m.accel_mps2 * dt_s
        else:
            limit = (decel_mps2 if decel_mps2 is not None else m.decel_mps2) * dt_s
        self.speed_mps += max(-limit, min(limit, dv))
        self.yaw_rate_rad_s = yaw_rate
        self.yaw_rad = wrap_angle(self.yaw_rad + yaw_rate * dt_s)
        self.x_m += self.speed_mps * math.cos(self.yaw_rad) * dt_s
        self.y_m += self.speed_mps * math.sin(self.yaw_rad) * dt_s
        return Pose2(self.x_m, self.y_m, self.yaw_rad)
