"""The elastic leash between the user's hand (leash handle) and the robot.

A slack spring (paper section IV-D-1): no tension until the handle-robot
distance exceeds the rest length ``leash_slack_m``, then
``T = k (d - slack)``, limited to ``leash_max_tension_n`` (beyond that the
robot's wheels slip and it is dragged: the simulator enforces the maximum
stretch). The force on the hand points from the handle toward the robot.
Planar: the height difference between hand and robot is ignored, as the
tracked positions are projected on the floor.
"""

from __future__ import annotations

from typing import Final

from controller.core.mathfns import hypot
from controller.core.values import Value

__all__ = ["LeashForce", "leash_force", "max_stretch_m"]


class LeashForce(Value):
    """Tension (N, >= 0), force on the hand (N, frame P) and the handle-robot distance (m)."""

    _fields = ("tension_n", "fx_n", "fy_n", "distance_m")
    __slots__ = _fields
    tension_n: Final[float]
    fx_n: Final[float]
    fy_n: Final[float]
    distance_m: Final[float]

    def __init__(self, tension_n: float, fx_n: float, fy_n: float, distance_m: float) -> None:
        self.tension_n = tension_n
        self.fx_n = fx_n
        self.fy_n = fy_n
        self.distance_m = distance_m


SLACK: Final = LeashForce(0.0, 0.0, 0.0, 0.0)


def leash_force(
    hand_x_m: float,
    hand_y_m: float,
    robot_x_m: float,
    robot_y_m: float,
    slack_m: float,
    stiffness_n_per_m: float,
    max_tension_n: float,
) -> LeashForce:
    """Force the leash exerts on the hand."""
    dx = robot_x_m - hand_x_m
    dy = robot_y_m - hand_y_m
    d = hypot(dx, dy)
    if d <= slack_m or d == 0.0:
        return LeashForce(0.0, 0.0, 0.0, d)
    tension = min(stiffness_n_per_m * (d - slack_m), max_tension_n)
    return LeashForce(tension, tension * dx / d, tension * dy / d, d)


def max_stretch_m(slack_m: float, stiffness_n_per_m: float, max_tension_n: float) -> float:
    """Handle-robot distance at which the tension reaches its maximum."""
    return slack_m + max_tension_n / stiffness_n_per_m
