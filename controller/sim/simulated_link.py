"""`SimulatedRobotLink`: the in-process robot, a `RobotBody` (controller/sim/body.py).

The simulator's robot: commands go through the same m/s -> wire-command
mapping as the serial driver (:func:`controller.core.wheels.mps_to_command`)
and the same 250 ms watchdog as the firmware, but in simulated time and
without bytes. The simulator owns the clock: it calls :meth:`advance` once
per tick after :meth:`send`, and reads :meth:`tracked_pose`.
"""

from __future__ import annotations

import math
import random
from typing import Final

from controller.core.frames import Pose2
from controller.core.mathfns import isfinite
from controller.core.wheels import mps_to_command
from controller.ports.link import LinkHealth
from controller.sim.robot_physics import RobotModel, RobotState

__all__ = ["WATCHDOG_S", "SimulatedRobotLink"]

WATCHDOG_S: Final = 0.25
"""Motors stop when no command arrived for this long (as in the firmware)."""


class SimulatedRobotLink:
    """A `RobotLink` whose robot is :class:`RobotModel` physics, stepped by the caller.

    Latest command wins; a non-finite speed stops both wheels; after
    :meth:`close` commands are ignored and the wheels are stopped. ``rng``
    drives slip and tracker noise (one per link, never a shared global).
    """

    def __init__(
        self,
        model: RobotModel | None = None,
        state: RobotState | None = None,
        rng: random.Random | None = None,
        watchdog_s: float = WATCHDOG_S,
    ) -> None:
        self.model = model if model is not None else RobotModel()
        self.state = state if state is not None else RobotState()
        self.rng = rng if rng is not None else random.Random(0)
        self.watchdog_s = watchdog_s
        self._left_cmd = 0
        self._right_cmd = 0
        self._since_command_s = math.inf
        self._watchdog_tripped = False
        self._closed = False
        self.commands_received = 0

    # --- RobotLink ---------------------------------------------------------------------
    def send(self, left_mps: float, right_mps: float) -> None:
        if self._closed:
            return
        self.commands_received += 1
        self._since_command_s = 0.0
        if not (isfinite(left_mps) and isfinite(right_mps)):
            self._left_cmd = self._right_cmd = 0
            return
        mapping = self.model.mapping
        self._left_cmd = mps_to_command(left_mps, mapping)
        self._right_cmd = mps_to_command(right_mps, mapping)

    def stop(self) -> None:
        self._left_cmd = self._right_cmd = 0

    def health(self) -> LinkHealth:
        return LinkHealth(
            connected=not self._closed,
            last_status_age_s=None if self._closed else 0.0,
            watchdog_tripped=self._watchdog_tripped,
            detail="simulated",
        )

    def close(self) -> None:
        self.stop()
        self._closed = True

    # --- simulation ----------------------------------------------------------------------
    @property
    def commands(self) -> tuple[int, int]:
        """The wire commands (left, right) the motors currently obey."""
        return self._left_cmd, self._right_cmd

    def advance(self, dt_s: float) -> RobotState:
        """Step the physics by ``dt_s`` under the latest command (or the watchdog's stop)."""
        self._since_command_s += dt_s
        if self._since_command_s > self.watchdog_s:
            if self._left_cmd or self._right_cmd:
                self._watchdog_tripped = True
            self._left_cmd = self._right_cmd = 0
        self.state = self.model.step(self.state, self._left_cmd, self._right_cmd, dt_s, self.rng)
        return self.state

    def tracked_pose(self) -> Pose2:
        """The robot's pose as the tracker reports it (noisy, frame P)."""
        return self.model.tracked_pose(self.state, self.rng)
