"""MQTT payload validators and encoders: every malformed kind, and fuzzing."""

import contextlib
import json
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.core.errors import InputError
from controller.core.frames import Pose2, Transform2, wxyz_from_yaw
from controller.io.payloads import (
    MAX_PAYLOAD_BYTES,
    PayloadError,
    Topics,
    dumps,
    encode_pose,
    encode_redirection,
    parse_command,
    parse_json,
    parse_pose,
    topic_matches,
    validate_room,
)

NOW = 1_700_000_000.0
T = "ahg/lab/tracking/hmd"
C = "ahg/lab/cmd/params"


def pose_bytes(**over):
    body = {"t": NOW - 0.01, "position": [1.0, 2.0, 1.7], "wxyz": [1.0, 0.0, 0.0, 0.0]}
    body.update(over)
    return json.dumps(body).encode()


def test_valid_pose_is_floor_projected():
    w, x, y, z = wxyz_from_yaw(0.7)
    pose = parse_pose(T, pose_bytes(wxyz=[w, x, y, z]), NOW)
    assert pose.position_m == (1.0, 2.0, 1.7)
    p2 = pose.pose2()
    assert (p2.x_m, p2.y_m) == (1.0, 2.0)
    assert p2.yaw_rad == pytest.approx(0.7)


def test_quaternion_is_normalised():
    pose = parse_pose(T, pose_bytes(wxyz=[1.05, 0, 0, 0]), NOW)
    assert pose.wxyz[0] == pytest.approx(1.0)


def test_encode_pose_round_trips():
    raw = encode_pose(NOW, Pose2(0.5, -1.0, 2.0), z_m=1.6)
    p2 = parse_pose(T, raw, NOW).pose2()
    assert p2._values() == pytest.approx((0.5, -1.0, 2.0))


@pytest.mark.parametrize(
    ("payload", "problem"),
    [
        (b"", "empty payload"),
        (b"\xff\xfe", "not UTF-8"),
        (b"{", "invalid JSON"),
        (b"[1, 2]", "expected a JSON object, got an array"),
        (b"42", "got a number"),
        (b'"x"', "got a string"),
        (b"null", "got null"),
        (b'{"t": NaN, "position": [0,0,0], "wxyz": [1,0,0,0]}', "NaN is not valid JSON"),
        (b'{"t": Infinity, "position": [0,0,0], "wxyz": [1,0,0,0]}', "Infinity"),
        (pose_bytes(t="now"), "t must be a number, got a string"),
        (pose_bytes(t=True), "t must be a number, got a boolean"),
        (pose_bytes(t=NOW + 5), "in the future"),
        (pose_bytes(t=NOW - 60), "s old"),
        (pose_bytes(t=0.5), "s old"),
        (pose_bytes(position=[0, 0]), "position must be an array of 3 numbers, got 2 elements"),
        (pose_bytes(position={"x": 0}), "position must be an array of 3 numbers, got an object"),
        (pose_bytes(position=[0, "a", 0]), "position[1] must be a number"),
        (
            b'{"t": 1699999999.9, "position": [0, 0, 1e999], "wxyz": [1, 0, 0, 0]}',
            "position[2] must be finite",
        ),
        (pose_bytes(position=[5000, 0, 0]), "beyond"),
        (pose_bytes(wxyz=[0, 0, 0, 0]), "unit quaternion"),
        (pose_bytes(wxyz=[2, 0, 0, 0]), "unit quaternion"),
        (pose_bytes(wxyz=[1, 0, 0]), "wxyz must be an array of 4 numbers"),
        (pose_bytes(wxyz=None), "got null"),
        (pose_bytes(extra=1), "unknown key 'extra'"),
        (json.dumps({"t": NOW, "wxyz": [1, 0, 0, 0]}).encode(), "missing 'position'"),
        (b'{"t": 1' + b" " * MAX_PAYLOAD_BYTES + b"}", "exceeds the 4096-byte limit"),
        (b"[" * 3000 + b"]" * 3000, "exceeds"),
        (b'{"t": 1' + b"0" * 400 + b', "position": [0,0,0], "wxyz": [1,0,0,0]}', "t is too large"),
        (b"[" * 2000 + b"]" * 2000, "nested too deeply"),
    ],
)
def test_malformed_poses_name_topic_and_problem(payload, problem):
    """Each kind of bad pose is refused with the topic and a specific problem."""
    with pytest.raises(PayloadError) as info:
        parse_pose(T, payload, NOW)
    assert info.value.topic == T
    assert problem in info.value.problem
    assert str(info.value).startswith(T + ": ")
    assert isinstance(info.value, InputError)


def cmd(**body):
    return json.dumps(body).encode()


def test_commands_parse():
    msg = parse_command(C, "params", cmd(id="p1", params={"curvature_radius_m": 9}))
    assert (msg.kind, msg.id, dict(msg.payload), msg.who) == (
        "params",
        "p1",
        {"curvature_radius_m": 9},
        "mqtt",
    )
    assert parse_command(C, "estop", cmd(id="e")).payload == {"engage": True}
    assert parse_command(C, "estop", cmd(id="e", engage=False)).payload == {"engage": False}
    assert parse_command(C, "reset", cmd(id="r", who="op1")).who == "op1"
    msg = parse_command(
        C, "session", cmd(id="s", action="start", participant="p01", condition="none")
    )
    assert dict(msg.payload) == {"action": "start", "participant": "p01", "condition": "none"}


@pytest.mark.parametrize(
    ("kind", "payload", "problem", "command_id"),
    [
        ("params", cmd(params={"a": 1}), "missing 'id'", None),
        ("params", cmd(id="", params={"a": 1}), "id must be a string", None),
        ("params", cmd(id="a b", params={"a": 1}), "id must be a string", None),
        ("params", cmd(id=7, params={"a": 1}), "id must be a string", None),
        ("params", cmd(id="x" * 65, params={"a": 1}), "id must be a string", None),
        ("params", cmd(id="p"), "missing 'params'", "p"),
        ("params", cmd(id="p", params={}), "non-empty object", "p"),
        ("params", cmd(id="p", params=[1]), "non-empty object", "p"),
        ("estop", cmd(id="e", engage="yes"), "engage must be true or false", "e"),
        ("estop", cmd(id="e", enage=True), "unknown key 'enage'", "e"),
        ("session", cmd(id="s", action="pause"), "action must be 'start' or 'stop'", "s"),
        ("session", cmd(id="s"), "missing 'action'", "s"),
        ("reset", cmd(id="r", who=""), "who must be", "r"),
        ("reset", cmd(id="r", who=3), "who must be", "r"),
        ("dance", cmd(id="d"), "unknown command 'dance'", "d"),
        ("reset", b"{}", "missing 'id'", None),
        ("reset", b"reset", "invalid JSON", None),
    ],
)
def test_malformed_commands(kind, payload, problem, command_id):
    topic = f"ahg/lab/cmd/{kind}"
    with pytest.raises(PayloadError) as info:
        parse_command(topic, kind, payload)
    assert info.value.topic == topic
    assert problem in info.value.problem
    assert info.value.command_id == command_id


def test_retained_commands_are_refused():
    with pytest.raises(PayloadError, match="retained commands are refused") as info:
        parse_command(C, "estop", cmd(id="e"), retained=True)
    assert info.value.command_id == "e"


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=600))
def test_fuzz_bytes_never_raise_anything_else(raw):
    for parse in (
        lambda: parse_pose(T, raw, NOW),
        lambda: parse_command(C, "params", raw),
        lambda: parse_command(C, "session", raw),
    ):
        with contextlib.suppress(PayloadError):
            parse()


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=10),
    lambda inner: (
        st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=8), inner, max_size=5)
    ),
    max_leaves=20,
)
pose_like = st.fixed_dictionaries(
    {},
    optional={
        "t": st.one_of(st.floats(NOW - 20, NOW + 5), json_values),
        "position": st.one_of(st.lists(st.floats(), min_size=3, max_size=3), json_values),
        "wxyz": st.one_of(st.lists(st.floats(-2, 2), min_size=4, max_size=4), json_values),
        "extra": json_values,
    },
)


@settings(max_examples=400, deadline=None)
@given(pose_like)
def test_fuzz_structured_poses(body):
    raw = json.dumps(body).encode()
    try:
        pose = parse_pose(T, raw, NOW)
    except PayloadError as exc:
        assert exc.topic == T
        assert exc.problem
        return
    assert all(math.isfinite(v) for v in pose.position_m + pose.wxyz)
    assert abs(math.hypot(*pose.wxyz) - 1.0) < 1e-9


command_like = st.fixed_dictionaries(
    {},
    optional={
        "id": st.one_of(st.text(max_size=70), json_values),
        "params": json_values,
        "engage": json_values,
        "action": json_values,
        "participant": json_values,
        "who": json_values,
        "junk": json_values,
    },
)


@settings(max_examples=400, deadline=None)
@given(st.sampled_from(["reset", "estop", "params", "session", "ack", "x"]), command_like)
def test_fuzz_structured_commands(kind, body):
    topic = f"ahg/lab/cmd/{kind}"
    try:
        msg = parse_command(topic, kind, json.dumps(body).encode())
    except PayloadError as exc:
        assert exc.topic == topic
        assert exc.problem
        return
    assert msg.kind == kind
    assert msg.id == body["id"]


def test_topics_and_rooms():
    topics = Topics("lab-1")
    assert topics.tracking("hmd") == "ahg/lab-1/tracking/hmd"
    assert topics.ack == "ahg/lab-1/cmd/ack"
    assert topics.relative("ahg/lab-1/vr/dog") == "vr/dog"
    for bad in ("", "a/b", "a+", "#", "a b", "x" * 65):
        with pytest.raises(InputError, match="room name"):
            validate_room(bad)


@pytest.mark.parametrize(
    ("pattern", "topic", "expected"),
    [
        ("a/b", "a/b", True),
        ("a/+", "a/b", True),
        ("a/+", "a/b/c", False),
        ("a/#", "a/b/c", True),
        ("a/#", "a", True),
        ("#", "x/y", True),
        ("a/b", "a/c", False),
        ("a/+/c", "a/b/c", True),
        ("a/b/c", "a/b", False),
    ],
)
def test_topic_matches(pattern, topic, expected):
    assert topic_matches(pattern, topic) is expected


def test_dumps_is_strict_json():
    assert json.loads(dumps({"a": math.nan, "b": (1.0, math.inf)})) == {"a": None, "b": [1.0, None]}


def test_redirection_matrix_matches_transform():
    from controller.core.resets import ResetState

    class Out:
        T_VP = Transform2(0.3, 1.0, -2.0)
        reset = ResetState("freeze-turn", 1.0, 2.0, 1.0, 3.0, 0.5, 0.0, 0.0, False)
        injected_rad = 0.001

    body = json.loads(encode_redirection(Out, NOW))
    assert body["yaw_rad"] == 0.3
    assert body["translation_m"] == [1.0, -2.0, 0.0]
    m = body["matrix"]
    x, y = Out.T_VP.apply(0.5, 0.25)
    assert m[0][0] * 0.5 + m[0][1] * 0.25 + m[0][3] == pytest.approx(x)
    assert m[1][0] * 0.5 + m[1][1] * 0.25 + m[1][3] == pytest.approx(y)
    assert body["reset"]["target_yaw_rad"] == 2.0


def test_parse_json_refuses_non_bytes():
    with pytest.raises(PayloadError, match="payload must be bytes"):
        parse_json(T, "text")  # type: ignore[arg-type]


def test_event_kind_is_not_masked_by_its_data():
    from controller.core.events import Event
    from controller.io.payloads import encode_event

    body = json.loads(
        encode_event(7, Event("command", 1.5, {"command": "params", "ok": True}), NOW)
    )
    assert body == {
        "seq": 7,
        "t": NOW,
        "kind": "command",
        "command": "params",
        "ok": True,
        "t_s": 1.5,
    }
    # A stray "kind" in the data never masks the event's own.
    body = json.loads(encode_event(8, Event("command", 1.5, {"kind": "params"}), NOW))
    assert body["kind"] == "command"
