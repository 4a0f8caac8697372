"""MCAP recorder: round trip, crash safety (kill -9), truncated tails, bad input."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from controller import __version__
from controller.core.city import load_city
from controller.core.params import Params
from controller.core.room import load_room
from controller.io import recorder as recorder_module
from controller.io.recorder import (
    COLUMNS,
    EXACT,
    GROUPS,
    VIZ_TOPICS,
    Recorder,
    RecordingError,
    append_messages,
    find_recordings,
    read_recording,
    recover,
    recover_folder,
    tick_row,
)
from controller.sim.record import session_info
from controller.sim.session import SessionConfig, SimSession

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def assets():
    return {"room": load_room("lab-4x4"), "city": load_city("city")}


def _ticks(assets, seconds=8.0, condition="haptics", seed=2):
    config = SessionConfig(
        params=Params().updated({"condition": condition}),
        seed=seed,
        task="explore",
        duration_s=seconds,
    )
    session = SimSession(config, **assets)
    ticks = []
    while not session.done:
        out = session.tick()
        ticks.append((session.inputs, out))
    return session, ticks


@pytest.mark.parametrize("threaded", [False, True])
def test_round_trip(tmp_path, assets, threaded):
    session, ticks = _ticks(assets)
    path = tmp_path / "s.mcap"
    info = session_info(session, "P07")
    dt = session.config.dt_s
    with Recorder(path, info, threaded=threaded) as rec:
        for i, (inputs, out) in enumerate(ticks):
            rec.tick(inputs, out, dt)
            if i == 100:
                rec.param_change(
                    out.t_s,
                    {"curvature_radius_m": 9.0},
                    session.params.updated({"curvature_radius_m": 9.0}).as_dict(),
                    who="console",
                )
        rec.questionnaire({"participant_id": "P07", "kind": "presence", "items": [5, 6]})
        rec.close(completed=False, reason="duration")

    back = read_recording(path)
    assert not back.truncated
    assert back.session["participant_id"] == "P07"
    assert back.session["condition"] == "haptics"
    assert back.session["seed"] == 2
    assert back.session["software_version"] == __version__
    assert back.session["params"] == session.params.as_dict()
    assert back.session["room_outline"]["boundary"] == [
        [-2.0, -2.0],
        [2.0, -2.0],
        [2.0, 2.0],
        [-2.0, 2.0],
    ]
    assert back.n_ticks == len(ticks)
    rows = np.array([tick_row(i, o, dt) for i, o in ticks])
    for k, name in enumerate(COLUMNS):
        expected = rows[:, k]
        if name not in EXACT:
            expected = expected.astype(np.float32).astype(np.float64)
        np.testing.assert_array_equal(back.ticks[name], expected, err_msg=name)
    written = [
        {"kind": e.kind, "t_s": e.t_s, "data": json.loads(json.dumps(dict(e.data)))}
        for _, o in ticks
        for e in o.events
    ]
    assert written  # the session has resets and dog mode changes
    assert list(back.events) == written
    assert [p["who"] for p in back.params] == ["config", "console"]
    assert back.params[1]["changes"] == {"curvature_radius_m": 9.0}
    assert back.params[1]["params"]["curvature_radius_m"] == 9.0
    assert back.questionnaires[0]["items"] == [5, 6]
    assert back.end["reason"] == "duration"
    assert back.end["ticks"] == len(ticks)


def test_file_opens_with_the_mcap_reader_and_foxglove_shapes(tmp_path, assets):
    session, ticks = _ticks(assets, seconds=2.0)
    path = tmp_path / "s.mcap"
    with Recorder(path, session_info(session, "P1"), threaded=False) as rec:
        for inputs, out in ticks:
            rec.tick(inputs, out, session.config.dt_s)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        schemas = {s.name for s in summary.schemas.values()}
        topics = {c.topic for c in summary.channels.values()}
        assert "foxglove.FrameTransforms" in schemas
        assert {f"/ticks/{g}" for g in GROUPS} <= topics
        assert {"/tf", "/events", "/params", "/session", "/session/end"} <= topics
        tf = [json.loads(m.data) for _, c, m in reader.iter_messages(topics=["/tf"])]
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert meta["session"]["participant_id"] == "P1"
    assert 50 <= len(tf) <= 70  # 30 Hz for 2 s
    frames = {(t["parent_frame_id"], t["child_frame_id"]) for t in tf[-1]["transforms"]}
    assert {
        ("virtual", "physical"),
        ("physical", "user"),
        ("physical", "robot"),
        ("virtual", "dog"),
    } <= frames
    first = ticks[0][1]
    t_vp = next(t for t in tf[0]["transforms"] if t["child_frame_id"] == "physical")
    q = t_vp["rotation"]
    assert math.isclose(2 * math.atan2(q["z"], q["w"]), first.T_VP.yaw_rad, abs_tol=1e-3)
    assert math.isclose(t_vp["translation"]["x"], first.T_VP.x_m, abs_tol=1e-3)


@pytest.mark.parametrize("compression", ["zstd", "none", "lz4"])  # lz4: mcap's stream reader
def test_own_chunk_reader_yields_what_the_mcap_reader_yields(tmp_path, assets, compression):
    session, ticks = _ticks(assets, seconds=3.0)
    path = tmp_path / "s.mcap"
    info = session_info(session, "P1")
    # A flush every tick: many chunks, each with its own records.
    with Recorder(path, info, threaded=False, flush_period_s=0.0, compression=compression) as rec:
        for inputs, out in ticks:
            rec.tick(inputs, out, session.config.dt_s)

    def fields(topic, m):
        return (topic, m.channel_id, m.sequence, m.log_time, m.publish_time, bytes(m.data))

    with open(path, "rb") as f:
        reader = make_reader(f)
        assert len(reader.get_summary().chunk_indexes) > 10
        expected = [fields(c.topic, m) for _, c, m in reader.iter_messages(log_time_order=False)]
    with open(path, "rb") as f:
        every, truncated, count = recorder_module._iter_messages(path, f)
    assert not truncated and count == len(expected)
    assert [fields(t, m) for t, m in every] == expected
    with open(path, "rb") as f:
        kept, _, count = recorder_module._iter_messages(path, f, VIZ_TOPICS)
    assert count == len(expected)
    assert [fields(t, m) for t, m in kept] == [e for e in expected if e[0] not in VIZ_TOPICS]
    assert len(kept) < len(expected)
    assert read_recording(path).message_count == len(expected)


def test_truncated_tails_read_back_a_prefix(tmp_path, assets):
    session, ticks = _ticks(assets, seconds=6.0)
    path = tmp_path / "s.mcap"
    # Small flush period: many chunks, so a cut lands between and inside them.
    with Recorder(path, session_info(session, "P1"), threaded=False, flush_period_s=0.0) as rec:
        for inputs, out in ticks:
            rec.tick(inputs, out, session.config.dt_s)
    full = read_recording(path)
    data = path.read_bytes()
    previous = -1
    for fraction in (0.2, 0.5, 0.77, 0.95, 0.999):
        cut = tmp_path / f"cut{fraction}.mcap"
        cut.write_bytes(data[: int(len(data) * fraction)])
        part = read_recording(cut)
        assert part.truncated
        if fraction < 0.8:
            assert part.end is None
        n = part.n_ticks
        assert previous <= n <= full.n_ticks
        previous = n
        np.testing.assert_array_equal(part.ticks["user_P_x_m"], full.ticks["user_P_x_m"][:n])
    assert previous > 0.9 * full.n_ticks


CHILD = textwrap.dedent("""
    import asyncio, sys
    from controller.core.params import Params
    from controller.runtime.loop import run_fixed_rate
    from controller.io.recorder import Recorder
    from controller.sim.record import session_info
    from controller.sim.session import SessionConfig, SimSession

    session = SimSession(SessionConfig(task="explore", duration_s=60.0, seed=3))
    recorder = Recorder(sys.argv[1], session_info(session, "crash"), threaded=True).open()
    period = session.config.dt_s

    async def main():  # paced by the live loop's own fixed-rate runner: 90 Hz of wall time
        done = asyncio.Event()

        def tick(_now_s):
            out = session.tick()
            recorder.tick(session.inputs, out, period)
            print(repr(out.t_s), flush=True)
            if session.done:
                done.set()

        await run_fixed_rate(tick, 1.0 / period, stop=done)

    asyncio.run(main())
""")


def test_kill_9_mid_session_leaves_all_but_the_last_second(tmp_path):
    path = tmp_path / "crash.mcap"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(path)],
        stdout=subprocess.PIPE,
        text=True,
        env=env,
        cwd=ROOT,
    )
    try:
        assert child.stdout is not None
        t_kill = 0.0
        for line in child.stdout:
            t_kill = float(line)
            if t_kill >= 3.0:
                break
        os.kill(child.pid, signal.SIGKILL)
    finally:
        child.kill()
        child.wait()
    assert child.returncode == -signal.SIGKILL
    back = read_recording(path)
    assert back.truncated
    assert back.end is None
    assert back.session["participant_id"] == "crash"
    assert back.n_ticks > 0
    last = back.ticks["t_s"][-1]
    assert last >= t_kill - 1.0, (last, t_kill)
    assert np.all(np.diff(back.ticks["t_s"]) > 0)

    # The standard reader cannot index the killed file (no summary)...
    original = path.read_bytes()
    with open(path, "rb") as f:
        try:
            summary = make_reader(f).get_summary()
        except Exception:  # mcap reads the torn tail as a record of absurd length
            summary = None
        assert summary is None
    # ... until it is recovered: verified first, the original kept as crash.mcap.crashed.
    result = recover(path)
    assert result.status == "recovered" and result.torn
    assert result.aside == tmp_path / "crash.mcap.crashed"
    assert result.aside.read_bytes() == original
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.chunk_indexes  # indexed: Foxglove seeks by them
        messages = list(reader.iter_messages())  # log-time order, the default
    assert len(messages) == result.messages == summary.statistics.message_count
    assert {channel.topic for _, channel, _ in messages} >= {"/session", "/ticks/user", "/tf"}
    fixed = read_recording(path)
    assert not fixed.truncated
    np.testing.assert_array_equal(fixed.ticks["t_s"], back.ticks["t_s"])
    assert fixed.session == back.session
    assert recover(path).status == "complete"  # a second run leaves it alone
    assert recover_folder(tmp_path) == []


def test_recover_leaves_a_file_being_recorded_alone(tmp_path, assets):
    session, ticks = _ticks(assets, seconds=1.0)
    path = tmp_path / "live.mcap"
    rec = Recorder(path, session_info(session, "P3"), threaded=False).open()
    for inputs, out in ticks[:45]:
        rec.tick(inputs, out, session.config.dt_s)
    assert recover(path).status == "in-use"
    assert recover_folder(tmp_path) == []
    assert not (tmp_path / "live.mcap.crashed").exists()
    rec.close()
    assert recover(path).status == "complete"


def test_recover_refuses_what_is_not_a_recording(tmp_path):
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"not mcap at all")
    with pytest.raises(RecordingError, match=r"x\.mcap: not an MCAP recording"):
        recover(bad)
    header_only = tmp_path / "h.mcap"
    header_only.write_bytes(b"\x89MCAP0\r\n")
    with pytest.raises(RecordingError, match="nothing to recover"):
        recover(header_only)
    assert [type(r) for r in recover_folder(tmp_path)] == [RecordingError, RecordingError]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["h.mcap", "x.mcap"]  # untouched


def test_ahg_recover_cli(tmp_path, assets):
    session, ticks = _ticks(assets, seconds=2.0)
    path = tmp_path / "s.mcap"
    rec = Recorder(path, session_info(session, "P4"), threaded=False, flush_period_s=0.0).open()
    for inputs, out in ticks:
        rec.tick(inputs, out, session.config.dt_s)
    data = path.read_bytes()  # what a kill -9 leaves: no summary
    rec.close()
    path.write_bytes(data[: int(len(data) * 0.9)])
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    run = subprocess.run(
        [sys.executable, "-m", "controller", "recover", str(tmp_path)],
        capture_output=True,
        text=True,
        env=env,
        check=False,
        timeout=60,
    )
    assert run.returncode == 0, run.stderr
    assert "s.mcap: recovered" in run.stdout and "s.mcap.crashed" in run.stdout
    with open(path, "rb") as f:
        assert len(list(make_reader(f).iter_messages())) > 0
    again = subprocess.run(
        [sys.executable, "-m", "controller", "recover", str(path), str(tmp_path / "nope.mcap")],
        capture_output=True,
        text=True,
        env=env,
        check=False,
        timeout=60,
    )
    assert again.returncode == 1
    assert "complete (has its summary)" in again.stdout
    assert "nope.mcap: cannot open" in again.stderr


def test_append_questionnaire_after_close(tmp_path, assets):
    session, ticks = _ticks(assets, seconds=1.0)
    path = tmp_path / "s.mcap"
    with Recorder(path, session_info(session, "P2"), threaded=False) as rec:
        for inputs, out in ticks:
            rec.tick(inputs, out, session.config.dt_s)
    before = read_recording(path)
    append_messages(
        path, [("/questionnaire", {"participant_id": "P2", "kind": "ssq_post", "items": [0] * 16})]
    )
    after = read_recording(path)
    assert not after.truncated
    assert after.questionnaires[-1]["kind"] == "ssq_post"
    np.testing.assert_array_equal(after.ticks["t_s"], before.ticks["t_s"])
    assert after.events == before.events
    with pytest.raises(RecordingError, match="no /nope channel"):
        append_messages(path, [("/nope", {})])


def test_bad_inputs_name_the_file(tmp_path):
    text = tmp_path / "notes.mcap"
    text.write_text("hello, not a recording\n")
    with pytest.raises(RecordingError, match=r"notes\.mcap: not an MCAP recording"):
        read_recording(text)
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(RecordingError, match=r"empty\.mcap: not an MCAP"):
        read_recording(empty)
    magic_only = tmp_path / "cut.mcap"
    magic_only.write_bytes(b"\x89MCAP0\r\n\x01\x02")
    with pytest.raises(RecordingError, match=r"cut\.mcap: not an ahg session recording.*truncated"):
        read_recording(magic_only)
    with pytest.raises(RecordingError, match=r"missing\.mcap: cannot open"):
        read_recording(tmp_path / "missing.mcap")
    folder = tmp_path / "nothing"
    folder.mkdir()
    with pytest.raises(RecordingError, match="nothing: no recordings"):
        find_recordings([folder])
    with pytest.raises(RecordingError, match="ghost: no such file"):
        find_recordings([tmp_path / "ghost"])


def test_unwritable_path_fails_at_open(tmp_path, assets):
    session, _ = _ticks(assets, seconds=0.1)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(RecordingError, match="cannot create"):
        Recorder(blocker / "s.mcap", session_info(session, "P")).open()
