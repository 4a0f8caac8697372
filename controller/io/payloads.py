"""MQTT topics and payloads: names, JSON schemas, validators and encoders. No I/O.

Every topic lives under ``ahg/<room>/`` (see ``docs/mqtt.md`` for the full
reference with examples). Incoming payloads are UTF-8 JSON objects of at most
:data:`MAX_PAYLOAD_BYTES`; anything else is refused with a
:class:`PayloadError` that names the topic and the problem. Validators raise
nothing but :class:`PayloadError` whatever the bytes (the tests fuzz them).

Tracking poses (``tracking/hmd``, ``tracking/leash``, ``tracking/robot``)::

    {"t": 1718000000.123, "position": [x, y, z], "wxyz": [w, x, y, z]}

in frame ``P`` (the tracked room: metres, z up, the room file's origin);
``wxyz`` is the rotation from the body to ``P`` (viser's convention) and the
body's forward axis is its local +x, so the yaw the controller uses is the
heading of the rotated +x axis on the floor. ``t`` is the capture time in Unix
seconds on a clock synchronised with the controller's (NTP/chrony, or the
same host): a pose more than :data:`FUTURE_TOLERANCE_S` ahead of the
receiver's clock or older than :data:`MAX_AGE_S` is refused, and the age the
controller checks against ``tracking_timeout_s`` counts from ``t``.

Commands (``cmd/reset``, ``cmd/estop``, ``cmd/params``, ``cmd/session``) carry
an ``id`` (1-64 printable characters) that the answer on ``cmd/ack`` repeats.

Several users: a user's own topics (tracking, ``vr/*``, ``robot/drive``,
``cmd/reset``) are also under ``ahg/<room>/<user>/...`` (:meth:`Topics.for_user`);
the first user's (``u1``) keep their room-level names as well.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from controller.core.errors import InputError
from controller.core.frames import Pose2, yaw_from_wxyz
from controller.core.record_fields import payload_of, record_of
from controller.core.shared_view import ShownBody, TrackedUser, shown_to
from controller.io.strict_json import dumps

__all__ = [
    "COMMAND_KINDS",
    "FUTURE_TOLERANCE_S",
    "MAX_AGE_S",
    "MAX_PAYLOAD_BYTES",
    "TRACKED_BODIES",
    "CommandMessage",
    "PayloadError",
    "SharedViews",
    "Topics",
    "TrackedPose",
    "dumps",
    "encode_ack",
    "encode_dog",
    "encode_event",
    "encode_others",
    "encode_params",
    "encode_pose",
    "encode_redirection",
    "encode_state",
    "encode_status",
    "parse_command",
    "parse_json",
    "parse_pose",
    "topic_matches",
    "validate_room",
    "validate_user_id",
]

MAX_PAYLOAD_BYTES = 4096
"""Largest accepted incoming payload; a pose is ~100 bytes, a full params command ~2 KiB."""

FUTURE_TOLERANCE_S = 1.0
"""A pose stamped further than this ahead of the receiver's clock is refused (clock skew)."""

MAX_AGE_S = 10.0
"""A pose older than this is refused outright (a replay, a stuck clock)."""

MAX_ABS_POSITION_M = 1000.0
"""Tracked positions beyond this from the origin are refused (a unit or frame mix-up)."""

QUATERNION_NORM_TOLERANCE = 0.1
"""``wxyz`` must have a norm within 1 +/- this; it is normalised after the check."""

MAX_ID_CHARS = 64
TRACKED_BODIES = ("hmd", "leash", "robot")
COMMAND_KINDS = ("reset", "estop", "params", "session")

_ROOM_RE = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")
_USER_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_-]{0,31}$")
RESERVED_USER_IDS = frozenset(
    {"tracking", "cmd", "vr", "state", "events", "status", "params", "estop", "robot"}
)
"""Room-level topic names, which a user id (a topic level beside them) cannot be."""
_ID_RE = re.compile(r"^[\x21-\x7e]{1,64}$")


class PayloadError(InputError):
    """An incoming message was refused. ``topic`` and ``problem`` say where and what.

    ``command_id`` is the command's id when one could be read (so the refusal
    can still be acknowledged to its sender), else ``None``.
    """

    def __init__(self, topic: str, problem: str, command_id: str | None = None) -> None:
        super().__init__(f"{topic}: {problem}")
        self.topic = topic
        self.problem = problem
        self.command_id = command_id


def validate_room(room: str) -> str:
    """A room name usable as one topic level (letters, digits, ``_ . -``, 1-64)."""
    if not isinstance(room, str) or not _ROOM_RE.match(room):
        raise InputError(
            f"room name {room!r}: use 1-64 letters, digits, '_', '.' or '-' "
            "(it becomes a topic level: no '/', '+', '#' or spaces)"
        )
    return room


def validate_user_id(user_id: str) -> str:
    """A user id usable as a topic level beside the room's own (``u1``, ``alice``)."""
    if not isinstance(user_id, str) or not _USER_RE.match(user_id) or user_id in RESERVED_USER_IDS:
        raise InputError(
            f"user id {user_id!r}: use 1-32 letters, digits, '_' or '-', starting with a "
            f"letter, and none of {sorted(RESERVED_USER_IDS)} (it becomes a topic level)"
        )
    return user_id


@dataclass(frozen=True, slots=True)
class Topics:
    """The topic names of one room (``ahg/<room>/...``), or of one of its users
    (``ahg/<room>/<user>/...``: tracking, ``vr/*``, ``robot/drive``, ``cmd/reset``)."""

    room: str
    user: str | None = None

    def __post_init__(self) -> None:
        validate_room(self.room)
        if self.user is not None:
            validate_user_id(self.user)

    @property
    def prefix(self) -> str:
        if self.user is not None:
            return f"ahg/{self.room}/{self.user}/"
        return f"ahg/{self.room}/"

    def for_user(self, user: str) -> Topics:
        """The topics of ``user`` in this room."""
        return Topics(self.room, user)

    @property
    def users_tracking_all(self) -> str:
        """Every user's tracking: ``ahg/<room>/+/tracking/+``."""
        return f"ahg/{self.room}/+/tracking/+"

    @property
    def users_commands_all(self) -> str:
        """Every user's commands: ``ahg/<room>/+/cmd/+``."""
        return f"ahg/{self.room}/+/cmd/+"

    def user_of(self, topic: str) -> str | None:
        """The user level of a per-user topic of this room (``u2``), else ``None``."""
        head = f"ahg/{self.room}/"
        if not topic.startswith(head):
            return None
        parts = topic[len(head) :].split("/")
        return parts[0] if len(parts) == 3 and parts[1] in ("tracking", "cmd") else None

    def tracking(self, body: str) -> str:
        return f"{self.prefix}tracking/{body}"

    def command(self, kind: str) -> str:
        return f"{self.prefix}cmd/{kind}"

    @property
    def tracking_all(self) -> str:
        return f"{self.prefix}tracking/+"

    @property
    def commands_all(self) -> str:
        return f"{self.prefix}cmd/+"

    @property
    def ack(self) -> str:
        return f"{self.prefix}cmd/ack"

    @property
    def redirection(self) -> str:
        return f"{self.prefix}vr/redirection"

    @property
    def dog(self) -> str:
        return f"{self.prefix}vr/dog"

    @property
    def others(self) -> str:
        return f"{self.prefix}vr/others"

    @property
    def state(self) -> str:
        return f"{self.prefix}state"

    @property
    def events(self) -> str:
        return f"{self.prefix}events"

    @property
    def status(self) -> str:
        return f"{self.prefix}status"

    @property
    def robot_drive(self) -> str:
        return f"{self.prefix}robot/drive"

    @property
    def params(self) -> str:
        """Retained: the parameters in force (published on connect and on every change)."""
        return f"{self.prefix}params"

    def relative(self, topic: str) -> str:
        """``topic`` without the room prefix (``tracking/hmd``), or the topic itself."""
        return topic[len(self.prefix) :] if topic.startswith(self.prefix) else topic


def topic_matches(pattern: str, topic: str) -> bool:
    """MQTT topic filter matching (``+`` one level, ``#`` the rest, at the end)."""
    p = pattern.split("/")
    t = topic.split("/")
    for i, level in enumerate(p):
        if level == "#":
            return i == len(p) - 1
        if i >= len(t):
            return False
        if level not in ("+", t[i]):
            return False
    return len(p) == len(t)


# --- decoding ------------------------------------------------------------------------


def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} is not valid JSON")


def parse_json(topic: str, payload: bytes) -> dict[str, Any]:
    """A JSON object from ``payload``; size, encoding and syntax checked."""
    if not isinstance(payload, bytes | bytearray):
        raise PayloadError(topic, f"payload must be bytes, got {type(payload).__name__}")
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise PayloadError(
            topic, f"payload of {len(payload)} bytes exceeds the {MAX_PAYLOAD_BYTES}-byte limit"
        )
    if not payload:
        raise PayloadError(topic, "empty payload; expected a JSON object")
    try:
        text = bytes(payload).decode("utf-8")
    except UnicodeDecodeError as exc:
        raise PayloadError(
            topic, f"payload is not UTF-8 ({exc.reason} at byte {exc.start})"
        ) from None
    try:
        value = json.loads(text, parse_constant=_reject_constant)
    except RecursionError:
        raise PayloadError(topic, "JSON nested too deeply") from None
    except ValueError as exc:
        raise PayloadError(topic, f"invalid JSON: {exc}") from None
    if not isinstance(value, dict):
        raise PayloadError(topic, f"expected a JSON object, got {_json_type(value)}")
    return value


def _json_type(value: object) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, int | float):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, list):
        return "an array"
    return "an object"


def _check_keys(
    topic: str,
    obj: Mapping[str, Any],
    required: tuple[str, ...],
    optional: tuple[str, ...],
    command_id: str | None = None,
) -> None:
    missing = [k for k in required if k not in obj]
    if missing:
        raise PayloadError(
            topic,
            f"missing {', '.join(repr(k) for k in missing)}; expected "
            f"keys {list(required)}" + (f" and optionally {list(optional)}" if optional else ""),
            command_id,
        )
    unknown = [k for k in obj if k not in required and k not in optional]
    if unknown:
        raise PayloadError(
            topic,
            f"unknown key{'s' if len(unknown) > 1 else ''} "
            f"{', '.join(repr(k)[:40] for k in unknown[:5])}; allowed: "
            f"{list(required + optional)}",
            command_id,
        )


def _number(topic: str, name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise PayloadError(topic, f"{name} must be a number, got {_json_type(value)}")
    try:
        number = float(value)
    except OverflowError:
        raise PayloadError(topic, f"{name} is too large") from None
    if not math.isfinite(number):
        raise PayloadError(topic, f"{name} must be finite, got {value!r}")
    return number


def _vector(topic: str, name: str, value: object, n: int) -> tuple[float, ...]:
    if not isinstance(value, list) or len(value) != n:
        got = f"{len(value)} elements" if isinstance(value, list) else _json_type(value)
        raise PayloadError(topic, f"{name} must be an array of {n} numbers, got {got}")
    return tuple(_number(topic, f"{name}[{i}]", v) for i, v in enumerate(value))


@dataclass(frozen=True, slots=True)
class TrackedPose:
    """A validated tracking pose in frame P.

    ``t_unix_s`` capture time (Unix s); ``position_m`` (x, y, z) in metres;
    ``wxyz`` the unit quaternion (body -> P), normalised.
    """

    t_unix_s: float
    position_m: tuple[float, float, float]
    wxyz: tuple[float, float, float, float]

    def pose2(self) -> Pose2:
        """The floor-projected pose the controller uses (x, y and yaw of local +x)."""
        w, x, y, z = self.wxyz
        return Pose2(self.position_m[0], self.position_m[1], yaw_from_wxyz(w, x, y, z))


def parse_pose(topic: str, payload: bytes, now_unix_s: float) -> TrackedPose:
    """Validate a ``tracking/*`` payload against the receiver's clock ``now_unix_s``."""
    obj = parse_json(topic, payload)
    _check_keys(topic, obj, ("t", "position", "wxyz"), ())
    t = _number(topic, "t", obj["t"])
    if t > now_unix_s + FUTURE_TOLERANCE_S:
        raise PayloadError(
            topic,
            f"t is {t - now_unix_s:.3f} s in the future of the "
            f"receiver's clock (more than {FUTURE_TOLERANCE_S:g} s: "
            "are the clocks synchronised, and is t in Unix seconds?)",
        )
    if t < now_unix_s - MAX_AGE_S:
        raise PayloadError(
            topic,
            f"t is {now_unix_s - t:.3f} s old (more than "
            f"{MAX_AGE_S:g} s: a replay or a clock not in Unix seconds?)",
        )
    position = _vector(topic, "position", obj["position"], 3)
    for i, v in enumerate(position):
        if abs(v) > MAX_ABS_POSITION_M:
            raise PayloadError(
                topic,
                f"position[{i}] = {v:g} m is beyond {MAX_ABS_POSITION_M:g} m (metres in frame P?)",
            )
    q = _vector(topic, "wxyz", obj["wxyz"], 4)
    norm = math.sqrt(sum(c * c for c in q))
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        raise PayloadError(topic, f"wxyz must be a unit quaternion (w, x, y, z), norm {norm:.3g}")
    w, x, y, z = (c / norm for c in q)
    return TrackedPose(t, (position[0], position[1], position[2]), (w, x, y, z))


@dataclass(frozen=True, slots=True)
class CommandMessage:
    """A validated command: ``kind`` from the topic, its ``id``, the controller ``payload``."""

    kind: str
    id: str
    payload: Mapping[str, Any]
    who: str = "mqtt"


_COMMAND_KEYS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "reset": (("id",), ("who",)),
    "estop": (("id",), ("engage", "who")),
    "params": (("id", "params"), ("who",)),
    "session": (("id", "action"), ("participant", "participants", "condition", "who")),
}


def parse_command(topic: str, kind: str, payload: bytes, retained: bool = False) -> CommandMessage:
    """Validate a ``cmd/<kind>`` payload (shape only; the controller judges the values)."""
    obj = parse_json(topic, payload)
    raw_id = obj.get("id")
    command_id = raw_id if isinstance(raw_id, str) and _ID_RE.match(raw_id) else None
    if retained:
        raise PayloadError(
            topic,
            "retained commands are refused (they would replay on every "
            "reconnect); publish without retain and clear the retained "
            "message with an empty retained publish",
            command_id,
        )
    if kind not in _COMMAND_KEYS:
        raise PayloadError(
            topic, f"unknown command {kind!r}; expected one of {list(COMMAND_KINDS)}", command_id
        )
    if "id" in obj and command_id is None:
        raise PayloadError(
            topic, f"id must be a string of 1-{MAX_ID_CHARS} printable characters without spaces"
        )
    required, optional = _COMMAND_KEYS[kind]
    _check_keys(topic, obj, required, optional, command_id)
    assert command_id is not None
    who = obj.get("who", "mqtt")
    if not isinstance(who, str) or not 0 < len(who) <= MAX_ID_CHARS:
        raise PayloadError(
            topic, f"who must be a string of 1-{MAX_ID_CHARS} characters", command_id
        )
    body: dict[str, Any]
    if kind == "reset":
        body = {}
    elif kind == "estop":
        engage = obj.get("engage", True)
        if not isinstance(engage, bool):
            raise PayloadError(
                topic, f"engage must be true or false, got {_json_type(engage)}", command_id
            )
        body = {"engage": engage}
    elif kind == "params":
        changes = obj["params"]
        if not isinstance(changes, dict) or not changes:
            raise PayloadError(
                topic, "params must be a non-empty object of {parameter name: value}", command_id
            )
        body = dict(changes)
    else:
        action = obj["action"]
        if action not in ("start", "stop"):
            raise PayloadError(
                topic, f"action must be 'start' or 'stop', got {action!r:.40}", command_id
            )
        body = {
            k: obj[k] for k in ("action", "participant", "participants", "condition") if k in obj
        }
    return CommandMessage(kind, command_id, body, who)


# --- encoding ------------------------------------------------------------------------


def encode_pose(t_unix_s: float, pose: Pose2, z_m: float = 0.0) -> bytes:
    """A ``tracking/*`` payload for a floor pose (what ``ahg track-sim`` publishes)."""
    half = 0.5 * pose.yaw_rad
    return dumps(
        {
            "t": round(t_unix_s, 6),
            "position": [pose.x_m, pose.y_m, z_m],
            "wxyz": [math.cos(half), 0.0, 0.0, math.sin(half)],
        }
    )


def encode_redirection(out: Any, t_unix_s: float) -> bytes:
    """``vr/redirection``: T_VP (physical -> virtual) as yaw + translation and a 4x4 matrix.

    ``reset`` is null or the active reset: the physical heading to turn to
    (``target_yaw_rad``, frame P) and the turn direction (+1 left, -1 right),
    so the renderer can show its turn prompt. Its members are declared in
    :data:`controller.core.record_fields.PAYLOAD_FIELDS`.
    """
    return dumps(payload_of("vr/redirection", out, t_unix_s))


def encode_dog(out: Any, t_unix_s: float) -> bytes:
    """``vr/dog``: the dog's pose in frame V and its mode (``present: false`` and nothing
    else when there is no dog); declared in
    :data:`~controller.core.record_fields.PAYLOAD_FIELDS`."""
    return dumps(payload_of("vr/dog", out, t_unix_s))


def encode_others(shown: tuple[ShownBody, ...], t_unix_s: float) -> bytes:
    """``vr/others``: what one user is shown of the others (:class:`SharedViews`), each
    body in that user's frame V; declared in
    :data:`~controller.core.record_fields.PAYLOAD_FIELDS`."""
    return dumps(payload_of("vr/others", shown, t_unix_s))


class SharedViews:
    """What each user of a snapshot is shown of the others, once per snapshot.

    :func:`controller.core.shared_view.shown_to` over the snapshot's users: a
    user's head where their tracking puts it and their robot's tracked pose
    (neither while stale, ``tracking_timeout_s``: nothing is drawn where nobody
    knows the body is), each through the viewer's own ``T_VP``. Velocities (m/s, P)
    are the change of each tracked position between the last two snapshots
    this object was given (one per consumer: the bridge, the page server).
    Not thread-safe: one caller thread.
    """

    def __init__(self) -> None:
        self._snap: Any = None
        self._views: dict[str, tuple[ShownBody, ...]] = {}
        self._last: dict[tuple[str, str], tuple[float, float, float]] = {}

    def _velocity(
        self, key: tuple[str, str], t_s: float, pose: Pose2 | None
    ) -> tuple[float, float]:
        if pose is None:
            self._last.pop(key, None)
            return 0.0, 0.0
        last = self._last.get(key)
        self._last[key] = (t_s, pose.x_m, pose.y_m)
        if last is None or t_s <= last[0]:
            return 0.0, 0.0
        dt_s = t_s - last[0]
        return (pose.x_m - last[1]) / dt_s, (pose.y_m - last[2]) / dt_s

    def of(self, snapshot: Any) -> dict[str, tuple[ShownBody, ...]]:
        """User id -> what that user is shown (empty without outputs or other users)."""
        if snapshot is self._snap:
            return self._views
        timeout_s = snapshot.params.tracking_timeout_s
        tracked = []
        for u in snapshot.users:
            hmd = u.tracking.hmd if u.tracking_ok else None
            robot = u.tracking.robot if u.tracking.robot_age_s <= timeout_s else None
            vx, vy = self._velocity((u.user_id, "hmd"), snapshot.t_s, hmd)
            rvx, rvy = self._velocity((u.user_id, "robot"), snapshot.t_s, robot)
            tracked.append(TrackedUser(u.user_id, hmd, vx, vy, robot, rvx, rvy))
        self._views = {
            u.user_id: () if u.outputs is None else shown_to(u.user_id, u.outputs.T_VP, tracked)
            for u in snapshot.users
        }
        self._snap = snapshot
        return self._views


def _pose_dict(pose: Pose2 | None) -> dict[str, float] | None:
    if pose is None:
        return None
    return {"x_m": pose.x_m, "y_m": pose.y_m, "yaw_rad": pose.yaw_rad}


def _tracking_dict(tr: Any, ok: bool) -> dict[str, Any]:
    return {
        "ok": ok,
        "hmd": _pose_dict(tr.hmd),
        "leash": _pose_dict(tr.leash),
        "robot": _pose_dict(tr.robot),
        "hmd_age_s": tr.hmd_age_s,
        "leash_age_s": tr.leash_age_s,
        "robot_age_s": tr.robot_age_s,
    }


def _link_dict(link: Any) -> dict[str, Any] | None:
    if link is None:
        return None
    return {
        "connected": link.connected,
        "last_status_age_s": link.last_status_age_s,
        "crc_errors": link.crc_errors,
        "reconnects": link.reconnects,
        "watchdog_tripped": link.watchdog_tripped,
        "detail": link.detail,
    }


def _outputs_dict(out: Any) -> dict[str, Any]:
    """``state.outputs``, as declared in :data:`~controller.core.record_fields.PAYLOAD_FIELDS`."""
    return payload_of("outputs", out)


def encode_state(
    snapshot: Any,
    t_unix_s: float,
    bus: Mapping[str, Any],
    extra: Mapping[str, Any] | None = None,
) -> bytes:
    """``state``: the controller snapshot (session, e-stop, tracking, robot, loop, counters).

    ``outputs`` also carries what a console draws (``T_VP``, the dog, the planned
    arc), so a console needs no other topic; ``extra`` adds top-level keys
    (``questionnaire``: where the console's form stores scores). ``tracking``,
    ``robot`` and ``outputs`` are the first user's; with several users ``users``
    lists every user's (``{"user", "participant", "bips", "tracking", "robot",
    "outputs", "record"}``, the first included). ``record`` is the tick's declared fields by name
    (:mod:`controller.core.record_fields`, the recording's columns)."""
    out = snapshot.outputs
    session = snapshot.session
    body: dict[str, Any] = {
        "t": round(t_unix_s, 6),
        "session": {
            "running": session.running,
            "participant": session.participant,
            "condition": session.condition,
            "elapsed_s": session.elapsed_s,
            "bips": session.bips,
            "completed": session.completed,
            "number": session.number,
        },
        "estop": snapshot.estop,
        "tracking": _tracking_dict(snapshot.tracking, snapshot.tracking_ok),
        "robot": _link_dict(snapshot.link),
        "loop": snapshot.loop,
        "counters": snapshot.counters,
        "metrics": dict(getattr(snapshot, "metrics", {})),
        "event_seq": snapshot.event_seq,
        "mqtt": dict(bus),
    }
    if out is not None:
        body["outputs"] = _outputs_dict(out)
    inputs = getattr(snapshot, "inputs", None)
    dt_s = getattr(snapshot, "dt_s", 0.0)
    if out is not None and inputs is not None:
        body["record"] = record_of(inputs, out, dt_s)
    users = getattr(snapshot, "users", ())
    if len(users) > 1:  # one user: the top level says it all (a third of the bytes)
        listed = []
        for k, user in enumerate(users):
            first = k == 0 and user.outputs is out  # the top-level dicts, not built twice
            listed.append(
                {
                    "user": user.user_id,
                    "participant": user.participant,
                    "bips": user.bips,
                    "tracking": body["tracking"]
                    if first
                    else _tracking_dict(user.tracking, user.tracking_ok),
                    "robot": body["robot"] if first else _link_dict(user.link),
                    "outputs": body.get("outputs")
                    if first
                    else (None if user.outputs is None else _outputs_dict(user.outputs)),
                    "record": body.get("record")
                    if first
                    else (
                        None
                        if user.outputs is None or user.inputs is None
                        else record_of(user.inputs, user.outputs, dt_s)
                    ),
                }
            )
        body["users"] = listed
    if extra:
        body.update(extra)
    return dumps(body)


def encode_params(params: Mapping[str, Any], t_unix_s: float) -> bytes:
    """``params`` (retained): every parameter by name (``controller/core/params.py``)."""
    return dumps({"t": round(t_unix_s, 6), "params": dict(params)})


def encode_event(seq: int, event: Any, t_unix_s: float) -> bytes:
    """``events``: one controller event with its sequence number (gaps mean losses)."""
    return dumps({"seq": seq, "t": round(t_unix_s, 6), **event.as_dict()})


def encode_status(state: str, t_unix_s: float | None = None, **extra: Any) -> bytes:
    """``status`` (retained): ``online`` or ``offline``; the Last Will is ``offline``."""
    body: dict[str, Any] = {"status": state}
    if t_unix_s is not None:
        body["t"] = round(t_unix_s, 6)
    body.update(extra)
    return dumps(body)


def encode_ack(result: Mapping[str, Any], t_unix_s: float) -> bytes:
    """``cmd/ack``: the controller's answer ``{"id", "kind", "ok", "reason"?, ...}``."""
    return dumps({**result, "t": round(t_unix_s, 6)})
