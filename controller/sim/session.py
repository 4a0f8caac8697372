"""A simulated session: participant + the one guidance ``step`` on a virtual clock.

Each tick: the participant moves for ``dt_s`` given the previous outputs
(``T_VP``, any active reset, the leash force on its hand); in the
``haptics`` condition the robot's physics advances under the last command
and the leash drags it if stretched past its maximum; the poses (head, hand,
robot, the latter with tracker noise) are the tracking inputs; ``step`` runs;
its wheel command goes to the robot; metrics accumulate; the task is
checked. The same :class:`SimSession`
serves ``ahg sim`` (as fast as possible), ``ahg bench`` and the demo (one
tick per 90 Hz deadline).

Tasks: ``navigate`` is the paper's (section V-A): start at an intersection,
reach a goal one block away, time limit 5 min 30 s; ``explore`` picks a new
random goal on arrival and walks until ``duration_s``. With a recorded path
(``virtual_path``: a file pair, or the name of a bundled OpenRDW path) the
session is an exact replay (``controller.sim.replay``): no city, no seed
dependence, ``completed`` once the path is walked to its end, cut at the
recorded duration plus a margin.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Final

from controller.core import registry
from controller.core.city import City, load_city
from controller.core.frames import Pose2, wrap_angle
from controller.core.leash import max_stretch_m
from controller.core.mathfns import hypot
from controller.core.metrics import SessionMetrics
from controller.core.params import Params
from controller.core.presets import preset_of
from controller.core.room import Room, load_room
from controller.core.shared_view import DOG, ShownBody, TrackedUser, shown_to
from controller.core.step import (
    USER_RADIUS_M,
    Inputs,
    Outputs,
    State,
    World,
    initial_state,
    step,
    step_agents,
)
from controller.core.tracking import TrackingSample
from controller.sim.body import RobotBody, RobotBodyFactory
from controller.sim.noise import FastRandom
from controller.sim.participant import DogPercept, Participant, draw_model
from controller.sim.pathfile import RecordedPath, load_recorded_path
from controller.sim.planner import RoutePlanner
from controller.sim.replay import ReplayParticipant, ResetTrigger, start_transform
from controller.sim.robot_physics import RobotModel, RobotState
from controller.sim.simulated_link import SimulatedRobotLink

__all__ = ["SessionConfig", "SimSession", "SimWorld", "run_session", "start_transform"]

TASKS: Final = ("navigate", "explore")
MAX_USERS: Final = 4
"""As OpenRDW, which simulates 1 to 4 users in one room."""
START_RING_M: Final = 1.0
"""Several users start on a circle of this radius about the room centre (at most
a third of the way to the nearest wall), evenly spaced, facing along the circle."""
USER_SEED_STRIDE: Final = 7907
"""User ``k``'s random streams are seeded ``seed + k * USER_SEED_STRIDE`` (user 0: ``seed``)."""
EXPLORE_DEFAULT_S: Final = 300.0
HAND_FORWARD_M: Final = 0.3
HAND_RIGHT_M: Final = 0.2
"""Where the leash handle is held, relative to the head (forward, right), metres."""


def hand_pose(head: Pose2) -> Pose2:
    """The leash handle's pose for a participant whose head is at ``head``."""
    c = math.cos(head.yaw_rad)
    s = math.sin(head.yaw_rad)
    return Pose2(
        head.x_m + c * HAND_FORWARD_M + s * HAND_RIGHT_M,
        head.y_m + s * HAND_FORWARD_M - c * HAND_RIGHT_M,
        head.yaw_rad,
    )


@dataclass(frozen=True, slots=True)
class SessionConfig:
    """What one simulated session runs. Paths or shipped names for room and city."""

    room: str = "lab-4x4"
    city: str = "city"
    params: Params = field(default_factory=Params)
    task: str = "navigate"
    seed: int = 1
    duration_s: float | None = None
    dt_s: float = 1.0 / 90.0
    virtual_path: str | None = None
    sampling_intervals: str | None = None
    participant: tuple[tuple[str, float], ...] = ()
    """Participant-model overrides ``(name, value)`` (controller/sim/participant.py,
    docs/participant-model.md): fixed values instead of the defaults or draws."""
    start_pose: str = "center"
    """Replay only: the physical start (``controller.sim.replay.START_POSES``)."""
    users: int = 1
    """Users sharing the room (1 to :data:`MAX_USERS`), each with their own ``T_VP``,
    object of interest and robot."""


class SimWorld:
    """The simulated physical world: the participant and, in ``haptics``, the robot.

    It is a tracking source: :meth:`sense` moves the bodies for one tick
    given the controller's previous outputs and returns what the trackers
    see; :meth:`observe` takes the new outputs (replanning after a leash
    pull, the task's end). The robot is commanded through :attr:`robot`
    (a :class:`~controller.sim.body.RobotBody`; by default a
    :class:`SimulatedRobotLink`, so the in-process robot obeys the same
    watchdog and wheel mapping as the firmware). Deterministic for a seed.
    """

    def __init__(
        self,
        config: SessionConfig,
        *,
        room: Room | None = None,
        city: City | None = None,
        planner: RoutePlanner | None = None,
        robot_model: RobotModel | None = None,
        robot_factory: RobotBodyFactory | None = None,
        start_P: Pose2 | None = None,
        user_index: int = 0,
    ) -> None:
        """``start_P``: where the participant stands at the start (frame P; default the
        room centre facing +x); ``user_index`` picks the random streams of user ``k``
        of several (:data:`USER_SEED_STRIDE`)."""
        if config.task not in TASKS:
            raise ValueError(f"unknown task {config.task!r}; expected one of {list(TASKS)}")
        self.config = config
        self.params = config.params
        self.room = room if room is not None else load_room(config.room)
        self.room.check_fits(self.params.reset_buffer_m)
        seed = config.seed + user_index * USER_SEED_STRIDE
        self.user_index = user_index
        self.user_id = f"u{user_index + 1}"
        self.rng = FastRandom(seed)
        self.model = draw_model(self.rng, dict(config.participant))
        self.t_s = 0.0
        self.completed = False
        self.completion_time_s: float | None = None
        self.done = False
        self.recorded: RecordedPath | None = None
        self.replay: ReplayParticipant | None = None
        self.replay_resets = 0
        self.city: City | None = None
        self.planner: RoutePlanner | None = None
        if config.virtual_path is not None:
            self._init_replay(config, start_P)
            return
        self.city = city if city is not None else load_city(config.city)
        cx, cy = self.room.center_xy
        task = self.city.task
        self.planner = planner if planner is not None else RoutePlanner(self.city)
        if config.task == "navigate":
            if task is None:
                raise ValueError(
                    f"city {self.city.source} defines no [task]; "
                    "use --task explore or add a [task] to its labels file"
                )
            start_V = Pose2(task.start_xy[0], task.start_xy[1], task.start_yaw_rad)
            route = self.planner.plan(task.start_xy, task.goal_xy)
            self.time_limit_s = task.time_limit_s
            if config.duration_s is not None:
                self.time_limit_s = min(self.time_limit_s, config.duration_s)
        else:
            if task is not None:
                start_V = Pose2(task.start_xy[0], task.start_xy[1], task.start_yaw_rad)
            else:
                sx, sy = self.planner.random_free_point(self.rng, _middle(self.city), 0.0, 30.0)
                start_V = Pose2(sx, sy, self.rng.uniform(-math.pi, math.pi))
            route = self._explore_route((start_V.x_m, start_V.y_m))
            self.time_limit_s = config.duration_s or EXPLORE_DEFAULT_S
        self._goal_xy = route[-1]
        pose_P = start_P if start_P is not None else Pose2(cx, cy, 0.0)
        self.participant: Participant | ReplayParticipant = Participant(
            self.model,
            self.rng,
            pose_P,
            route,
            None,
            self.planner.in_obstacle,
            self.room,
        )
        self.start_T_VP = start_transform(pose_P, start_V)
        self.robot: RobotBody | None = None
        self.robot_inside_room = True
        self.robot_dragged_s = 0.0
        """Time the leash, stretched to its maximum, dragged the robot after the hand."""
        self.robot_ground_speed_max_mps = 0.0
        """Fastest true ground speed of the robot (its wheels, or dragged)."""
        self.robot_wheel_speed_max_mps = 0.0
        """Fastest wheel surface speed the robot's motors reached."""
        self.robot_vxy_mps = (0.0, 0.0)
        """The robot's true ground velocity over the last tick (m/s, frame P)."""
        if robot_model is None:  # the selected robot's wheels (ahg.robots)
            robot_model = RobotModel(mapping=registry.robots.get(self.params.robot).mapping)
        self.robot_model = robot_model
        if self.params.condition == "haptics":
            # The robot starts where the dog will: ahead of and beside the user.
            p = self.params
            c = math.cos(pose_P.yaw_rad)
            si = math.sin(pose_P.yaw_rad)
            lead = p.dog_lead_m
            side = p.dog_side_offset_m
            # robot_factory (same arguments) swaps in another robot, e.g. EmulatedRobot.
            self.robot = (robot_factory or SimulatedRobotLink)(
                self.robot_model,
                RobotState(
                    pose_P.x_m + c * lead - si * side,
                    pose_P.y_m + si * lead + c * side,
                    pose_P.yaw_rad,
                ),
                FastRandom(seed * 7919 + 17),
            )

    def _init_replay(self, config: SessionConfig, start_P: Pose2 | None) -> None:
        """An exact replay (``controller.sim.replay``): no city, dog or robot."""
        from pathlib import Path

        from controller.core.errors import InputError
        from controller.sim.openrdw_paths import bundled_path
        from controller.sim.replay import ReplayTrack, start_pose

        assert config.virtual_path is not None
        if self.params.condition != "none":
            raise InputError(
                "a path replay runs without the city, the dog and the robot: use --condition none"
            )
        if config.sampling_intervals is not None:
            self.recorded = load_recorded_path(config.virtual_path, config.sampling_intervals)
        elif not Path(config.virtual_path).exists():
            self.recorded = bundled_path(config.virtual_path)
        else:
            raise InputError(f"{config.virtual_path}: a path file needs --sampling-intervals")
        track = ReplayTrack(self.recorded)
        self.track = track
        pose_P = start_P if start_P is not None else start_pose(self.room, config.start_pose)
        self.start_T_VP = start_transform(pose_P, track.virtual_start())
        self.time_limit_s = track.time_limit_s(0)
        if config.duration_s is not None:
            self.time_limit_s = min(self.time_limit_s, config.duration_s)
        self._goal_xy = (track.xs[-1], track.ys[-1])
        self.replay = ReplayParticipant(track, pose_P, self.start_T_VP, self._reset_trigger())
        self.participant = self.replay
        self.robot = None
        self.robot_inside_room = True
        self.robot_model = RobotModel(mapping=registry.robots.get(self.params.robot).mapping)

    def _reset_trigger(self) -> ResetTrigger:
        """The step's reset trigger in this room with these parameters."""
        from controller.sim.replay import kernel_trigger

        return kernel_trigger(self.room, self.params)

    def world(self) -> World:
        """The step's world for this simulation."""
        return World(self.room, self.city, self.robot_model.mapping.wheel_separation_m)

    def _explore_route(self, from_xy: tuple[float, float]) -> list[tuple[float, float]]:
        assert self.planner is not None
        goal = self.planner.explore_goal(self.rng, from_xy)
        self._goal_xy = goal
        return self.planner.plan(from_xy, goal)

    def body(self) -> TrackedUser:
        """The participant's and the robot's true poses and velocities (m, m/s, frame
        P): what the shared VE shows another user of them
        (:func:`controller.core.shared_view.shown_to`)."""
        p = self.participant
        pose = p.pose
        speed = p.speed_mps if isinstance(p, Participant) else 0.0
        robot = None if self.robot is None else self.robot.state
        return TrackedUser(
            self.user_id,
            pose,
            speed * math.cos(pose.yaw_rad),
            speed * math.sin(pose.yaw_rad),
            None if robot is None else Pose2(robot.x_m, robot.y_m, robot.yaw_rad),
            *self.robot_vxy_mps,
        )

    def sense(
        self,
        dt_s: float,
        previous: Outputs | None,
        others: Sequence[TrackedUser] = (),
    ) -> TrackingSample:
        """Move the bodies for ``dt_s`` and return the tracked poses.

        The participant reacts to the previous outputs (redirection, reset,
        leash force, its dog) and walks round what the VE shows it: its own dog
        and the other users (``others``: their :meth:`body`) as avatars and their
        robots as dogs, drawn co-located through this user's ``T_VP``
        (:func:`controller.core.shared_view.shown_to`); the robot's physics runs
        under its latest command, and a leash stretched past its maximum drags
        the robot after the hand.
        """
        self.t_s += dt_s
        participant = self.participant
        if previous is None or dt_s == 0.0:
            pose = participant.pose
        else:
            leash = previous.leash
            pull = (leash.fx_n, leash.fy_n) if leash.tension_n > 0.0 else None
            if isinstance(participant, Participant):
                dog = previous.dog
                seen = (
                    None if dog is None else DogPercept(dog.x_m, dog.y_m, dog.speed_mps, dog.mode)
                )
                T = previous.T_VP
                shown = shown_to(self.user_id, T, others)
                if dog is not None:  # its own dog, where the renderer draws it
                    own = ShownBody(
                        self.user_id,
                        DOG,
                        dog.x_m,
                        dog.y_m,
                        dog.yaw_rad,
                        dog.speed_mps * math.cos(dog.yaw_rad),
                        dog.speed_mps * math.sin(dog.yaw_rad),
                    )
                    shown = (own, *shown)
                pose = participant.update(dt_s, T, previous.reset, pull, seen, shown)
            else:  # an exact path replay: the recording walks, it sees nothing
                pose = participant.update(dt_s, previous.T_VP, previous.reset, pull)
        hand = hand_pose(pose)
        robot = self.robot
        robot_pose = None
        if robot is not None:
            before = robot.state
            state = robot.advance(dt_s)
            p = self.params
            reach = max_stretch_m(p.leash_slack_m, p.leash_stiffness_n_per_m, p.leash_max_tension_n)
            dx = state.x_m - hand.x_m
            dy = state.y_m - hand.y_m
            d = hypot(dx, dy)
            if d > reach:
                robot.state = RobotState(
                    hand.x_m + dx * reach / d,
                    hand.y_m + dy * reach / d,
                    state.yaw_rad,
                    state.left_mps,
                    state.right_mps,
                )
                self.robot_dragged_s += dt_s
            state = robot.state
            if dt_s > 0.0:
                self.robot_vxy_mps = (
                    (state.x_m - before.x_m) / dt_s,
                    (state.y_m - before.y_m) / dt_s,
                )
                ground = hypot(state.x_m - before.x_m, state.y_m - before.y_m) / dt_s
                self.robot_ground_speed_max_mps = max(self.robot_ground_speed_max_mps, ground)
            self.robot_wheel_speed_max_mps = max(
                self.robot_wheel_speed_max_mps, abs(state.left_mps), abs(state.right_mps)
            )
            if not self.room.contains(state.x_m, state.y_m):
                self.robot_inside_room = False
            robot_pose = robot.tracked_pose()
        return TrackingSample(pose, hand, robot_pose)

    def _check_replay(self, out: Outputs) -> None:
        """A replay is complete at the path's end, cut at its time limit."""
        from controller.core.events import EV_RESET_START
        from controller.sim.replay import MAX_RESETS

        for event in out.events:
            if event.kind == EV_RESET_START:
                self.replay_resets += 1
        assert self.replay is not None
        if self.replay.arrived and out.reset is None:
            self.completed = True
            self.completion_time_s = self.t_s
            self.done = True
            return
        limit = self.track.time_limit_s(self.replay_resets)
        if self.config.duration_s is not None:
            limit = min(limit, self.config.duration_s)
        self.time_limit_s = limit
        if self.t_s >= limit - 1e-9 or self.replay_resets > MAX_RESETS:
            self.done = True

    def observe(self, out: Outputs) -> None:
        """Take the step's outputs: replan after a pull, check the task."""
        participant = self.participant
        if (
            participant.pulled
            and out.leash.tension_n < self.model.perceptible_tension_n
            and self.planner is not None
            and out.user_V is not None
            and not participant.arrived
        ):
            # Pulled off the route by the leash: plan again from here, unless the
            # next waypoint is still in plain sight.
            participant.pulled = False
            waypoint = participant.waypoints[participant.index]
            if not self.planner.line_of_sight(out.user_V.xy, waypoint):
                participant.set_route(self.planner.plan(out.user_V.xy, self._goal_xy))
        self._check_task(out)

    def _check_task(self, out: Outputs) -> None:
        if self.replay is not None:
            self._check_replay(out)
            return
        if self.t_s >= self.time_limit_s - 1e-9:
            self.done = True
            return
        participant = self.participant
        if not participant.arrived or out.reset is not None:
            return
        if self.config.task == "navigate":
            self.completed = True
            self.completion_time_s = self.t_s
            self.done = True
        else:
            assert out.user_V is not None
            participant.set_route(self._explore_route((out.user_V.x_m, out.user_V.y_m)))


class SimSession:
    """One simulated session: one or more :class:`SimWorld` agents tracked by the step.

    One user runs :func:`~controller.core.step.step`; several share the room
    through :func:`~controller.core.step.step_agents` (each with their own
    participant, ``T_VP``, object of interest and robot). The single-user
    attributes (``world``, ``state``, ``outputs``, ``inputs``, ``metrics``)
    are user ``u1``'s; ``worlds``, ``states``, ``all_outputs``, ``all_inputs``
    and ``all_metrics`` hold every user's. Advanced by :meth:`tick`;
    deterministic for a seed.
    """

    def __init__(self, config: SessionConfig, **world_options: Any) -> None:
        if not 1 <= config.users <= MAX_USERS:
            raise ValueError(f"users must be 1 to {MAX_USERS}, got {config.users}")
        self.config = config
        self.params = config.params
        if config.users == 1:
            self.worlds = [SimWorld(config, **world_options)]
        else:
            room = world_options.pop("room", None) or load_room(config.room)
            starts = start_poses(room, config.users)
            first = SimWorld(config, room=room, start_P=starts[0], **world_options)
            shared = {**world_options, "room": room, "city": first.city}
            shared.setdefault("planner", first.planner)
            self.worlds = [first] + [
                SimWorld(config, start_P=starts[k], user_index=k, **shared)
                for k in range(1, config.users)
            ]
        self.world = self.worlds[0]
        self.room = self.world.room
        self.city = self.world.city
        self.user_ids = tuple(f"u{k + 1}" for k in range(config.users))
        self.all_metrics = [SessionMetrics() for _ in self.worlds]
        self.metrics = self.all_metrics[0]
        self.robot_robot_contacts = 0
        self.robot_user_contacts = 0
        self.robot_own_user_contacts = 0
        self._touching: set[tuple[str, int, int]] = set()
        self._radius_m = (
            registry.robots.get(self.params.robot).radius_m
            if any(w.robot is not None for w in self.worlds)
            else None
        )
        self.states: tuple[State, ...] = tuple(
            initial_state(w.world(), w.start_T_VP, uid)
            for w, uid in zip(self.worlds, self.user_ids, strict=True)
        )
        self.all_inputs: tuple[Inputs, ...] = tuple(Inputs(0.0, None) for _ in self.worlds)
        samples = [w.sense(0.0, None) for w in self.worlds]
        self.all_outputs: tuple[Outputs, ...] = self._step(samples, 0.0, False, False)

    @property
    def state(self) -> State:
        return self.states[0]

    @property
    def inputs(self) -> Inputs:
        """User ``u1``'s inputs of the latest step (what a recorder stores with its outputs)."""
        return self.all_inputs[0]

    @property
    def outputs(self) -> Outputs:
        return self.all_outputs[0]

    @property
    def t_s(self) -> float:
        return self.world.t_s

    @property
    def done(self) -> bool:
        return all(w.done for w in self.worlds)

    @property
    def participant(self) -> Participant | ReplayParticipant:
        return self.world.participant

    @property
    def robot(self) -> RobotBody | None:
        return self.world.robot

    def tick(self, reset_requested: bool = False, estop: bool = False) -> Outputs:
        """Advance one ``dt_s``; returns user ``u1``'s outputs (:attr:`all_outputs`: all)."""
        dt = self.config.dt_s
        worlds = self.worlds
        if len(worlds) == 1:
            samples = [worlds[0].sense(dt, self.all_outputs[0])]
        else:  # each sees the others where they are before anyone moves (order-free)
            bodies = [w.body() for w in worlds]
            samples = [
                w.sense(dt, out, bodies[:k] + bodies[k + 1 :])
                for k, (w, out) in enumerate(zip(worlds, self.all_outputs, strict=True))
            ]
        outs = self._step(samples, dt, reset_requested, estop)
        self.all_outputs = outs
        # Indexed rather than zip(..., strict=True): compiled, a zip with a keyword is a
        # generic call (about 1.7 k instructions), an indexed loop native; the lists are
        # one entry per user by construction.
        all_metrics = self.all_metrics
        all_inputs = self.all_inputs
        for k in range(len(worlds)):
            world = worlds[k]
            metrics = all_metrics[k]
            out = outs[k]
            inputs = all_inputs[k]
            if not world.done:
                metrics.add(out, dt, inputs.robot)
                world.observe(out)
        if self._radius_m is not None:
            self._count_contacts(self._radius_m)
        return outs[0]

    def _step(
        self, samples: list[TrackingSample], dt: float, reset_requested: bool, estop: bool
    ) -> tuple[Outputs, ...]:
        worlds = self.worlds
        built = []
        for k in range(len(worlds)):  # indexed, as in tick: one sample per world
            s = samples[k]
            built.append(
                Inputs(worlds[k].t_s, s.hmd, True, reset_requested, s.leash, s.robot, True, estop)
            )
        inputs = tuple(built)
        self.all_inputs = inputs
        if len(inputs) == 1:
            state, out = step(self.states[0], inputs[0], self.params, dt)
            self.states = (state,)
            outs: tuple[Outputs, ...] = (out,)
        else:
            self.states, outs = step_agents(self.states, inputs, self.params, dt)
        for k in range(len(worlds)):
            world = worlds[k]
            out = outs[k]
            robot = world.robot
            if robot is not None:
                if world.done:  # a user who finished stands still, and so does their robot
                    robot.send(0.0, 0.0)
                else:
                    robot.send(out.drive.left_mps, out.drive.right_mps)
        return outs

    def _count_contacts(self, radius_m: float) -> None:
        """Count new contacts (episodes, not ticks) from the true simulated positions:
        robot with robot (bodies overlap), robot with another user and robot with its
        own user (body within :data:`USER_RADIUS_M` of the user's centre)."""
        robots = [w.robot.state if w.robot is not None else None for w in self.worlds]
        users = [w.participant.pose for w in self.worlds]
        touching: set[tuple[str, int, int]] = set()
        for a, ra in enumerate(robots):
            if ra is None:
                continue
            for b in range(a + 1, len(robots)):
                rb = robots[b]
                if rb is not None and hypot(ra.x_m - rb.x_m, ra.y_m - rb.y_m) < 2 * radius_m:
                    touching.add(("robot", a, b))
            for b, u in enumerate(users):
                if hypot(ra.x_m - u.x_m, ra.y_m - u.y_m) < radius_m + USER_RADIUS_M:
                    touching.add(("own" if a == b else "user", a, b))
        for kind, _, _ in touching - self._touching:
            if kind == "robot":
                self.robot_robot_contacts += 1
            elif kind == "user":
                self.robot_user_contacts += 1
            else:
                self.robot_own_user_contacts += 1
        self._touching = touching

    def _user_result(self, k: int) -> dict[str, Any]:
        metrics = self.all_metrics[k]
        summary = metrics.summary()
        w = self.worlds[k]
        return {
            "bips": summary["bips"],
            "reset_count": summary["reset_count"],
            "completed": w.completed,
            "completion_time_s": w.completion_time_s,
            **{k: v for k, v in summary.items() if k not in ("bips", "reset_count")},
            "user_reset_count": metrics.user_reset_count,
            "preferred_speed_mps": w.model.preferred_speed_mps if w.replay is None else None,
            **metrics.haptics_summary(),
            "robot_inside_room": w.robot_inside_room if w.robot is not None else None,
            **(
                {
                    "robot_dragged_s": w.robot_dragged_s,
                    "robot_ground_speed_max_mps": w.robot_ground_speed_max_mps,
                    "robot_wheel_speed_max_mps": w.robot_wheel_speed_max_mps,
                }
                if w.robot is not None
                else {}
            ),
        }

    def result(self) -> dict[str, Any]:
        """The session's figures (the ``ahg sim --json`` object, minus wall time).

        One user: that user's figures at the top level, as always. Several:
        the top level sums BiPs and resets, ``completed`` / ``robot_inside_room``
        hold for every user, ``completion_time_s`` is the last user's; each
        user's own figures are in ``users`` (always present, one entry per user).
        """
        p = self.params
        users = [{"user": uid, **self._user_result(k)} for k, uid in enumerate(self.user_ids)]
        settings = {
            "seed": self.config.seed,
            "task": "replay" if self.world.recorded is not None else self.config.task,
            "room": self.room.name,
            "city": self.city.name if self.city is not None else None,
            "redirector": p.redirector,
            "resetter": p.resetter,
            "guidance": preset_of(p),
            "object_of_interest": p.object_of_interest,
            "robot": p.robot,
            "condition": p.condition,
        }
        if len(users) == 1:
            out = {k: v for k, v in users[0].items() if k != "user"} | settings
        else:
            times = [u["completion_time_s"] for u in users]
            inside = [u["robot_inside_room"] for u in users]
            out = {
                "bips": sum(u["bips"] for u in users),
                "reset_count": sum(u["reset_count"] for u in users),
                "completed": all(u["completed"] for u in users),
                "completion_time_s": None if None in times else max(times),
                "sim_time_s": max(u["sim_time_s"] for u in users),
                **settings,
                "robot_inside_room": None if None in inside else all(inside),
            }
        out["users_count"] = len(users)
        out["user_reset_count"] = sum(m.user_reset_count for m in self.all_metrics)
        out["robot_robot_contacts"] = self.robot_robot_contacts
        out["robot_user_contacts"] = self.robot_user_contacts
        out["robot_own_user_contacts"] = self.robot_own_user_contacts
        out["users"] = users
        return out


def start_poses(room: Room, users: int) -> list[Pose2 | None]:
    """Where ``users`` participants stand at the start (frame P).

    One: the room centre facing +x (``None``: :class:`SimWorld`'s default).
    Several: evenly spaced on a circle of :data:`START_RING_M` about the
    centre (at most a third of the way to the nearest wall), each facing
    along the circle (counter-clockwise), so nobody starts facing another.
    """
    if users == 1:
        return [None]
    cx, cy = room.center_xy
    radius = min(START_RING_M, room.signed_distance(cx, cy) / 3.0)
    poses: list[Pose2 | None] = []
    for k in range(users):
        a = 2.0 * math.pi * k / users
        poses.append(
            Pose2(
                cx + radius * math.cos(a), cy + radius * math.sin(a), wrap_angle(a + 0.5 * math.pi)
            )
        )
    return poses


def _middle(city: City) -> tuple[float, float]:
    x0, y0, x1, y1 = city.bounds_xy
    return ((x0 + x1) / 2.0, (y0 + y1) / 2.0)


def run_session(config: SessionConfig, **kwargs: Any) -> dict[str, Any]:
    """Run a session to its end as fast as possible; returns :meth:`SimSession.result`
    plus ``wall_time_s``."""
    start = time.perf_counter()
    session = SimSession(config, **kwargs)
    while not session.done:
        session.tick()
    result = session.result()
    result["wall_time_s"] = time.perf_counter() - start
    return result
