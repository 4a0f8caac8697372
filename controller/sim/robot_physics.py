"""The simulated robot car: differential drive with the flaws of a cheap kit.

Model (per wheel, then a unicycle):

1. The wire command (``controller.core.wheels``: signed fraction of full PWM,
   int in ``[-127, 127]``) maps through the firmware's duty mapping and the
   motor's deadband to a steady-state wheel speed
   (:func:`controller.core.wheels.speed_of_command_mps`), times a per-wheel
   gain: ``right_gain = 1.03`` makes the right side 3 % faster, the slow
   curve of an uncompensated car that the paper's drift compensation fixes.
2. The wheel speed approaches that target at most ``wheel_accel_mps2``
   (TT gear motors reach full speed in roughly 0.15 s unloaded).
3. Slip: each wheel's ground speed is its wheel speed times
   ``1 + N(0, s)`` with ``s = slip_noise_frac * sqrt(SLIP_REF_DT_S / dt_s)``,
   so the pose error it accumulates per second of driving does not depend on
   the step size.
4. Unicycle integration at the midpoint heading:
   ``v = (l + r) / 2``, ``omega = (r - l) / wheel_separation_m``.

:meth:`RobotModel.tracked_pose` adds tracker noise (Gaussian, per axis and on
yaw) to what a motion-capture system would report.

Everything is scalar :mod:`math` on floats and a :class:`typing.NamedTuple`
state: the simulator aims at 500x real time at 90 Hz (``ahg bench core``
measured about 150x with the whole haptics pipeline, README "Benchmarks"), so a
step has a budget of a few microseconds (no timed asserts in tests).
Deterministic for a given :class:`random.Random`.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field
from typing import Final

from controller.core.frames import Pose2, wrap_angle
from controller.core.mathfns import isfinite
from controller.core.values import Value
from controller.core.wheels import COMMAND_MAX, ELEGOO_V4, WheelMapping, speed_of_command_mps
from controller.sim.normals import normals_of

__all__ = ["SLIP_REF_DT_S", "RobotModel", "RobotState"]

SLIP_REF_DT_S: Final = 1.0 / 90.0
"""Step size at which ``slip_noise_frac`` is the per-step noise (the 90 Hz tick)."""


class RobotState(Value):
    """True state of the simulated car in the physical frame ``P``.

    Pose in metres / radians (yaw CCW from +x); wheel speeds are the current
    wheel surface speeds in m/s, positive forward.
    """

    _fields = ("x_m", "y_m", "yaw_rad", "left_mps", "right_mps")
    __slots__ = _fields
    x_m: Final[float]
    y_m: Final[float]
    yaw_rad: Final[float]
    left_mps: Final[float]
    right_mps: Final[float]

    def __init__(
        self,
        x_m: float = 0.0,
        y_m: float = 0.0,
        yaw_rad: float = 0.0,
        left_mps: float = 0.0,
        right_mps: float = 0.0,
    ) -> None:
        self.x_m = x_m
        self.y_m = y_m
        self.yaw_rad = yaw_rad
        self.left_mps = left_mps
        self.right_mps = right_mps

    def pose(self) -> Pose2:
        return Pose2(self.x_m, self.y_m, self.yaw_rad)


@dataclass(frozen=True, slots=True)
class RobotModel:
    """Parameters of the simulated car (defaults: ELEGOO Smart Robot Car V4).

    ``mapping``: max wheel speed, deadband and effective wheel separation, the
    same figures the host uses to build commands (``core/wheels.py`` says where
    they come from). ``left_gain``/``right_gain``: per-wheel speed bias.
    ``wheel_accel_mps2``: wheel acceleration limit. ``slip_noise_frac``:
    per-step relative slip noise at 90 Hz. ``tracker_pos_noise_m`` and
    ``tracker_yaw_noise_rad``: standard deviations of the reported pose.
    """

    mapping: WheelMapping = ELEGOO_V4
    left_gain: float = 1.0
    right_gain: float = 1.03
    wheel_accel_mps2: float = 4.0
    slip_noise_frac: float = 0.03
    tracker_pos_noise_m: float = 0.002
    tracker_yaw_noise_rad: float = math.radians(0.5)
    _left_speeds: tuple[float, ...] = field(init=False, repr=False, compare=False)
    _right_speeds: tuple[float, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not (isfinite(self.wheel_accel_mps2) and self.wheel_accel_mps2 > 0.0):
            raise ValueError(f"wheel_accel_mps2 must be > 0, got {self.wheel_accel_mps2!r}")
        for name in ("slip_noise_frac", "tracker_pos_noise_m", "tracker_yaw_noise_rad"):
            value = getattr(self, name)
            if not (isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be >= 0, got {value!r}")
        # Steady-state speed per command, indexed by cmd + COMMAND_MAX.
        base = [speed_of_command_mps(c, self.mapping) for c in range(-COMMAND_MAX, COMMAND_MAX + 1)]
        object.__setattr__(self, "_left_speeds", tuple(s * self.left_gain for s in base))
        object.__setattr__(self, "_right_speeds", tuple(s * self.right_gain for s in base))

    def target_speeds_mps(self, left_cmd: int, right_cmd: int) -> tuple[float, float]:
        """Steady-state (left, right) wheel speeds for wire commands (clamped)."""
        lc = COMMAND_MAX if left_cmd > COMMAND_MAX else max(left_cmd, -COMMAND_MAX)
        rc = COMMAND_MAX if right_cmd > COMMAND_MAX else max(right_cmd, -COMMAND_MAX)
        return self._left_speeds[lc + COMMAND_MAX], self._right_speeds[rc + COMMAND_MAX]

    def step(
        self,
        state: RobotState,
        left_cmd: int,
        right_cmd: int,
        dt_s: float,
        rng: random.Random,
    ) -> RobotState:
        """Advance ``dt_s`` seconds under constant wire commands (int, ±127)."""
        lc = COMMAND_MAX if left_cmd > COMMAND_MAX else max(left_cmd, -COMMAND_MAX)
        rc = COMMAND_MAX if right_cmd > COMMAND_MAX else max(right_cmd, -COMMAND_MAX)
        target_l = self._left_speeds[lc + COMMAND_MAX]
        target_r = self._right_speeds[rc + COMMAND_MAX]
        dv = self.wheel_accel_mps2 * dt_s
        vl = state.left_mps
        if target_l > vl + dv:
            vl += dv
        elif target_l < vl - dv:
            vl -= dv
        else:
            vl = target_l
        vr = state.right_mps
        if target_r > vr + dv:
            vr += dv
        elif target_r < vr - dv:
            vr -= dv
        else:
            vr = target_r
        gl = vl
        gr = vr
        slip = self.slip_noise_frac
        if slip > 0.0 and (vl != 0.0 or vr != 0.0):
            s = slip * math.sqrt(SLIP_REF_DT_S / dt_s)
            normals = normals_of(rng)
            gl = vl * (1.0 + normals.gauss(0.0, s))
            gr = vr * (1.0 + normals.gauss(0.0, s))
        v = 0.5 * (gl + gr)
        dyaw = (gr - gl) / self.mapping.wheel_separation_m * dt_s
        yaw_mid = state.yaw_rad + 0.5 * dyaw
        yaw = state.yaw_rad + dyaw
        if yaw >= math.pi or yaw < -math.pi:
            yaw = wrap_angle(yaw)
        return RobotState(
            state.x_m + v * math.cos(yaw_mid) * dt_s,
            state.y_m + v * math.sin(yaw_mid) * dt_s,
            yaw,
            vl,
            vr,
        )

    def tracked_pose(self, state: RobotState, rng: random.Random) -> Pose2:
        """The pose a tracker reports: the true pose plus Gaussian noise (frame P)."""
        normals = normals_of(rng)
        sp = self.tracker_pos_noise_m
        sy = self.tracker_yaw_noise_rad
        return Pose2(
            state.x_m + (normals.gauss(0.0, sp) if sp else 0.0),
            state.y_m + (normals.gauss(0.0, sp) if sp else 0.0),
            wrap_angle(state.yaw_rad + (normals.gauss(0.0, sy) if sy else 0.0)),
        )
