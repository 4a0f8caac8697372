"""The live controller with several users (a simulated lab, a virtual clock, no sleeping)."""

import json
import math

import pytest

from controller.core.params import Params
from controller.core.tracking import TrackingSample
from controller.ports.control import Command
from controller.runtime.lab import simulated_controller
from controller.sim.session import SessionConfig

DT = 1 / 90


@pytest.fixture(scope="module")
def assets():
    from controller.core.city import load_city
    from controller.core.room import load_room

    return load_room("lab-6x6"), load_city("city")


def make(assets, users=2):
    room, city = assets
    config = SessionConfig(room="lab-6x6", params=Params(), users=users)
    return simulated_controller(config, room=room, city=city)


def run(controller, seconds, t0=0.0):
    t = t0
    for _ in range(round(seconds / DT)):
        t += DT
        controller.tick(t)
    return t


def command(controller, kind, payload=None):
    replies = []
    controller.submit(Command(kind, payload or {}, who="test", id="c", reply=replies.append))
    return replies


def moving(lab, k):
    robot = lab.robot_truth(k)
    return robot is not None and (robot.left_mps != 0.0 or robot.right_mps != 0.0)


def test_two_users_walk_and_each_robot_drives(assets):
    controller, lab = make(assets)
    assert controller.user_ids == ("u1", "u2")
    replies = command(
        controller,
        "session",
        {"action": "start", "participant": "P07", "participants": {"u2": "P08"}},
    )
    start = None
    drove = [False, False]
    t = 0.0
    for _ in range(round(6.0 / DT)):
        t += DT
        controller.tick(t)
        if start is None:
            start = [lab.robot_truth(k) for k in range(2)]
        drove = [drove[k] or moving(lab, k) for k in range(2)]
    assert replies[0]["ok"]
    snap = controller.snapshot()
    assert [u.user_id for u in snap.users] == ["u1", "u2"]
    assert snap.session.participants == ("P07", "P08")
    assert [u.participant for u in snap.users] == ["P07", "P08"]
    assert drove == [True, True], "a robot never drove"
    for k, user in enumerate(snap.users):
        assert user.tracking_ok and user.outputs is not None and user.outputs.user_id == f"u{k + 1}"
        robot = lab.robot_truth(k)
        assert math.hypot(robot.x_m - start[k].x_m, robot.y_m - start[k].y_m) > 0.05
    # Each user has their own T_VP and place in the room.
    u1, u2 = (u.outputs for u in snap.users)
    assert (u1.user_P.x_m, u1.user_P.y_m) != (u2.user_P.x_m, u2.user_P.y_m)
    assert snap.outputs is u1, "the single-user fields are u1's"


def test_stale_tracking_of_one_user_stops_only_their_robot(assets):
    controller, lab = make(assets)
    command(controller, "session", {"action": "start", "participant": "P"})
    t = run(controller, 3.0)
    real = lab.user(1).sample

    def stale(now_s, previous):
        s = real(now_s, previous)
        return TrackingSample(s.hmd, s.leash, s.robot, 0.5, 0.0, 0.0)

    lab.user(1).sample = stale
    moved_u1 = False
    for _ in range(round(2.0 / DT)):
        t += DT
        controller.tick(t)
        assert lab.worlds[1].robot.commands == (0, 0), "u2's robot was commanded while stale"
        moved_u1 = moved_u1 or moving(lab, 0)
    snap = controller.snapshot()
    assert [u.tracking_ok for u in snap.users] == [True, False]
    assert moved_u1, "u1's robot stopped with u2's tracking"


def test_estop_and_session_stop_stop_every_robot(assets):
    controller, lab = make(assets, users=3)
    command(controller, "session", {"action": "start"})
    t = run(controller, 3.0)
    command(controller, "estop", {"engage": True})
    t = run(controller, 0.5, t)
    assert all(w.robot.commands == (0, 0) for w in lab.worlds)
    assert not any(moving(lab, k) for k in range(3))
    command(controller, "estop", {"engage": False})
    t = run(controller, 1.0, t)
    assert any(w.robot.commands != (0, 0) for w in lab.worlds)
    worlds = list(lab.worlds)
    command(controller, "session", {"action": "stop"})
    run(controller, 0.1, t)
    assert all(w.robot.commands == (0, 0) for w in worlds)


def test_manual_reset_names_its_user(assets):
    controller, _ = make(assets)
    command(controller, "session", {"action": "start"})
    t = run(controller, 1.0)
    unknown = command(controller, "reset", {"user": "u9"})
    ok = command(controller, "reset", {"user": "u2"})
    run(controller, 0.2, t)
    assert not unknown[0]["ok"] and "unknown user 'u9'" in unknown[0]["reason"]
    assert ok[0]["ok"] and ok[0]["user"] == "u2"
    snap = controller.snapshot()
    assert snap.users[0].outputs.reset is None or not snap.users[0].outputs.reset.manual
    assert snap.users[1].outputs.reset is not None and snap.users[1].outputs.reset.manual


def test_bad_participants_refused(assets):
    controller, _ = make(assets)
    refused = command(controller, "session", {"action": "start", "participants": {"u7": "X"}})
    controller.tick(DT)
    assert not refused[0]["ok"] and "participants" in refused[0]["reason"]
    assert not controller.snapshot().session.running


def test_recording_holds_every_user(assets, tmp_path):
    from controller.io.recorder import read_recording
    from controller.runtime.session_recorder import ControllerRecorder

    controller, lab = make(assets)
    recorder = ControllerRecorder(tmp_path, room=lab.room, city="city", source="demo").attach(
        controller
    )
    command(controller, "session", {"action": "start", "participant": "P1"})
    t = run(controller, 2.0)
    command(controller, "params", {"curvature_radius_m": 9.0})
    t = run(controller, 1.0, t)
    command(controller, "session", {"action": "stop"})
    run(controller, 0.1, t)
    recorder.close()
    paths = sorted(tmp_path.glob("*.mcap"))
    assert len(paths) == 2 and paths[1].name.endswith(".u2.mcap")
    users = []
    for path in paths:
        rec = read_recording(path)
        extra = rec.session["extra"]
        users.append((rec.session["participant_id"], extra["user"], extra["users"]))
        assert rec.n_ticks > 200
        assert any(e["kind"] == "params" for e in rec.events)
        assert rec.end is not None
    assert users == [("P1", "u1", ["u1", "u2"]), ("P1-u2", "u2", ["u1", "u2"])]


def test_questionnaire_of_a_user_goes_to_their_file(assets, tmp_path):
    """A user's participant page stores their questionnaire in their own recording."""
    from controller.io.recorder import read_recording
    from controller.runtime.session_recorder import ControllerRecorder

    controller, lab = make(assets)
    recorder = ControllerRecorder(tmp_path, room=lab.room, city="city", source="demo").attach(
        controller
    )
    assert recorder.questionnaire_target_for("u2") is None  # nothing recorded yet
    command(controller, "session", {"action": "start", "participant": "P1"})
    t = run(controller, 0.5)
    during = recorder.questionnaire_target_for("u2")
    assert during is not None and during.open and during.path.endswith(".u2.mcap")
    assert during.participant_id == "P1-u2"
    recorder.save_questionnaire(during, ssq_pre=[0] * 16, who="participant:u2")
    command(controller, "session", {"action": "stop"})
    run(controller, 0.1, t)
    after = recorder.questionnaire_target_for("u2")
    assert after is not None and not after.open and after.path == during.path
    recorder.save_questionnaire(after, presence=[5, 6, 4, 7, 3, 6], who="participant:u2")
    assert recorder.questionnaire_target_for("u1").path == recorder.questionnaire_target().path
    assert recorder.questionnaire_target_for("u9") is None
    recorder.close()
    stored = {q["kind"]: q for q in read_recording(during.path).questionnaires}
    assert stored["ssq_pre"]["who"] == stored["presence"]["who"] == "participant:u2"
    first = read_recording(recorder.questionnaire_target().path)
    assert not first.questionnaires


@pytest.mark.parametrize("users", [1, 2])
def test_vr_topics_per_user_and_one_user_unchanged(assets, users):
    from controller.io.bridge import ControllerBridge
    from controller.io.bus import InProcessBus

    controller, _ = make(assets, users=users)
    bus = InProcessBus()
    got = {}
    bus.subscribe("ahg/r/#", lambda m: got.__setitem__(m.topic, m.payload))
    ControllerBridge(controller, bus, "r").attach()
    command(controller, "session", {"action": "start"})
    run(controller, 0.5)
    vr = sorted(t for t in got if "/vr/" in t)
    if users == 1:
        assert vr == ["ahg/r/vr/dog", "ahg/r/vr/redirection"]
    else:
        assert vr == [
            "ahg/r/u1/vr/dog",
            "ahg/r/u1/vr/others",
            "ahg/r/u1/vr/redirection",
            "ahg/r/u2/vr/dog",
            "ahg/r/u2/vr/others",
            "ahg/r/u2/vr/redirection",
            "ahg/r/vr/dog",
            "ahg/r/vr/redirection",
        ]
        assert got["ahg/r/u1/vr/redirection"] == got["ahg/r/vr/redirection"]
        assert got["ahg/r/u2/vr/redirection"] != got["ahg/r/vr/redirection"]
        # Each user is shown the other (vr/others, per user only): u1 sees u2, u2 sees u1.
        for me, them in (("u1", "u2"), ("u2", "u1")):
            bodies = json.loads(got[f"ahg/r/{me}/vr/others"])["bodies"]
            assert {(b["user"], b["kind"]) for b in bodies} >= {(them, "avatar")}
