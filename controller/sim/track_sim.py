"""A simulated lab on the far side of a bus: the participant and car of ``ahg track-sim``.

:class:`TrackSim` plays the tracking system and the robot for a live
controller (``ahg run`` with ``[robot] port = "mqtt"``): a
:class:`~controller.sim.session.SimWorld` participant and car are stepped by
:meth:`TrackSim.tick` and their poses published on ``tracking/hmd``,
``tracking/leash`` and ``tracking/robot`` (QoS 0, Unix timestamps); the car
obeys ``robot/drive`` (with the firmware's 250 ms watchdog); the participant
follows the redirection (``vr/redirection``, including resets), sees its dog
where the renderer draws it (``vr/dog``: it walks with it, round it and after
a distracting one, as in ``ahg sim``) and feels the leash, whose force is
computed here from the simulated hand and car (it is physics, not a message).
The participant stands still until ``state`` says a session runs;
``start_session`` asks for one on ``cmd/session``.

The command (``controller/commands/track_sim.py``) and the soak harness
(``controller/soak/harness.py``) drive it; it imports no runtime.
"""

from __future__ import annotations

import json
import logging
import math
import time
from typing import Any

from controller.core.companion import DISTRACT, FOLLOW
from controller.core.frames import Pose2, Transform2
from controller.core.leash import SLACK, LeashForce, leash_force
from controller.core.resets import ResetState
from controller.core.stages import ObjectState
from controller.core.step import Outputs
from controller.io.bus import Bus, BusMessage
from controller.io.payloads import Topics, encode_pose
from controller.sim.session import MAX_USERS, SessionConfig, SimWorld, start_poses

__all__ = ["DOG_MODES", "HAND_HEIGHT_M", "HMD_HEIGHT_M", "TrackSim", "decode_dog"]

log = logging.getLogger("ahg.track_sim")

HMD_HEIGHT_M = 1.7
HAND_HEIGHT_M = 1.0
DOG_MODES = frozenset({FOLLOW, DISTRACT})
"""The ``mode`` values of a ``vr/dog`` payload (docs/mqtt.md)."""


def _seen(
    T_VP: Transform2,
    reset: ResetState | None,
    leash: LeashForce,
    user_V: Pose2 | None,
    dog: ObjectState | None = None,
) -> Outputs:
    """The part of the controller's outputs the simulated bodies react to, as real
    :class:`Outputs` (the compiled ``SimWorld.sense`` reads its fields by position, so a
    shorter look-alike tuple fails there): the redirection, the reset, the leash and
    the dog (frame V, from ``vr/dog``)."""
    return Outputs(0.0, T_VP, None, user_V, 0.0, 0, math.nan, reset, None, (), dog=dog, leash=leash)


def decode_dog(body: dict[str, Any]) -> ObjectState | None:
    """A ``vr/dog`` payload (docs/mqtt.md) as the :class:`ObjectState` the participant
    sees (frame V; ``None`` for ``present: false``). A payload without a finite position,
    yaw or speed, with an unknown mode or an unreadable target or goal raises
    ``ValueError`` naming the field."""
    if not body.get("present"):
        return None
    try:
        x_m, y_m = (float(v) for v in body["position"][:2])
        yaw_rad = float(body["yaw_rad"])
        speed_mps = float(body["speed_mps"])
        mode = str(body["mode"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(
            f"vr/dog: position, yaw_rad, speed_mps or mode unreadable: {exc!r}"
        ) from None
    for name, value in (("position", x_m), ("position", y_m), ("yaw_rad", yaw_rad)):
        if not math.isfinite(value):
            raise ValueError(f"vr/dog: {name} must be finite, got {value!r}")
    if not (math.isfinite(speed_mps) and speed_mps >= 0.0):
        raise ValueError(f"vr/dog: speed_mps must be finite and >= 0, got {speed_mps!r}")
    if mode not in DOG_MODES:
        raise ValueError(f"vr/dog: mode must be one of {sorted(DOG_MODES)}, got {mode!r}")
    target, goal = body.get("target"), body.get("goal") or {}
    try:
        tx_m, ty_m = (float(target[0]), float(target[1])) if target else (x_m, y_m)
        goal_name, goal_kind = goal.get("name"), goal.get("kind")
    except (AttributeError, IndexError, TypeError, ValueError) as exc:
        raise ValueError(f"vr/dog: target or goal unreadable: {exc!r}") from None
    return ObjectState(x_m, y_m, yaw_rad, speed_mps, mode, 0.0, tx_m, ty_m, goal_name, goal_kind)


class TrackSim:
    """The simulated participant and car, talking to a controller through ``bus``.

    ``user``/``users``: this is user ``u<user>`` of ``users`` sharing the room
    (docs/mqtt.md, "Several users"): it stands where ``ahg sim --users`` puts that
    user, publishes its poses on ``ahg/<room>/u<user>/tracking/*`` and follows that
    user's ``vr/redirection`` and ``robot/drive`` (user 1 on today's topics).
    """

    def __init__(
        self,
        bus: Bus,
        room: str,
        config: SessionConfig,
        *,
        start_session: bool = False,
        participant: str = "sim",
        user: int = 1,
        users: int = 1,
    ) -> None:
        if not 1 <= user <= users <= MAX_USERS:
            raise ValueError(f"user {user} of {users}: expected 1 <= user <= users <= {MAX_USERS}")
        self.bus = bus
        self.room_topics = Topics(room)
        self.topics = self.room_topics if user == 1 else self.room_topics.for_user(f"u{user}")
        self.config = config
        if users == 1:
            self.world = SimWorld(config)
        else:
            from controller.core.room import load_room

            place = load_room(config.room)
            start = start_poses(place, users)[user - 1]
            self.world = SimWorld(config, room=place, start_P=start, user_index=user - 1)
        self.params = config.params
        self.start_session = start_session
        self.participant = participant
        self.T_VP = self.world.start_T_VP
        self.reset: ResetState | None = None
        self.dog: ObjectState | None = None
        self.leash = SLACK
        self.running = False
        self.session_acked = False
        self._last_request_s = -math.inf
        self._requests = 0
        self._last_s: float | None = None
        self.figures: dict[str, Any] = {
            "poses_published": 0,
            "redirections_received": 0,
            "redirections_while_running": 0,
            "drive_commands": 0,
            "drive_stops": 0,
            "states_received": 0,
            "acks": [],
            "robot_path_m": 0.0,
            "participant_path_m": 0.0,
            "session_seen_running": False,
            "resets_seen": 0,
            "dogs_received": 0,
        }
        t = self.topics
        bus.subscribe(t.redirection, self._on_redirection)
        bus.subscribe(t.dog, self._on_dog)
        bus.subscribe(t.robot_drive, self._on_drive)
        bus.subscribe(self.room_topics.state, self._on_state)
        bus.subscribe(self.room_topics.ack, self._on_ack, qos=1)

    # --- what the controller says ----------------------------------------------------
    def _on_redirection(self, message: BusMessage) -> None:
        body = json.loads(message.payload)
        self.figures["redirections_received"] += 1
        if self.running:
            self.figures["redirections_while_running"] += 1
        self.T_VP = Transform2(body["yaw_rad"], body["translation_m"][0], body["translation_m"][1])
        r = body.get("reset")
        if r is None:
            self.reset = None
        else:
            if self.reset is None:
                self.figures["resets_seen"] += 1
            self.reset = ResetState(
                r["kind"],
                0.0,
                r["target_yaw_rad"],
                r["direction"],
                r["required_rad"],
                r["progress_rad"],
                0.0,
                0.0,
                r["manual"],
            )

    def _on_dog(self, message: BusMessage) -> None:
        # A bad payload raises before anything changes: the last good dog stays (the bus
        # logs the error and counts it in its health).
        self.dog = decode_dog(json.loads(message.payload))
        self.figures["dogs_received"] += 1

    def _on_drive(self, message: BusMessage) -> None:
        body = json.loads(message.payload)
        robot = self.world.robot
        if robot is None:
            return
        if body.get("stop"):
            self.figures["drive_stops"] += 1
            robot.stop()
            robot.send(0.0, 0.0)  # a stop frame also feeds the watchdog, as on the firmware
        else:
            self.figures["drive_commands"] += 1
            robot.send(float(body["left_mps"]), float(body["right_mps"]))

    def _on_state(self, message: BusMessage) -> None:
        body = json.loads(message.payload)
        self.figures["states_received"] += 1
        self.running = bool(body["session"]["running"])
        if self.running:
            self.figures["session_seen_running"] = True

    def _on_ack(self, message: BusMessage) -> None:
        body = json.loads(message.payload)
        if str(body.get("id", "")).startswith("track-sim-"):
            self.figures["acks"].append(body)
            if body.get("ok") or "already running" in str(body.get("reason", "")):
                self.session_acked = True

    # --- one tick ------------------------------------------------------------------------
    def tick(self, now_s: float) -> None:
        dt = 0.0 if self._last_s is None else min(0.1, now_s - self._last_s)
        self._last_s = now_s
        if (
            self.start_session
            and not self.session_acked
            and not self.running
            and now_s - self._last_request_s > 1.0
        ):
            self._request_session(now_s)
        world = self.world
        user_V = None
        seen = _seen(self.T_VP, self.reset, self.leash, user_V, self.dog)
        before = world.participant.pose
        robot_before = world.robot.state if world.robot is not None else None
        sample = world.sense(dt, seen if self.running else None)
        hmd, hand, robot = sample.hmd, sample.leash, sample.robot
        assert hmd is not None
        p = self.params
        if hand is not None and world.robot is not None:
            state = world.robot.state
            self.leash = leash_force(
                hand.x_m,
                hand.y_m,
                state.x_m,
                state.y_m,
                p.leash_slack_m,
                p.leash_stiffness_n_per_m,
                p.leash_max_tension_n,
            )
        wall = time.time()
        t = self.topics
        self.bus.publish(t.tracking("hmd"), encode_pose(wall, hmd, HMD_HEIGHT_M), latest_only=True)
        if hand is not None:
            self.bus.publish(
                t.tracking("leash"), encode_pose(wall, hand, HAND_HEIGHT_M), latest_only=True
            )
        if robot is not None:
            self.bus.publish(t.tracking("robot"), encode_pose(wall, robot), latest_only=True)
        self.figures["poses_published"] += 1
        self.figures["participant_path_m"] += math.hypot(hmd.x_m - before.x_m, hmd.y_m - before.y_m)
        if robot_before is not None and world.robot is not None:
            s = world.robot.state
            self.figures["robot_path_m"] += math.hypot(
                s.x_m - robot_before.x_m, s.y_m - robot_before.y_m
            )
        if self.running:
            user_V = self.T_VP.apply_pose(hmd)
            world.observe(_seen(self.T_VP, self.reset, self.leash, user_V, self.dog))

    def _request_session(self, now_s: float) -> None:
        self._last_request_s = now_s
        self._requests += 1
        body = {
            "id": f"track-sim-{self._requests}",
            "action": "start",
            "participant": self.participant,
            "condition": self.config.params.condition,
            "who": "track-sim",
        }
        self.bus.publish(self.room_topics.command("session"), json.dumps(body).encode(), qos=1)

    def reached(self, targets: dict[str, float]) -> bool:
        """Every figure named in ``targets`` has reached its value (``ahg track-sim --until``)."""
        return all(float(self.figures[key]) >= value for key, value in targets.items())

    def summary(self) -> dict[str, Any]:
        out = dict(self.figures)
        out["robot_path_m"] = round(out["robot_path_m"], 3)
        out["participant_path_m"] = round(out["participant_path_m"], 3)
        out["bus"] = self.bus.health().as_dict()
        return out
