"""Planar frames and rigid transforms.

Frames (docs/architecture.md, "Frames and units"): ``P`` is the physical
tracked space, ``V`` the virtual
city; both metres, z up, yaw counter-clockwise from +x in radians. The
redirection is one rigid transform ``T_VP`` (physical -> virtual): a point
``p_P`` is at ``T_VP.apply(p_P)`` in the city and a heading ``yaw_P`` is
``yaw_P + T_VP.yaw_rad``.

Everything here is scalar ``math`` on floats on purpose: at 90 Hz the step
handles a handful of points, where numpy's per-call overhead dominates.
Quaternions are ``wxyz`` (viser's convention).
"""

from __future__ import annotations

import math
from typing import Final

from controller.core.mathfns import atan2, hypot
from controller.core.values import Value

__all__ = [
    "Pose2",
    "Transform2",
    "rotate_about",
    "transform_point",
    "transform_point_inverse",
    "transform_pose",
    "within_disc",
    "wrap_angle",
    "wxyz_from_yaw",
    "yaw_from_wxyz",
]

TAU: Final = 2.0 * math.pi


def wrap_angle(angle_rad: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (angle_rad + math.pi) % TAU - math.pi


def within_disc(
    x_m: float, y_m: float, centre_x_m: float, centre_y_m: float, radius_m: float
) -> tuple[float, float]:
    """The point ``(x_m, y_m)`` moved straight toward the disc's centre until it is at
    most ``radius_m`` from it (unchanged when already inside; m, any one frame).

    The one clamp behind :func:`controller.core.companion.held_to` (the dog held
    within the leash of the robot) and :mod:`controller.core.drive`'s tether (a
    predicted robot dragged by the leash at its maximum)."""
    dx = x_m - centre_x_m
    dy = y_m - centre_y_m
    d = hypot(dx, dy)
    if d <= radius_m:
        return x_m, y_m
    return centre_x_m + dx * radius_m / d, centre_y_m + dy * radius_m / d


class Pose2(Value):
    """A planar pose: position (m) and yaw (rad, CCW from +x) in some frame.

    A native value class (:class:`~controller.core.values.Value`), not a tuple: read
    it by field (``pose.x_m``), not by unpacking or index."""

    _fields = ("x_m", "y_m", "yaw_rad")
    __slots__ = _fields
    x_m: Final[float]
    y_m: Final[float]
    yaw_rad: Final[float]

    def __init__(self, x_m: float, y_m: float, yaw_rad: float) -> None:
        self.x_m = x_m
        self.y_m = y_m
        self.yaw_rad = yaw_rad

    @property
    def xy(self) -> tuple[float, float]:
        return (self.x_m, self.y_m)

    def heading(self) -> tuple[float, float]:
        """Unit vector of the yaw."""
        return (math.cos(self.yaw_rad), math.sin(self.yaw_rad))


class Transform2(Value):
    """Rigid planar transform ``T_AB`` mapping frame ``B`` coordinates to ``A``.

    ``p_A = R(yaw_rad) p_B + (x_m, y_m)``. A native value class, like :class:`Pose2`.
    """

    _fields = ("yaw_rad", "x_m", "y_m")
    __slots__ = _fields
    yaw_rad: Final[float]
    x_m: Final[float]
    y_m: Final[float]

    def __init__(self, yaw_rad: float = 0.0, x_m: float = 0.0, y_m: float = 0.0) -> None:
        self.yaw_rad = yaw_rad
        self.x_m = x_m
        self.y_m = y_m

    @staticmethod
    def identity() -> Transform2:
        return Transform2(0.0, 0.0, 0.0)

    def apply(self, x_m: float, y_m: float) -> tuple[float, float]:
        """Map a point from ``B`` to ``A`` (:func:`transform_point`)."""
        return transform_point(self, x_m, y_m)

    def apply_inverse(self, x_m: float, y_m: float) -> tuple[float, float]:
        """Map a point from ``A`` to ``B`` (:func:`transform_point_inverse`)."""
        return transform_point_inverse(self, x_m, y_m)

    def apply_pose(self, pose: Pose2) -> Pose2:
        """Map a pose from ``B`` to ``A`` (:func:`transform_pose`)."""
        return transform_pose(self, pose)

    def inverse(self) -> Transform2:
        c = math.cos(self.yaw_rad)
        s = math.sin(self.yaw_rad)
        return Transform2(
            -self.yaw_rad, -(c * self.x_m + s * self.y_m), s * self.x_m - c * self.y_m
        )

    def compose(self, other: Transform2) -> Transform2:
        """``self * other``: apply ``other`` first, then ``self``."""
        x, y = self.apply(other.x_m, other.y_m)
        return Transform2(wrap_angle(self.yaw_rad + other.yaw_rad), x, y)

    def rotated_about(self, delta_rad: float, pivot_x_m: float, pivot_y_m: float) -> Transform2:
        """Compose a rotation by ``delta_rad`` about a pivot given in frame ``A``.

        This is how redirection is injected: the virtual world turns about the
        user's virtual position, so that position stays put and only the
        virtual heading changes by ``delta_rad``.
        """
        return rotate_about(self, delta_rad, pivot_x_m, pivot_y_m)

    def matrix4(self) -> list[list[float]]:
        """Row-major homogeneous 4x4 matrix (z up, rotation about z)."""
        c = math.cos(self.yaw_rad)
        s = math.sin(self.yaw_rad)
        return [
            [c, -s, 0.0, self.x_m],
            [s, c, 0.0, self.y_m],
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
        ]


def transform_point(T: Transform2, x_m: float, y_m: float) -> tuple[float, float]:
    """``T.apply(x_m, y_m)``: a point from ``B`` to ``A``.

    :class:`Transform2`'s methods call these functions (the per-tick code calls them
    directly: it did while ``Transform2`` was a ``NamedTuple``, whose methods compiled
    code looks up by name; docs/architecture.md, "Compiled core")."""
    c = math.cos(T.yaw_rad)
    s = math.sin(T.yaw_rad)
    return (c * x_m - s * y_m + T.x_m, s * x_m + c * y_m + T.y_m)


def transform_point_inverse(T: Transform2, x_m: float, y_m: float) -> tuple[float, float]:
    """``T.apply_inverse(x_m, y_m)``: a point from ``A`` to ``B``."""
    c = math.cos(T.yaw_rad)
    s = math.sin(T.yaw_rad)
    dx = x_m - T.x_m
    dy = y_m - T.y_m
    return (c * dx + s * dy, -s * dx + c * dy)


def transform_pose(T: Transform2, pose: Pose2) -> Pose2:
    """``T.apply_pose(pose)``: a pose from ``B`` to ``A``."""
    x, y = transform_point(T, pose.x_m, pose.y_m)
    return Pose2(x, y, wrap_angle(pose.yaw_rad + T.yaw_rad))


def rotate_about(T: Transform2, delta_rad: float, pivot_x_m: float, pivot_y_m: float) -> Transform2:
    """``T.rotated_about(delta_rad, pivot_x_m, pivot_y_m)``."""
    c = math.cos(delta_rad)
    s = math.sin(delta_rad)
    dx = T.x_m - pivot_x_m
    dy = T.y_m - pivot_y_m
    return Transform2(
        wrap_angle(T.yaw_rad + delta_rad),
        c * dx - s * dy + pivot_x_m,
        s * dx + c * dy + pivot_y_m,
    )


def wxyz_from_yaw(yaw_rad: float) -> tuple[float, float, float, float]:
    """Quaternion (w, x, y, z) of a rotation by ``yaw_rad`` about +z."""
    half = 0.5 * yaw_rad
    return (math.cos(half), 0.0, 0.0, math.sin(half))


def yaw_from_wxyz(w: float, x: float, y: float, z: float) -> float:
    """Yaw (rotation about +z, rad) of a quaternion, ignoring pitch and roll.

    This is the heading of the rotated +x axis projected on the floor, which
    is what a tracked HMD's walking direction means.
    """
    return atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
