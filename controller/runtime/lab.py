"""The simulated lab behind the live controller (``ahg demo``): participant, robot, tracking.

:class:`SimulatedLab` plugs a :class:`~controller.sim.session.SimWorld` into a
:class:`~controller.runtime.app.Controller` in real time: it is the controller's
tracking source, its robot link (forwarding to the simulated car) and a sink
that shows the world the step's outputs. Each session start builds a fresh
world for the chosen condition and the next seed; between sessions the
participant stands where it stopped and the robot is still.
"""

from __future__ import annotations

import dataclasses
import logging
from typing import Any

from controller.core.city import City
from controller.core.frames import Pose2
from controller.core.room import Room
from controller.core.step import Outputs
from controller.core.tracking import TrackingSample
from controller.ports.control import Command, SessionInfo, Snapshot, UserPorts
from controller.ports.link import LinkHealth
from controller.runtime.app import Controller
from controller.sim.planner import AheadPlanner, RoutePlanner
from controller.sim.session import SessionConfig, SimWorld

__all__ = ["SimulatedLab", "simulated_controller"]

log = logging.getLogger("ahg.sim.lab")

MAX_DT_S = 0.1
"""Longest physics step: a stalled process resumes without teleporting the bodies."""


class SimulatedLab:
    """Tracking source, robot link and sink for a controller driving a simulated session.

    With ``config.users`` above one the lab holds one simulated participant and
    robot per user, placed as ``ahg sim --users`` places them
    (:func:`~controller.sim.session.start_poses`); :meth:`user` gives user ``k``'s
    tracking source and robot link. The lab itself is user ``u1``'s. The session
    stops when every user is done.
    """

    def __init__(
        self, config: SessionConfig, room: Room, city: City, planner: RoutePlanner | None = None
    ) -> None:
        self.config = config
        self.room = room
        self.city = city
        if planner is None:
            planner = AheadPlanner(city) if config.task == "explore" else RoutePlanner(city)
        self.planner = planner
        self.planner.prepare()  # no import or graph build in a session's tick
        if isinstance(planner, AheadPlanner):
            # Explore goals searched ahead, in a worker, so no tick runs a route search
            # (docs/architecture.md, "Loop timing"); every explore walk starts here.
            x0, y0, x1, y1 = city.bounds_xy
            task = city.task
            planner.start(task.start_xy if task is not None else ((x0 + x1) / 2, (y0 + y1) / 2))
        self.users_count = config.users
        self.worlds: list[SimWorld] = []
        self.controller: Controller | None = None
        self._last_s: list[float | None] = [None] * config.users
        if config.users == 1:
            self._standing = [Pose2(room.center_xy[0], room.center_xy[1], 0.0)]
        else:
            from controller.sim.session import start_poses

            self._standing = [p for p in start_poses(room, config.users) if p is not None]
        self._seed = config.seed - 1
        self._completed_reported = False
        self._users = [self] + [_LabUser(self, k) for k in range(1, config.users)]

    @property
    def world(self) -> SimWorld | None:
        """User ``u1``'s simulated world (``None`` between sessions)."""
        return self.worlds[0] if self.worlds else None

    def user(self, index: int) -> Any:
        """User ``index``'s tracking source and robot link (index 0: the lab itself)."""
        return self._users[index]

    def user_ports(self) -> tuple[UserPorts, ...]:
        """Every user's :class:`~controller.ports.control.UserPorts` (ids ``u1``, ``u2``...)."""
        return tuple(
            UserPorts(f"u{k + 1}", self._users[k], self._users[k]) for k in range(self.users_count)
        )

    def new_world(self, condition: str) -> SimWorld:
        return self.new_worlds(condition)[0]

    def new_worlds(self, condition: str) -> list[SimWorld]:
        """Fresh worlds for a session (the next seed), one per user."""
        self._seed += 1
        params = dataclasses.replace(self.config.params).updated({"condition": condition})
        config = dataclasses.replace(self.config, params=params, seed=self._seed)
        if self.users_count == 1:
            return [SimWorld(config, room=self.room, city=self.city, planner=self.planner)]
        return [
            SimWorld(
                config,
                room=self.room,
                city=self.city,
                planner=self.planner,
                start_P=self._standing[k],
                user_index=k,
            )
            for k in range(self.users_count)
        ]

    def attach(self, controller: Controller) -> None:
        """Register as the controller's session hook and sink."""
        self.controller = controller
        controller.session_hooks.append(self.on_session)
        controller.sinks.append(self.sink)

    # --- TrackingSource ------------------------------------------------------------
    def sample(self, now_s: float, previous: Outputs | None) -> TrackingSample:
        return self.sample_user(0, now_s, previous)

    def sample_user(self, k: int, now_s: float, previous: Outputs | None) -> TrackingSample:
        last = self._last_s[k]
        dt = 0.0 if last is None else min(MAX_DT_S, max(0.0, now_s - last))
        self._last_s[k] = now_s
        if not self.worlds:
            return TrackingSample(self._standing[k], self._standing[k], None)
        worlds = self.worlds
        # The other users' avatars as this one sees them (docs/participant-model.md).
        others = [w.body() for j, w in enumerate(worlds) if j != k]
        return worlds[k].sense(dt, previous, others)

    # --- session hook and sink -------------------------------------------------------
    def on_session(self, action: str, info: SessionInfo) -> None:
        if action == "start":
            self.worlds = self.new_worlds(info.condition)
            self._completed_reported = False
            if self.controller is not None:
                for k, world in enumerate(self.worlds):
                    state = self.controller.states[k]
                    self.controller.set_state(k, state._replace(T_VP=world.start_T_VP))
        elif self.worlds:
            self._standing = [w.participant.pose for w in self.worlds]
            self.worlds = []

    def sink(self, out: Outputs, snapshot: Snapshot) -> None:
        worlds = self.worlds
        if not worlds or not snapshot.session.running:
            return
        users = snapshot.users
        for k, world in enumerate(worlds):
            user_out = users[k].outputs if k < len(users) else (out if k == 0 else None)
            if user_out is not None and not world.done:
                world.observe(user_out)
        if (
            all(w.done for w in worlds)
            and not self._completed_reported
            and self.controller is not None
        ):
            self._completed_reported = True
            if all(w.completed for w in worlds):
                self.controller.mark_completed()
            self.controller.submit(Command("session", {"action": "stop"}, who="simulator"))

    # --- RobotLink (the simulated car of the current world) --------------------------
    def send(self, left_mps: float, right_mps: float) -> None:
        self.send_user(0, left_mps, right_mps)

    def stop(self) -> None:
        self.stop_user(0)

    def health(self) -> LinkHealth:
        return self.health_user(0)

    def send_user(self, k: int, left_mps: float, right_mps: float) -> None:
        robot = self.worlds[k].robot if self.worlds else None
        if robot is not None:
            if self.worlds[k].done:  # a user who finished stands still, and so does the robot
                robot.stop()
            else:
                robot.send(left_mps, right_mps)

    def stop_user(self, k: int) -> None:
        robot = self.worlds[k].robot if self.worlds else None
        if robot is not None:
            robot.stop()

    def health_user(self, k: int) -> LinkHealth:
        robot = self.worlds[k].robot if self.worlds else None
        if robot is None:
            return LinkHealth(connected=False, detail="simulated; no robot in this session")
        return robot.health()

    def close(self) -> None:
        for k in range(len(self.worlds)):
            self.stop_user(k)
        if isinstance(self.planner, AheadPlanner):
            self.planner.close()

    def robot_truth(self, k: int = 0) -> Any:
        """User ``k``'s simulated robot's true state (tests, the console's ground truth)."""
        robot = self.worlds[k].robot if self.worlds else None
        return None if robot is None else robot.state


class _LabUser:
    """User ``k`` (k >= 1) of a :class:`SimulatedLab`: their tracking source and robot link."""

    def __init__(self, lab: SimulatedLab, k: int) -> None:
        self.lab = lab
        self.k = k

    def sample(self, now_s: float, previous: Outputs | None) -> TrackingSample:
        return self.lab.sample_user(self.k, now_s, previous)

    def send(self, left_mps: float, right_mps: float) -> None:
        self.lab.send_user(self.k, left_mps, right_mps)

    def stop(self) -> None:
        self.lab.stop_user(self.k)

    def health(self) -> LinkHealth:
        return self.lab.health_user(self.k)

    def close(self) -> None:
        self.stop()


def simulated_controller(
    config: SessionConfig,
    *,
    room: Room | None = None,
    city: City | None = None,
    rate_hz: float = 90.0,
    **controller_options: Any,
) -> tuple[Controller, SimulatedLab]:
    """A controller wired to a simulated lab (what ``ahg demo`` runs).

    No session is running yet: submit ``Command("session", {"action": "start",
    ...})`` to start one.
    """
    from controller.core.city import load_city
    from controller.core.room import load_room
    from controller.core.step import World
    from controller.core.wheels import ELEGOO_V4

    room = room if room is not None else load_room(config.room)
    city = city if city is not None else load_city(config.city)
    lab = SimulatedLab(config, room, city)
    world = World(room, city, ELEGOO_V4.wheel_separation_m)
    users = lab.user_ports() if config.users > 1 else None
    controller = Controller(
        world, config.params, lab, lab, rate_hz=rate_hz, users=users, **controller_options
    )
    lab.attach(controller)
    return controller, lab
