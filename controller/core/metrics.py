"""Session metrics, accumulated tick by tick from step outputs.

The paper's metrics (section V-B): BiPs (every reset is one), completion and
completion time. The RDW metrics follow OpenRDW's ``StatisticsLogger``:
virtual distance and time between resets are averaged over ``reset_count + 1``
segments; injected rotation is summed separately for rotation gain (g_r) and
curvature gain (g_c), in degrees of absolute rotation; distance to boundary is
the time average of the user's distance to the nearest wall or obstacle.
Rotation injected by resets is reported on its own, not inside g_r.

Haptic guidance adds the RC error (robot to ``r*``) split by the dog's mode,
the leash tension, and how often the dog was sent to distract and how often
guidance (not a reset) triggered it. Whether guidance guides (issue 12): BiPs
per 100 m of virtual walking, the time to the first BiP, the share of
guidance episodes followed by a reset within :data:`GUIDANCE_FAIL_WINDOW_S`
of their start, and, over follow time (dog following, robot tracked), the
share with the robot behind the user (its offset from the head has a negative
component along the user's physical heading) and the share with the leash
taut (tension above zero: stretched past its slack).

How detectable the injected redirection is (a metric, not a participant
behaviour: the simulated walker perceives nothing; docs/guidance.md,
"Perception"). Outside resets the session is cut into windows of
:data:`DETECTION_WINDOW_S`; in each, the rotation injected into ``T_VP`` is
compared with what the published detection thresholds allow for the head
rotation and the walking of that window: a rotation gain (virtual / physical
turn) within [:data:`ROTATION_GAIN_MIN`, :data:`ROTATION_GAIN_MAX`] (Steinicke
et al. 2010), or a curvature up to 1 / :data:`STEINICKE_CURVATURE_RADIUS_M`
(Steinicke et al. 2010) or 1 / :data:`GRECHKIN_CURVATURE_RADIUS_M` (Grechkin et
al. 2016) per metre walked, whichever allows more (steer-to-center injects the
larger of its two gains the same way). Reported: the share of walking time in
windows above the threshold, the share of the injected rotation in them, and
of that rotation the share injected while the dog distracted.

The accumulator is plain Python state owned by whoever runs a session (the
simulator, the live loop, the report over a recording); it does no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, Final

from controller.core.frames import Pose2, wrap_angle
from controller.core.mathfns import hypot
from controller.core.redirection import INJECT_CURVATURE, INJECT_ROTATION
from controller.core.step import INJECT_RESET, Outputs

__all__ = [
    "DETECTION_WINDOW_S",
    "GRECHKIN_CURVATURE_RADIUS_M",
    "GUIDANCE_FAIL_WINDOW_S",
    "ROTATION_GAIN_MAX",
    "ROTATION_GAIN_MIN",
    "STEINICKE_CURVATURE_RADIUS_M",
    "SessionMetrics",
    "percentile",
]

RAD2DEG: Final = 180.0 / math.pi
GUIDANCE_FAIL_WINDOW_S: Final = 3.0
"""A guidance episode "failed" when a reset (BiP) starts within this many seconds
after it began (issue 12's measure of a late or ignored tug)."""

ROTATION_GAIN_MIN: Final = 0.67
ROTATION_GAIN_MAX: Final = 1.24
"""Undetected rotation gains, virtual / physical turn (Steinicke, Bruder, Jerald,
Frenz & Lappe 2010, IEEE TVCG 16(1):17-27, abstract: users "can be turned
physically about 49% more or 20% less than the perceived virtual rotation",
i.e. 1/1.49 = 0.67 and 1/0.80 = 1.25; the paper's table gives 1.24)."""
STEINICKE_CURVATURE_RADIUS_M: Final = 22.0
"""Steinicke et al. 2010, abstract: users "can be redirected on a circular arc with a
radius greater than 22m" while they believe they walk straight (2.6 deg/m)."""
GRECHKIN_CURVATURE_RADIUS_M: Final = 11.6
"""Grechkin, Thomas, Azmandian, Bolas & Suma 2016 (ACM SAP), curvature combined with
translation gain: 4.9 deg/m. Taken from secondary sources (redirected-walking code
citing the paper); the paper itself could not be read here (docs/guidance.md)."""
DETECTION_WINDOW_S: Final = 0.5
"""Length of a detection window: about one step (0.55 s, docs/participant-model.md),
so head sway within a step does not count as a turn. A choice, not a source."""
WALKING_SPEED_MPS: Final = 0.2
"""A window is walking time when the user covered at least this speed in it
(steer-to-center's own ``movement_threshold_mps`` default)."""


class SessionMetrics:
    """Accumulates the per-session figures that ``ahg sim --json`` reports."""

    def __init__(self) -> None:
        self.sim_time_s = 0.0
        self.reset_count = 0
        self.virtual_distance_m = 0.0
        self.physical_distance_m = 0.0
        self.g_r_rad = 0.0
        self.g_c_rad = 0.0
        self.reset_rotation_rad = 0.0
        self._boundary_time_sum = 0.0
        self._boundary_time = 0.0
        self.min_distance_to_boundary_m = math.inf
        self._last_P: tuple[float, float] | None = None
        self._last_V: tuple[float, float] | None = None
        self.rc_error_follow_m: list[float] = []
        self.rc_error_distract_m: list[float] = []
        self.leash_tension_n: list[float] = []
        self.distract_count = 0
        self.guidance_count = 0
        self.start_t_s: float | None = None
        """Session time of the start (``t_s`` of the first tick minus its ``dt``)."""
        self.bip_times_s: list[float] = []
        self.guidance_times_s: list[float] = []
        self.follow_time_s = 0.0
        self.follow_behind_s = 0.0
        self.follow_taut_s = 0.0
        self.user_reset_count = 0
        """Resets because another user was too close (counted in ``reset_count`` too)."""
        self._last_yaw: float = math.nan
        self._win_t_s = 0.0
        self._win_injected_rad = 0.0
        self._win_turned_rad = 0.0
        self._win_moved_m = 0.0
        self._win_distract_s = 0.0
        self.walking_window_s = 0.0
        self.redirection_rad = 0.0
        """Absolute rotation injected outside resets, summed per detection window."""
        self.detectable_walking_s = [0.0, 0.0]
        """Walking time in windows above the threshold: [Steinicke 2010, Grechkin 2016]."""
        self.detectable_rad = [0.0, 0.0]
        self.detectable_distract_rad = [0.0, 0.0]

    def add(self, out: Outputs, dt_s: float, robot_P: Pose2 | None = None) -> None:
        """Account one tick of ``dt_s`` seconds ending with ``out``; ``robot_P`` is the
        tracked robot pose the step saw (``Inputs.robot``), if any."""
        if self.start_t_s is None:
            self.start_t_s = out.t_s - dt_s
        for event in out.events:
            self.add_event(event.kind, event.data, event.t_s)
        dog = out.dog
        user_P = out.user_P
        user_V = out.user_V
        rx, ry = (math.nan, math.nan) if robot_P is None else (robot_P.x_m, robot_P.y_m)
        if user_P is None or user_V is None:
            self.add_tick(
                dt_s,
                None if dog is None else dog.mode,
                out.rc_error_m,
                out.leash.tension_n,
                math.nan,
                math.nan,
                math.nan,
                math.nan,
                out.inject_kind,
                out.injected_rad,
                out.distance_to_boundary_m,
                robot_x_m=rx,
                robot_y_m=ry,
            )
        else:
            self.add_tick(
                dt_s,
                None if dog is None else dog.mode,
                out.rc_error_m,
                out.leash.tension_n,
                user_P.x_m,
                user_P.y_m,
                user_V.x_m,
                user_V.y_m,
                out.inject_kind,
                out.injected_rad,
                out.distance_to_boundary_m,
                user_P_yaw_rad=user_P.yaw_rad,
                robot_x_m=rx,
                robot_y_m=ry,
            )

    def add_event(self, kind: str, data: Mapping[str, Any], t_s: float = math.nan) -> None:
        """Account one event (``Event.kind``, ``Event.data`` and ``Event.t_s``, or a
        recorded event); ``t_s`` (session time) feeds the timing figures."""
        if kind == "bip":
            self.reset_count += 1
            self.bip_times_s.append(t_s)
            if data.get("cause") == "user":
                self.user_reset_count += 1
        elif kind == "dog_mode" and data.get("mode") == "distract":
            self.distract_count += 1
        elif kind == "guidance":
            self.guidance_count += 1
            self.guidance_times_s.append(t_s)

    def add_tick(
        self,
        dt_s: float,
        dog_mode: str | None,
        rc_error_m: float,
        tension_n: float,
        user_P_x_m: float,
        user_P_y_m: float,
        user_V_x_m: float,
        user_V_y_m: float,
        inject_kind: int,
        injected_rad: float,
        distance_to_boundary_m: float,
        *,
        user_P_yaw_rad: float = math.nan,
        robot_x_m: float = math.nan,
        robot_y_m: float = math.nan,
    ) -> None:
        """Account one tick from its scalar values (events go to :meth:`add_event`).

        This is the shape a recording stores per tick, so the live and simulated
        sessions (through :meth:`add`) and ``ahg report`` (from a recording) share
        one implementation. A NaN user position means the user was not tracked;
        a NaN robot position (or heading) leaves the tick out of the "robot
        behind" share.
        """
        self.sim_time_s += dt_s
        if dog_mode is not None and not math.isnan(rc_error_m):  # the robot was tracked
            if dog_mode == "distract":
                self.rc_error_distract_m.append(rc_error_m)
            else:
                self.rc_error_follow_m.append(rc_error_m)
                self.follow_time_s += dt_s
                if tension_n > 0.0:
                    self.follow_taut_s += dt_s
                forward = math.cos(user_P_yaw_rad) * (robot_x_m - user_P_x_m) + math.sin(
                    user_P_yaw_rad
                ) * (robot_y_m - user_P_y_m)
                if forward < 0.0:  # NaN (untracked) compares False
                    self.follow_behind_s += dt_s
            self.leash_tension_n.append(tension_n)
        if math.isnan(user_P_x_m) or math.isnan(user_V_x_m):
            self._last_P = None
            self._last_V = None
            self._last_yaw = math.nan
            self._close_window()
            return
        moved_m = math.nan
        if self._last_P is not None and self._last_V is not None:
            moved_m = hypot(user_P_x_m - self._last_P[0], user_P_y_m - self._last_P[1])
            self.physical_distance_m += moved_m
            self.virtual_distance_m += hypot(
                user_V_x_m - self._last_V[0], user_V_y_m - self._last_V[1]
            )
        self._last_P = (user_P_x_m, user_P_y_m)
        self._last_V = (user_V_x_m, user_V_y_m)
        turned_rad = user_P_yaw_rad - self._last_yaw
        self._last_yaw = user_P_yaw_rad
        if inject_kind == INJECT_RESET or math.isnan(moved_m) or math.isnan(turned_rad):
            self._close_window()
        else:
            self._win_t_s += dt_s
            self._win_injected_rad += injected_rad
            self._win_turned_rad += wrap_angle(turned_rad)
            self._win_moved_m += moved_m
            if dog_mode == "distract":
                self._win_distract_s += dt_s
            if self._win_t_s >= DETECTION_WINDOW_S - 1e-9:
                self._close_window()
        if inject_kind == INJECT_ROTATION:
            self.g_r_rad += abs(injected_rad)
        elif inject_kind == INJECT_CURVATURE:
            self.g_c_rad += abs(injected_rad)
        elif inject_kind == INJECT_RESET:
            self.reset_rotation_rad += abs(injected_rad)
        d = distance_to_boundary_m
        self._boundary_time_sum += d * dt_s
        self._boundary_time += dt_s
        self.min_distance_to_boundary_m = min(self.min_distance_to_boundary_m, d)

    def _close_window(self) -> None:
        """Classify the detection window collected so far against each threshold."""
        t_s = self._win_t_s
        if t_s <= 0.0:
            return
        injected = abs(self._win_injected_rad)
        turned = self._win_turned_rad
        walking = self._win_moved_m >= WALKING_SPEED_MPS * t_s
        distracting = self._win_distract_s > 0.5 * t_s
        # Rotation gain (virtual turn) / (physical turn) = 1 + injected / turned: more
        # than 1 when the injection turns the same way as the head.
        same_way = self._win_injected_rad * turned > 0.0
        gain_room = ROTATION_GAIN_MAX - 1.0 if same_way else 1.0 - ROTATION_GAIN_MIN
        rotation_allow = abs(turned) * gain_room
        if walking:
            self.walking_window_s += t_s
        self.redirection_rad += injected
        for i, radius_m in enumerate((STEINICKE_CURVATURE_RADIUS_M, GRECHKIN_CURVATURE_RADIUS_M)):
            allow = max(rotation_allow, self._win_moved_m / radius_m)
            if injected > allow + 1e-9:
                self.detectable_rad[i] += injected
                if walking:
                    self.detectable_walking_s[i] += t_s
                if distracting:
                    self.detectable_distract_rad[i] += injected
        self._win_t_s = 0.0
        self._win_injected_rad = 0.0
        self._win_turned_rad = 0.0
        self._win_moved_m = 0.0
        self._win_distract_s = 0.0

    def detection_summary(self) -> dict[str, float | None]:
        """How detectable the injected redirection was (module docstring): for each
        threshold (``steinicke``: Steinicke et al. 2010's rotation gains and 22 m;
        ``grechkin``: the same gains and Grechkin et al. 2016's 11.6 m) the share of
        walking time and of injected rotation (outside resets) in windows above it,
        and the share of that rotation injected while the dog distracted. ``None``
        where there was no walking, no rotation or none above the threshold."""
        self._close_window()
        out: dict[str, float | None] = {}
        for i, name in enumerate(("steinicke", "grechkin")):
            out[f"detectable_walking_share_{name}"] = (
                self.detectable_walking_s[i] / self.walking_window_s
                if self.walking_window_s > 0.0
                else None
            )
            out[f"detectable_rotation_share_{name}"] = (
                self.detectable_rad[i] / self.redirection_rad
                if self.redirection_rad > 0.0
                else None
            )
            out[f"detectable_rotation_distract_share_{name}"] = (
                self.detectable_distract_rad[i] / self.detectable_rad[i]
                if self.detectable_rad[i] > 0.0
                else None
            )
        out["redirection_outside_resets_deg"] = self.redirection_rad * RAD2DEG
        return out

    def summary(self) -> dict[str, Any]:
        """The RDW figures, JSON-ready (keys as ``ahg sim --json`` prints them)."""
        segments = self.reset_count + 1
        return {
            "bips": self.reset_count,
            "reset_count": self.reset_count,
            "sim_time_s": self.sim_time_s,
            "virtual_distance_m": self.virtual_distance_m,
            "physical_distance_m": self.physical_distance_m,
            "virtual_distance_between_resets_average": self.virtual_distance_m / segments,
            "time_elapsed_between_resets_average": self.sim_time_s / segments,
            "sum_injected_rotation_g_r_deg": self.g_r_rad * RAD2DEG,
            "sum_injected_rotation_g_c_deg": self.g_c_rad * RAD2DEG,
            "sum_injected_rotation_reset_deg": self.reset_rotation_rad * RAD2DEG,
            "distance_to_boundary_average": (
                self._boundary_time_sum / self._boundary_time if self._boundary_time else None
            ),
            "min_distance_to_boundary_m": (
                self.min_distance_to_boundary_m if self._boundary_time else None
            ),
            "bips_per_100m": (
                100.0 * self.reset_count / self.virtual_distance_m
                if self.virtual_distance_m > 0.0
                else None
            ),
            "time_to_first_bip_s": self.time_to_first_bip_s(),
            **self.detection_summary(),
        }

    def time_to_first_bip_s(self) -> float | None:
        """Seconds from the session's start to its first BiP (``None``: no BiP)."""
        if not self.bip_times_s or self.start_t_s is None:
            return None
        first = self.bip_times_s[0]
        return None if math.isnan(first) else first - self.start_t_s

    def guidance_reset_share(self) -> float | None:
        """Share of guidance episodes with a BiP within :data:`GUIDANCE_FAIL_WINDOW_S`
        of their start (``None``: no guidance episode)."""
        if not self.guidance_times_s:
            return None
        failed = sum(
            1
            for g in self.guidance_times_s
            if any(0.0 <= b - g <= GUIDANCE_FAIL_WINDOW_S for b in self.bip_times_s)
        )
        return failed / len(self.guidance_times_s)

    def guidance_figures(self) -> dict[str, float | None]:
        """The guidance figures the console's session panel shows (issue 12): BiPs per
        100 m of virtual walking, time to the first BiP, the share of guidance episodes
        followed by a BiP within 3 s, and the shares of follow time with the robot
        behind the user and with the leash taut. ``None`` where nothing was measured.
        Cheap (no percentiles), so a live controller can call it often."""
        return {
            "bips_per_100m": (
                100.0 * self.reset_count / self.virtual_distance_m
                if self.virtual_distance_m > 0.0
                else None
            ),
            "time_to_first_bip_s": self.time_to_first_bip_s(),
            "guidance_reset_within_3s_share": self.guidance_reset_share(),
            "follow_robot_behind_share": (
                self.follow_behind_s / self.follow_time_s if self.follow_time_s else None
            ),
            "follow_leash_taut_share": (
                self.follow_taut_s / self.follow_time_s if self.follow_time_s else None
            ),
        }

    def haptics_summary(self) -> dict[str, Any]:
        """RC error and leash figures (``None`` where nothing was measured)."""
        both = self.rc_error_follow_m + self.rc_error_distract_m
        return {
            "rc_error_m_p50": percentile(both, 0.50),
            "rc_error_m_p95": percentile(both, 0.95),
            "rc_error_follow_m_p95": percentile(self.rc_error_follow_m, 0.95),
            "rc_error_distract_m_p95": percentile(self.rc_error_distract_m, 0.95),
            "leash_tension_n_p95": percentile(self.leash_tension_n, 0.95),
            "distract_count": self.distract_count,
            "guidance_count": self.guidance_count,
            "guidance_reset_within_3s_share": self.guidance_reset_share(),
            "follow_robot_behind_share": (
                self.follow_behind_s / self.follow_time_s if self.follow_time_s else None
            ),
            "follow_leash_taut_share": (
                self.follow_taut_s / self.follow_time_s if self.follow_time_s else None
            ),
        }


def percentile(values: list[float], q: float) -> float | None:
    """Nearest-rank percentile (``q`` in [0, 1]); ``None`` for no values."""
    if not values:
        return None
    ordered = sorted(values)
    rank = max(1, math.ceil(q * len(ordered)))
    return ordered[rank - 1]
