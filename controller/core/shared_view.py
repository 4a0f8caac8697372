"""What the shared VE shows one user of the others: co-located avatars and dogs.

Several users share one physical room (frame P), each with their own
redirection ``T_VP`` (docs/participant-model.md, "Other users"). The shared
VE draws every *other* user as an avatar and every other user's robot as that
user's dog, each **where the body physically is**: the tracked pose in P
mapped through the *viewer's own* ``T_VP``. So what viewer A sees of user B
is at ``T_VP_A . p_B``, not at B's position in B's own city (B's ``T_VP``
differs from A's, and the two virtual positions drift apart with
redirection). A moving body nobody can see is a hazard in a shared room; an
avatar or a dog drawn where it really is lets the viewer avoid it
(Podkosova & Kaufmann 2018: two users in one tracking space, each seeing the
other's avatar at their real place).

The viewer's own dog is not here: the renderer draws it at its virtual pose
(``Outputs.dog``), and its robot follows that.

Pure: the simulator's walker (controller/sim/participant.py), the live
loop's MQTT topics and the XR page all build what a user is shown with
:func:`shown_to`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Final

from controller.core.frames import Pose2, Transform2, transform_point, wrap_angle
from controller.core.mathfns import isfinite
from controller.core.values import Value

__all__ = [
    "AVATAR",
    "DOG",
    "ShownBody",
    "TrackedUser",
    "shown_body",
    "shown_to",
]

AVATAR: Final = "avatar"
"""A :class:`ShownBody` that is another user (drawn at their tracked head)."""
DOG: Final = "dog"
"""A :class:`ShownBody` that is another user's robot, drawn as that user's dog."""


class ShownBody(Value):
    """One body drawn in a viewer's VE: whose (``user_id``), what (``kind``:
    :data:`AVATAR` or :data:`DOG`), its pose (m, rad) and velocity (m/s), all in the
    *viewer's* frame V."""

    _fields = (
        "user_id",
        "kind",
        "x_m",
        "y_m",
        "yaw_rad",
        "vx_mps",
        "vy_mps",
    )
    __slots__ = _fields
    user_id: Final[str]
    kind: Final[str]
    x_m: Final[float]
    y_m: Final[float]
    yaw_rad: Final[float]
    vx_mps: Final[float]
    vy_mps: Final[float]

    def __init__(
        self,
        user_id: str,
        kind: str,
        x_m: float,
        y_m: float,
        yaw_rad: float,
        vx_mps: float,
        vy_mps: float,
    ) -> None:
        self.user_id = user_id
        self.kind = kind
        self.x_m = x_m
        self.y_m = y_m
        self.yaw_rad = yaw_rad
        self.vx_mps = vx_mps
        self.vy_mps = vy_mps


class TrackedUser(Value):
    """One user of the room as tracked (frame P): the head pose (``None``: not
    tracked), its walking velocity (m/s), and their robot's pose (``None``: no robot
    or not tracked) and velocity (m/s)."""

    _fields = (
        "user_id",
        "hmd",
        "vx_mps",
        "vy_mps",
        "robot",
        "robot_vx_mps",
        "robot_vy_mps",
    )
    __slots__ = _fields
    user_id: Final[str]
    hmd: Final[Pose2 | None]
    vx_mps: Final[float]
    vy_mps: Final[float]
    robot: Final[Pose2 | None]
    robot_vx_mps: Final[float]
    robot_vy_mps: Final[float]

    def __init__(
        self,
        user_id: str,
        hmd: Pose2 | None,
        vx_mps: float = 0.0,
        vy_mps: float = 0.0,
        robot: Pose2 | None = None,
        robot_vx_mps: float = 0.0,
        robot_vy_mps: float = 0.0,
    ) -> None:
        self.user_id = user_id
        self.hmd = hmd
        self.vx_mps = vx_mps
        self.vy_mps = vy_mps
        self.robot = robot
        self.robot_vx_mps = robot_vx_mps
        self.robot_vy_mps = robot_vy_mps


def shown_body(
    T_VP: Transform2,
    user_id: str,
    kind: str,
    pose_P: Pose2,
    vx_mps: float = 0.0,
    vy_mps: float = 0.0,
) -> ShownBody:
    """A body at ``pose_P`` moving at ``(vx_mps, vy_mps)`` (frame P) as a viewer whose
    redirection is ``T_VP`` is shown it: position through ``T_VP``, yaw and velocity
    rotated by ``T_VP.yaw_rad`` (a velocity has no translation)."""
    x, y = transform_point(T_VP, pose_P.x_m, pose_P.y_m)
    c = math.cos(T_VP.yaw_rad)
    s = math.sin(T_VP.yaw_rad)
    return ShownBody(
        user_id,
        kind,
        x,
        y,
        wrap_angle(pose_P.yaw_rad + T_VP.yaw_rad),
        c * vx_mps - s * vy_mps,
        s * vx_mps + c * vy_mps,
    )


def _finite(pose: Pose2 | None) -> bool:
    return pose is not None and isfinite(pose.x_m) and isfinite(pose.y_m) and isfinite(pose.yaw_rad)


def shown_to(
    viewer_id: str, T_VP: Transform2, users: Sequence[TrackedUser]
) -> tuple[ShownBody, ...]:
    """Everything viewer ``viewer_id`` (redirection ``T_VP``) is shown of the others
    in ``users``: each other user's avatar, then their dog if they have a tracked
    robot, in the order of ``users``. The viewer's own entry is skipped; an
    untracked or non-finite pose is not drawn (nothing is shown where nobody knows
    the body is)."""
    shown: list[ShownBody] = []
    for user in users:
        if user.user_id == viewer_id:
            continue
        if user.hmd is not None and _finite(user.hmd):
            shown.append(shown_body(T_VP, user.user_id, AVATAR, user.hmd, user.vx_mps, user.vy_mps))
        if user.robot is not None and _finite(user.robot):
            shown.append(
                shown_body(
                    T_VP, user.user_id, DOG, user.robot, user.robot_vx_mps, user.robot_vy_mps
                )
            )
    return tuple(shown)
