"""Wheel commands: the one place that maps m/s to what the wire carries and back.

Wire unit
---------
A wheel command is a signed integer ``cmd`` in ``[-COMMAND_MAX, COMMAND_MAX]``
(one byte, int8 on the wire): the fraction ``cmd / COMMAND_MAX`` of full PWM,
positive forward. The firmware turns it into an 8-bit PWM duty and a
direction pin with :func:`command_to_duty` (reproduced bit-for-bit in
``assets/firmware/ahg_robot/ahg_robot.ino``); the emulator and the simulated
robot use the same function, so all three back-ends agree on what a byte
means.

Why PWM fraction and not m/s on the wire: the robot has no wheel encoders, so
the firmware cannot close a speed loop; the host, which sees the tracked pose,
owns the speed model (max speed, deadband) and can recalibrate it without
reflashing.

Host mapping
------------
:func:`mps_to_command` linearises the motor for the host: DC gear motors do
not turn below a PWM *deadband*, and above it the steady-state speed is
roughly linear in duty. With ``db`` the deadband fraction and ``v_max`` the
speed at full PWM::

    v(f) = v_max * (|f| - db) / (1 - db)   for |f| > db, else 0
    f(v) = sign(v) * (db + (1 - db) * |v| / v_max)

:func:`duty_to_speed_mps` is ``v(f)``; the simulated robot uses it as the
steady-state wheel speed.

ELEGOO Smart Robot Car V4 figures (:data:`ELEGOO_V4`)
-----------------------------------------------------
- Wheels: the kit's 65 mm diameter rubber wheels (ELEGOO parts list, standard
  "TT" wheel), circumference 0.204 m.
- Motors: four TT gear motors, 1:48, driven in pairs (left pair on TB6612
  channel B, right pair on channel A) from a 2S Li-ion pack (7.4 V nominal)
  through the TB6612 (~0.5 V drop). TT motors are rated about 200 rpm
  no-load at 6 V; loaded on a ~0.6 kg car, ~175 rpm is a fair estimate, i.e.
  ``v_max ~ 0.6 m/s`` at full PWM. This is an estimate; measure your car
  (drive at full PWM for 2 s, divide distance by time) and set it.
- Deadband: users of the V4 report the car stops moving below a PWM of about
  30/255 (``MIN_SPEED 30`` in community V4 drivers), so ``db = 0.12``.
- Track: the wheel centres are about 0.145 m apart across the chassis
  (estimate from the chassis plate and tyre width). A four-wheel skid-steer car
  turns slower than a two-wheel one with the same track because its wheels
  scrub sideways; the *effective* separation for the unicycle model is
  typically 1.2-1.6 times the geometric one. We use 0.19 m (about 1.3x).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

from controller.core.mathfns import isfinite

__all__ = [
    "COMMAND_MAX",
    "DUTY_MAX",
    "ELEGOO_V4",
    "WheelMapping",
    "command_to_duty",
    "command_to_fraction",
    "duty_to_speed_mps",
    "mps_to_command",
    "speed_of_command_mps",
]

COMMAND_MAX: Final = 127
"""Largest wire command magnitude (int8, symmetric: -128 is never sent)."""

DUTY_MAX: Final = 255
"""Full-scale PWM duty of the AVR's 8-bit timers (``analogWrite``)."""


@dataclass(frozen=True, slots=True)
class WheelMapping:
    """How commands relate to wheel speed for one car.

    ``max_wheel_speed_mps``: ground speed of a wheel at full PWM (m/s).
    ``deadband_fraction``: PWM fraction below which the wheel does not turn.
    ``wheel_separation_m``: effective separation of the left and right wheels
    for the unicycle model (m), see the module docstring.
    ``min_speed_mps``: requested speeds below this are sent as 0 (stop), so
    rounding noise from the controller does not creep the car at its deadband.
    """

    max_wheel_speed_mps: float = 0.6
    deadband_fraction: float = 0.12
    wheel_separation_m: float = 0.19
    min_speed_mps: float = 0.005

    def __post_init__(self) -> None:
        if not (isfinite(self.max_wheel_speed_mps) and self.max_wheel_speed_mps > 0.0):
            raise ValueError(f"max_wheel_speed_mps must be > 0, got {self.max_wheel_speed_mps!r}")
        if not 0.0 <= self.deadband_fraction < 1.0:
            raise ValueError(f"deadband_fraction must be in [0, 1), got {self.deadband_fraction!r}")
        if not (isfinite(self.wheel_separation_m) and self.wheel_separation_m > 0.0):
            raise ValueError(f"wheel_separation_m must be > 0, got {self.wheel_separation_m!r}")


ELEGOO_V4: Final = WheelMapping()
"""The ELEGOO Smart Robot Car V4 (estimates; see the module docstring)."""


def mps_to_command(speed_mps: float, mapping: WheelMapping = ELEGOO_V4) -> int:
    """Wire command for a wheel speed (m/s, positive forward).

    Non-finite speeds give 0 (stop); speeds beyond ``max_wheel_speed_mps``
    saturate at ``±COMMAND_MAX``.
    """
    if not isfinite(speed_mps):
        return 0
    magnitude = abs(speed_mps)
    if magnitude < mapping.min_speed_mps:
        return 0
    db = mapping.deadband_fraction
    fraction = db + (1.0 - db) * magnitude / mapping.max_wheel_speed_mps
    cmd = min(COMMAND_MAX, round(fraction * COMMAND_MAX))
    return cmd if speed_mps > 0.0 else -cmd


def command_to_fraction(cmd: int) -> float:
    """Signed PWM fraction of a wire command, clamped to [-1, 1]."""
    if cmd > COMMAND_MAX:
        return 1.0
    if cmd < -COMMAND_MAX:
        return -1.0
    return cmd / COMMAND_MAX


def command_to_duty(cmd: int) -> tuple[int, bool]:
    """The firmware's mapping: ``(duty 0..255, forward)`` for a wire command.

    Integer arithmetic exactly as on the AVR:
    ``duty = (|cmd| * 255 + 63) / 127`` (round half up), ``cmd`` clamped to
    ``±127`` first (so a stray -128 is full reverse, never an overflow).
    """
    magnitude = min(abs(int(cmd)), COMMAND_MAX)
    return (magnitude * DUTY_MAX + COMMAND_MAX // 2) // COMMAND_MAX, cmd >= 0


def duty_to_speed_mps(duty: int, forward: bool, mapping: WheelMapping = ELEGOO_V4) -> float:
    """Steady-state wheel speed (m/s, signed) for a PWM duty and direction."""
    fraction = duty / DUTY_MAX
    db = mapping.deadband_fraction
    if fraction <= db:
        return 0.0
    speed = mapping.max_wheel_speed_mps * (fraction - db) / (1.0 - db)
    return speed if forward else -speed


def speed_of_command_mps(cmd: int, mapping: WheelMapping = ELEGOO_V4) -> float:
    """Steady-state wheel speed (m/s) the firmware produces for a wire command."""
    duty, forward = command_to_duty(cmd)
    return duty_to_speed_mps(duty, forward, mapping)
