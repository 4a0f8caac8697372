"""Replay: the recorded state at a time as the scene's view-model, and the replay
console's player against a real viser server (no browser)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from console.replay import ReplayConsole, city_of, room_of, serve_replay, session_files
from console.view import frame_from_replay, replay_plot_data
from controller.io.recorder import RecordingError
from controller.sim.record import run_recorded_session
from controller.sim.session import SessionConfig
from controller.study.replay import Timeline

TIMES = (0.0, 3.3, 7.5, 12.01, 19.99, 25.0)

DRAWN_TO_M = 0.0005 + 1e-9
"""Positions are drawn rounded to the millimetre (console/assigned.py)."""


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    path = tmp_path_factory.mktemp("replay") / "s.mcap"
    run_recorded_session(SessionConfig(duration_s=20.0, seed=3), path, participant_id="P-r")
    return path


@pytest.fixture(scope="module")
def timeline(recording):
    return Timeline.open(recording)


def _tick(timeline, t_s):
    """The last tick at or before t_s, found independently of Timeline.index_at."""
    t = timeline.ticks["t_s"]
    before = np.flatnonzero(t <= t_s)
    return int(before[-1]) if len(before) else 0


@pytest.mark.parametrize("t_s", TIMES)
def test_the_frame_at_a_time_is_the_recorded_state_of_the_last_tick_before_it(timeline, t_s):
    c = timeline.ticks
    i = _tick(timeline, t_s)
    frame = frame_from_replay(timeline.state_at(t_s))
    assert frame.t_s == c["t_s"][i]
    assert frame.user_P._values() == (
        c["user_P_x_m"][i],
        c["user_P_y_m"][i],
        c["user_P_yaw_rad"][i],
    )
    assert frame.user_V.xy == (c["user_V_x_m"][i], c["user_V_y_m"][i])
    assert frame.T_VP._values() == (c["T_VP_yaw_rad"][i], c["T_VP_x_m"][i], c["T_VP_y_m"][i])
    assert frame.robot._values() == (c["robot_x_m"][i], c["robot_y_m"][i], c["robot_yaw_rad"][i])
    assert frame.r_star_xy == (c["r_star_x_m"][i], c["r_star_y_m"][i])
    assert (frame.dog.x_m, frame.dog.y_m) == (c["dog_x_m"][i], c["dog_y_m"][i])
    assert frame.dog.target_xy_V is None  # not recorded: not invented
    assert frame.hand._values() == (c["leash_x_m"][i], c["leash_y_m"][i], c["leash_yaw_rad"][i])
    assert frame.leash_on  # haptics condition
    assert frame.tension_n == c["leash_tension_n"][i]
    assert frame.drive_left_mps == c["drive_left_mps"][i]
    assert frame.resetting == (c["resetting"][i] == 1.0)


def test_replay_plots_cover_the_window_up_to_the_time(timeline):
    data = replay_plot_data(timeline, 15.0, window_s=5.0, max_points=100)
    i = _tick(timeline, 15.0)
    for key in ("boundary", "rc", "tension", "injected"):
        rel, values = data[key]
        assert len(rel) == len(values) <= 100
        assert rel[-1] == 0.0
        assert -5.0 - 1e-9 <= rel[0] < -4.5
    c = timeline.ticks
    assert data["boundary"][1][-1] == c["distance_to_boundary_m"][i]
    assert data["injected"][1][-1] == pytest.approx(
        math.degrees(c["injected_rad"][i]) / c["dt_s"][i]
    )


def test_room_and_city_come_from_the_recording(timeline):
    session = timeline.recording.session
    room = room_of(session)
    assert [list(p) for p in room.boundary] == session["room_outline"]["boundary"]
    city, note = city_of(session)
    assert city is not None and city.name == session["city"] and note == ""
    missing, note = city_of({**session, "city": "atlantis", "extra": {}})
    assert missing is None and "atlantis" in note


@pytest.fixture
def replay(recording):
    console = serve_replay(recording, "127.0.0.1", 0)
    console.stop_rendering()  # no render thread: the test calls render_once itself
    yield console
    console.stop()


def test_scrubbing_draws_the_recorded_pose_and_play_advances_at_speed(
    replay: ReplayConsole, timeline
):
    replay.seek(7.5)
    replay.render_once()
    want = timeline.state_at(7.5).user_P
    assert replay.frame.user_P == want
    assert np.allclose(replay.scene.h_user.position[:2], want.xy, rtol=0.0, atol=DRAWN_TO_M)
    assert "t = **7.50 s**" in replay.m_state.content
    assert f"x **{want.x_m:.3f}** m" in replay.m_state.content
    assert "Replay of s.mcap" in replay.h_header.content and "P-r" in replay.h_header.content
    replay.d_speed.value = "2x"
    replay._replace(lambda pb: pb.with_speed(2.0))
    replay._replace(lambda pb: pb.play())
    replay.render_once(1.0)  # one wall second at 2x
    assert replay.playback.position_s == pytest.approx(9.5)
    assert replay.s_time.value == pytest.approx(9.5)
    assert replay.b_pause.visible and not replay.b_play.visible
    replay.render_once(100.0)  # past the end: stops there
    assert not replay.playback.playing
    assert replay.frame.t_s == timeline.end_s
    assert replay.render_errors == 0


def test_a_file_without_ticks_is_refused(tmp_path):
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"not mcap")
    with pytest.raises(RecordingError, match="not an MCAP"):
        serve_replay(bad, "127.0.0.1", 0)


# --- a shared-room session: one file per user, replayed together -----------------------------


@pytest.fixture(scope="module")
def shared(tmp_path_factory):
    path = tmp_path_factory.mktemp("replay2") / "two.mcap"
    config = SessionConfig(room="lab-6x6", duration_s=12.0, seed=4, users=2)
    run_recorded_session(config, path, participant_id="P-s")
    return path, path.with_name("two.u2.mcap")


def test_session_files_finds_every_user_from_any_of_their_files(shared):
    for given in shared:
        users, notes = session_files(given)
        assert notes == []
        assert [uid for uid, _ in users] == ["u1", "u2"]
        assert [Path(tl.recording.path).name for _, tl in users] == ["two.mcap", "two.u2.mcap"]


def test_a_missing_users_file_is_named(shared, tmp_path):
    import shutil

    lone = tmp_path / "two.mcap"
    shutil.copy(shared[0], lone)
    users, notes = session_files(lone)
    assert [uid for uid, _ in users] == ["u1"]
    assert len(notes) == 1 and "u2: two.u2.mcap not replayed" in notes[0]
    # Another session's file under u2's name is not taken for u2's.
    other = tmp_path / "two.u2.mcap"
    run_recorded_session(SessionConfig(duration_s=2.0, seed=5), other, participant_id="X")
    users, notes = session_files(lone)
    assert [uid for uid, _ in users] == ["u1"]
    assert "not this session's recording of u2" in notes[0]


def test_a_shared_room_replay_draws_every_user_and_follows_one(shared):
    u1, u2 = (Timeline.open(p) for p in shared)
    console = serve_replay(shared[1], "127.0.0.1", 0)  # u2's file: the whole session
    console.stop_rendering()
    try:
        assert console.user_ids == ("u1", "u2") and console.followed == "u1"
        assert console.d_follow.visible
        assert "2 users: u1 (P-s), u2 (P-s-u2)" in console.h_header.content
        console.seek(6.0)
        console.render_once()
        frame = console.frame
        mine, theirs = u1.state_at(6.0), u2.state_at(6.0)
        assert mine.user_P != theirs.user_P
        assert frame.user_id == "u1" and frame.user_P == mine.user_P
        assert frame.T_VP == mine.T_VP
        (other,) = frame.others
        assert (other.user_id, other.index) == ("u2", 1)
        assert other.user_P == theirs.user_P and other.robot == theirs.robot
        nodes = console.scene._others["u2"]
        assert np.allclose(nodes["user"].position[:2], theirs.user_P.xy, rtol=0.0, atol=DRAWN_TO_M)
        assert np.allclose(nodes["robot"].position[:2], theirs.robot.xy, rtol=0.0, atol=DRAWN_TO_M)
        dog = theirs.dog_V
        dog_P = theirs.T_VP.inverse().apply(dog.x_m, dog.y_m)
        assert np.allclose(nodes["dog"].position[:2], dog_P, rtol=0.0, atol=DRAWN_TO_M)
        # Follow u2: u2's city, state and panels; u1 becomes the other user.
        console.follow("u2")
        console.render_once()
        frame = console.frame
        assert frame.user_id == "u2" and frame.user_P == theirs.user_P
        assert frame.T_VP == theirs.T_VP
        assert [o.user_id for o in frame.others] == ["u1"]
        assert frame.others[0].user_P == mine.user_P
        assert f"x **{theirs.user_P.x_m:.3f}** m" in console.m_state.content
        assert console.d_follow.value == "u2"
        assert "participant <b>P-s-u2</b>" in console.h_header.content
        # Both users move on one clock.
        console._replace(lambda pb: pb.play())
        console.render_once(2.0)
        t = console.playback.position_s
        assert t == pytest.approx(8.0)
        assert console.frame.user_P == u2.state_at(t).user_P
        assert console.frame.others[0].user_P == u1.state_at(t).user_P
        assert console.render_errors == 0
    finally:
        console.stop()


def test_single_replays_only_the_file_given(shared):
    console = serve_replay(shared[1], "127.0.0.1", 0, single=True)
    console.stop_rendering()
    try:
        assert console.user_ids == ("u2",)
        assert not console.d_follow.visible
        console.seek(3.0)
        console.render_once()
        assert console.frame.others == ()
    finally:
        console.stop()
