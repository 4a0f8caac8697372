"""What a tracking source delivers each tick (frame P, floor-projected poses).

A source (the simulator, MQTT ``tracking/*`` topics) fills the latest pose of
each tracked body and how old it is. The controller decides staleness against
``Params.tracking_timeout_s``; the step never sees a stale pose as fresh.
"""

from __future__ import annotations

import math
from typing import Final

from controller.core.frames import Pose2
from controller.core.values import Value

__all__ = ["TrackingSample"]


class TrackingSample(Value):
    """Latest poses and their ages in seconds (``inf`` when never received)."""

    _fields = ("hmd", "leash", "robot", "hmd_age_s", "leash_age_s", "robot_age_s")
    __slots__ = _fields
    hmd: Final[Pose2 | None]
    leash: Final[Pose2 | None]
    robot: Final[Pose2 | None]
    hmd_age_s: Final[float]
    leash_age_s: Final[float]
    robot_age_s: Final[float]

    def __init__(
        self,
        hmd: Pose2 | None,
        leash: Pose2 | None = None,
        robot: Pose2 | None = None,
        hmd_age_s: float = 0.0,
        leash_age_s: float = 0.0,
        robot_age_s: float = 0.0,
    ) -> None:
        self.hmd = hmd
        self.leash = leash
        self.robot = robot
        self.hmd_age_s = hmd_age_s
        self.leash_age_s = leash_age_s
        self.robot_age_s = robot_age_s

    @staticmethod
    def empty() -> TrackingSample:
        return TrackingSample(None, None, None, math.inf, math.inf, math.inf)
