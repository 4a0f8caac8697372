"""The participant page's server without a browser: HTTP routes, the WebSocket messages,
refusals, the tracking it feeds, ``--tracking xr`` on the MQTT bridge, the certificate."""

from __future__ import annotations

import json
import math
import ssl
import time
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any

import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from controller.benches.xr import LiveXrRig
from controller.core.frames import Pose2
from controller.io.bus import InProcessBus
from controller.io.payloads import encode_pose
from tests.waiting import DEADLINE_S


def ws_url(rig: LiveXrRig, user: str = "u1") -> str:
    return rig.url.replace("http", "ws", 1) + f"ws?user={user}"


def recv_type(ws: Any, kind: str) -> dict[str, Any]:
    """The next message of ``type`` kind (frames keep arriving in between; blocking reads)."""
    deadline = time.monotonic() + DEADLINE_S
    while time.monotonic() < deadline:
        msg = json.loads(ws.recv(timeout=DEADLINE_S))
        if msg["type"] == kind:
            return msg  # type: ignore[no-any-return]
    raise AssertionError(f"no {kind!r} message within {DEADLINE_S} s")


def handled(ws: Any) -> None:
    """Return once the server has handled every message sent on ``ws`` so far: it handles
    a connection's messages in order, so the answer to a ``sync`` sent after them is the
    barrier (no polling of its counters)."""
    ws.send(json.dumps({"type": "sync", "c": -1.0}))
    assert recv_type(ws, "sync")["c"] == -1.0


def pose_message(**bodies: Pose2) -> str:
    now = time.time()
    return json.dumps(
        {
            "type": "pose",
            "poses": {k: json.loads(encode_pose(now, p, 1.6)) for k, p in bodies.items()},
        }
    )


def test_http_routes(still_rig: LiveXrRig) -> None:
    with urllib.request.urlopen(still_rig.url) as r:
        assert r.headers["Content-Type"].startswith("text/html")
        assert b"app.js" in r.read()
    with urllib.request.urlopen(still_rig.url + "city.glb") as r:
        assert r.read(4) == b"glTF"
    with urllib.request.urlopen(still_rig.url + "vendor/three/three.module.js") as r:
        assert r.headers["Content-Type"].startswith("text/javascript")
    for bad in ("nothing.js", "..%2F__init__.py", "vendor/../../tls.py"):
        with pytest.raises(urllib.error.HTTPError) as err:
            urllib.request.urlopen(still_rig.url + bad)
        assert err.value.code == 404


def test_hello_and_frames(still_rig: LiveXrRig) -> None:
    still_rig.source.offer("hmd", Pose2(0.3, -0.2, 1.0), time.time())
    still_rig.controller.tick(time.monotonic())
    with connect(ws_url(still_rig)) as ws:
        hello = recv_type(ws, "hello")
        assert hello["user"] == "u1"
        assert hello["tracking"] == "xr"
        assert hello["room"]["name"] == "lab-4x4"
        assert hello["room"]["boundary"][0] == [-2.0, -2.0]
        assert hello["task"]["goal"] == [80.0, 80.0]
        assert hello["questionnaire"]["presence_items"] == 6
        assert len(hello["questionnaire"]["ssq_items"]) == 16
        frame = recv_type(ws, "frame")
        assert frame["t_s"] == still_rig.controller.snapshot().t_s
        assert frame["hmd"]["position"][:2] == pytest.approx([0.3, -0.2])
        assert frame["redirection"]["matrix"][3] == [0.0, 0.0, 0.0, 1.0]
        before = time.time()
        ws.send(json.dumps({"type": "sync", "c": 12.5}))
        sync = recv_type(ws, "sync")
        after = time.time()
        assert sync["c"] == 12.5
        assert before <= sync["s"] <= after  # the controller's clock, read while we waited


def test_poses_feed_the_tracking_source(still_rig: LiveXrRig) -> None:
    with connect(ws_url(still_rig)) as ws:
        recv_type(ws, "hello")
        sent = time.monotonic()  # before the pose is stamped
        ws.send(pose_message(hmd=Pose2(1.0, 0.5, 0.3), right=Pose2(0.7, 0.4, 0.0)))
        handled(ws)
    now = time.monotonic()
    sample = still_rig.source.sample(now, None)
    assert sample.hmd is not None and sample.hmd._values() == pytest.approx((1.0, 0.5, 0.3))
    assert sample.leash is not None and sample.leash._values() == pytest.approx(
        (0.7, 0.4, 0.0)
    )  # leash_hand="right"
    # Its age is the time since it was stamped, however long this machine took: no more
    # than the time since it was sent (10 ms for mapping the wall clock onto monotonic).
    assert -0.01 <= sample.hmd_age_s <= now - sent + 0.01
    figures = still_rig.xr.figures()
    assert figures.poses == {"hmd": 1, "left": 0, "right": 1}
    assert figures.rejected == 0
    assert len(figures.latency_s) == 1


@pytest.mark.parametrize(
    ("message", "problem"),
    [
        ("not json", "invalid JSON"),
        ('{"type": "teleport"}', "unknown message type 'teleport'"),
        ('{"type": "pose", "poses": {}}', "'poses' must be a non-empty object"),
        ('{"type": "pose", "poses": {"tail": {}}}', "unknown body 'tail'"),
        (
            '{"type": "pose", "poses": {"hmd": {"t": 1, "position": [0, 0, 0], '
            '"wxyz": [1, 0, 0, 0]}}}',
            "s old",
        ),
        (
            '{"type": "pose", "poses": {"hmd": {"t": %T%, "position": [0, "x", 0], '
            '"wxyz": [1, 0, 0, 0]}}}',
            "position[1] must be a number",
        ),
        (
            '{"type": "pose", "poses": {"hmd": {"t": %T%, "position": [0, 0, 0], '
            '"wxyz": [2, 0, 0, 0]}}}',
            "unit quaternion",
        ),
        ('{"type": "sync", "c": "now"}', "'c' must be a number"),
    ],
)
def test_bad_messages_are_refused_and_the_connection_stays(
    still_rig: LiveXrRig, message: str, problem: str
) -> None:
    message = message.replace("%T%", repr(time.time()))
    with connect(ws_url(still_rig)) as ws:
        recv_type(ws, "hello")
        ws.send(message)
        error = recv_type(ws, "error")
        assert problem in error["problem"]
        assert error["problem"].startswith("xr/u1")
        ws.send(json.dumps({"type": "sync", "c": 1.0}))  # still served
        assert recv_type(ws, "sync")["c"] == 1.0
    assert still_rig.xr.figures().rejected == 1
    assert still_rig.source.sample(time.monotonic(), None).hmd is None
    # The refusal is an error event in the controller's log (entered at the next tick).
    still_rig.controller.tick(time.monotonic())
    events = [e for _, e in still_rig.controller.events_since(0) if e.kind == "error"]
    assert events and events[-1].data["source"] == "xr"
    assert problem in events[-1].data["problem"]


def test_unknown_user_is_closed_with_a_reason(still_rig: LiveXrRig) -> None:
    with connect(ws_url(still_rig, "u7")) as ws, pytest.raises(ConnectionClosed) as closed:
        ws.recv(timeout=10.0)  # the server closes at once, before any message
    assert closed.value.rcvd is not None
    assert closed.value.rcvd.code == 1008
    assert "unknown user 'u7'" in closed.value.rcvd.reason


def test_questionnaire_without_a_recorder_is_refused(still_rig: LiveXrRig) -> None:
    with connect(ws_url(still_rig)) as ws:
        recv_type(ws, "hello")
        ws.send(json.dumps({"type": "questionnaire", "presence": [4, 4, 4, 4, 4, 4]}))
        saved = recv_type(ws, "saved")
    assert saved["ok"] is False
    assert "no recording" in saved["reason"]


def test_stop_frees_the_port(lab_assets: tuple[Any, Any]) -> None:
    rig = LiveXrRig(*lab_assets, run_loop=False)
    url = rig.url
    rig.close()
    with pytest.raises(urllib.error.URLError):
        urllib.request.urlopen(url, timeout=2.0)


def test_tls_certificate_made_once_and_served(lab_assets: tuple[Any, Any], tmp_path: Path) -> None:
    from participant.tls import ensure_certificate

    cert, key, created = ensure_certificate("127.0.0.1", tmp_path)
    assert created and cert.is_file() and key.is_file()
    assert key.stat().st_mode & 0o077 == 0  # the key is private
    again = ensure_certificate("127.0.0.1", tmp_path)
    assert again == (cert, key, False)
    rig = LiveXrRig(*lab_assets, run_loop=False, tls=True, cert_dir=tmp_path)
    try:
        assert rig.url.startswith("https://127.0.0.1:")
        context = ssl.create_default_context(cafile=str(cert))  # trusted like a headset would
        with urllib.request.urlopen(rig.url, context=context) as r:
            assert b"app.js" in r.read()
        with connect(ws_url(rig).replace("ws://", "wss://"), ssl=context, open_timeout=60) as ws:
            assert recv_type(ws, "hello")["user"] == "u1"
    finally:
        rig.close()


def test_tracking_xr_refuses_mqtt_hmd() -> None:
    """With ``--tracking xr`` the bridge refuses ``tracking/hmd`` but still takes the robot."""
    from controller.core.params import Params
    from controller.core.room import load_room
    from controller.core.step import World
    from controller.io.bridge import BusTrackingSource, ControllerBridge
    from controller.runtime.app import Controller

    source = BusTrackingSource()
    controller = Controller(World(load_room("lab-4x4")), Params(), source, None)
    bus = InProcessBus()
    bridge = ControllerBridge(controller, bus, "lab", source=source, not_from_bus=("hmd",)).attach()
    now = time.time()
    bus.publish("ahg/lab/tracking/hmd", encode_pose(now, Pose2(0.0, 0.0, 0.0)))
    bus.publish("ahg/lab/tracking/robot", encode_pose(now, Pose2(1.0, 1.0, math.pi)))
    assert source.received["hmd"] == 0
    assert source.received["robot"] == 1
    assert bridge.rejected_by_topic == {"tracking/hmd": 1}


# --- several users: every user has their own page --------------------------------------------


def test_each_user_has_a_page(still_rig2: LiveXrRig) -> None:
    rig = still_rig2
    assert rig.xr.users == ("u1", "u2")
    assert rig.xr.user_url("u2") == rig.url + "u2/"
    with urllib.request.urlopen(rig.url + "u2/") as r:
        assert b"app.js" in r.read()
    with urllib.request.urlopen(rig.url + "u2/app.js") as r:
        assert r.headers["Content-Type"].startswith("text/javascript")
    with urllib.request.urlopen(rig.url + "u2") as r:  # redirected to the folder
        assert r.url.endswith("/u2/")
    with pytest.raises(urllib.error.HTTPError) as err:
        urllib.request.urlopen(rig.url + "u3/")
    assert err.value.code == 404
    with pytest.raises(ValueError, match="unknown user 'u3'"):
        rig.xr.user_url("u3")


def test_a_second_users_frames_and_poses_are_theirs(still_rig2: LiveXrRig) -> None:
    from controller.core.frames import Transform2

    rig = still_rig2
    controller = rig.controller
    rig.sources["u1"].offer("hmd", Pose2(0.3, -0.2, 1.0), time.time())
    rig.sources["u2"].offer("hmd", Pose2(-1.1, 0.9, -2.0), time.time())
    controller.tick(time.monotonic())
    T_u2 = Transform2(1.2, 7.0, -3.0)
    controller.set_state(1, controller.states[1]._replace(T_VP=T_u2))
    rig.sources["u1"].offer("hmd", Pose2(0.3, -0.2, 1.0), time.time())
    rig.sources["u2"].offer("hmd", Pose2(-1.1, 0.9, -2.0), time.time())
    controller.tick(time.monotonic())
    snap = controller.snapshot()
    assert snap.users[1].outputs.T_VP._values() == pytest.approx(T_u2._values())
    frames = {}
    for user in ("u1", "u2"):
        with connect(ws_url(rig, user)) as ws:
            assert recv_type(ws, "hello")["user"] == user
            frames[user] = recv_type(ws, "frame")
    assert frames["u1"]["hmd"]["position"][:2] == pytest.approx([0.3, -0.2])
    assert frames["u2"]["hmd"]["position"][:2] == pytest.approx([-1.1, 0.9])
    m = frames["u2"]["redirection"]["matrix"]  # row-major T_VP
    assert [m[0][3], m[1][3]] == pytest.approx([7.0, -3.0])
    assert math.atan2(m[1][0], m[0][0]) == pytest.approx(1.2)
    assert frames["u1"]["redirection"]["matrix"] != m
    # u2's page sends u2's poses: they reach u2's tracking, not u1's.
    with connect(ws_url(rig, "u2")) as ws:
        recv_type(ws, "hello")
        ws.send(pose_message(hmd=Pose2(1.5, 1.25, 0.5)))
        handled(ws)
    assert rig.sources["u2"].sample(time.monotonic(), None).hmd._values() == pytest.approx(
        (1.5, 1.25, 0.5)
    )
    assert rig.sources["u1"].sample(time.monotonic(), None).hmd._values() == pytest.approx(
        (0.3, -0.2, 1.0)
    )
    assert rig.xr.poses_by_user["u2"]["hmd"] == 1
    assert rig.xr.poses_by_user["u1"]["hmd"] == 0
    assert rig.xr.latest_by_user["u2"]["hmd"].pose2()._values() == pytest.approx((1.5, 1.25, 0.5))


def test_tracking_xr_refuses_every_users_mqtt_hmd() -> None:
    from controller.core.params import Params
    from controller.core.room import load_room
    from controller.core.step import World
    from controller.io.bridge import BusTrackingSource, ControllerBridge
    from controller.ports.control import UserPorts
    from controller.runtime.app import Controller

    sources = {"u1": BusTrackingSource(), "u2": BusTrackingSource()}
    users = [UserPorts(u, s, None) for u, s in sources.items()]
    controller = Controller(World(load_room("lab-6x6")), Params(), sources["u1"], None, users=users)
    bus = InProcessBus()
    bridge = ControllerBridge(
        controller, bus, "lab", sources=sources, not_from_bus=("hmd",)
    ).attach()
    now = time.time()
    bus.publish("ahg/lab/u2/tracking/hmd", encode_pose(now, Pose2(0.0, 0.0, 0.0)))
    bus.publish("ahg/lab/u2/tracking/robot", encode_pose(now, Pose2(1.0, 1.0, math.pi)))
    assert sources["u2"].received["hmd"] == 0
    assert sources["u2"].received["robot"] == 1
    assert bridge.rejected == 1


def test_clock_socket_answers_sync_only(still_rig: LiveXrRig) -> None:
    """``/clock`` (the page's clock worker): a sync answered at once, no hello or frames."""
    url = still_rig.url.replace("http", "ws", 1) + "clock"
    still_rig.controller.tick(time.monotonic())  # a frame exists: it must not be sent here
    with connect(url) as ws:
        c = time.time()
        ws.send(json.dumps({"type": "sync", "c": c}))
        first = json.loads(ws.recv(timeout=10.0))
        assert first["type"] == "sync" and first["c"] == c
        assert c <= first["s"] <= time.time()
        ws.send(json.dumps({"type": "pose", "poses": {}}))
        refused = json.loads(ws.recv(timeout=10.0))
        assert refused["type"] == "error" and "only 'sync'" in refused["problem"]
        ws.send(json.dumps({"type": "sync", "c": "soon"}))
        assert "'c' must be a number" in json.loads(ws.recv(timeout=10.0))["problem"]
        with pytest.raises(TimeoutError):
            ws.recv(timeout=0.3)  # nothing else comes (no frames on this socket)
    assert still_rig.xr.figures().rejected == 2


def test_a_second_users_questionnaire_goes_into_their_recording(tmp_path: Path) -> None:
    import participant
    from controller.core.params import Params
    from controller.io.recorder import read_recording
    from controller.ports.control import Command
    from controller.runtime.lab import simulated_controller
    from controller.runtime.session_recorder import ControllerRecorder
    from controller.sim.session import SessionConfig

    controller, lab = simulated_controller(SessionConfig(room="lab-6x6", params=Params(), users=2))
    recorder = ControllerRecorder(tmp_path, room=lab.room, city="city", source="demo")
    recorder.attach(controller)
    controller.submit(Command("session", {"action": "start", "participant": "Q"}, who="test"))
    t = 0.0
    for _ in range(20):
        t += 1 / 90
        controller.tick(t)
    xr = participant.serve(controller, "127.0.0.1", 0, questionnaire=recorder)
    try:
        with connect(xr.url.replace("http", "ws", 1) + "ws?user=u2") as ws:
            recv_type(ws, "hello")
            ws.send(json.dumps({"type": "questionnaire", "presence": [4, 5, 6, 7, 1, 2]}))
            saved = recv_type(ws, "saved")
        assert saved["ok"] is True, saved
        assert saved["participant"] == "Q-u2" and saved["file"].endswith(".u2.mcap")
    finally:
        xr.stop()
        controller.submit(Command("session", {"action": "stop"}, who="test"))
        controller.tick(t + 1 / 90)
        recorder.close()
        lab.close()
    (u2_file,) = tmp_path.glob("*.u2.mcap")
    (entry,) = read_recording(u2_file).questionnaires
    assert entry["who"] == "participant:u2" and entry["items"] == [4, 5, 6, 7, 1, 2]
    (u1_file,) = (p for p in tmp_path.glob("*.mcap") if not p.name.endswith(".u2.mcap"))
    assert not read_recording(u1_file).questionnaires
