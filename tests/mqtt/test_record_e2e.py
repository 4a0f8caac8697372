"""`ahg run --record DIR` through a broker: the live session lands in DIR and reports."""

import json
import signal
import time

from controller.io.recorder import find_recordings, read_recording
from controller.study.sessions import summarize_recording
from tests.mqtt.test_cli_e2e import ahg


def test_run_records_each_session(broker, tmp_path):
    room = "rec"
    lab = tmp_path / "lab.toml"
    lab.write_text(
        f'room = "lab-4x4"\n[mqtt]\nurl = "{broker.url}"\nroom = "{room}"\n[robot]\nport = "mqtt"\n'
    )
    folder = tmp_path / "recordings"
    launched_unix_ns = time.time_ns()
    controller = ahg(
        "run",
        "--config",
        str(lab),
        "--log-level",
        "WARNING",
        "--no-console",
        "--record",
        str(folder),
    )
    try:
        sim = ahg(
            "track-sim",
            "--mqtt",
            broker.url,
            "--room",
            room,
            # Until the session has the ticks and the walk asserted below; a cap in time.
            "--until",
            "redirections_while_running=300",
            "--until",
            "participant_path_m=1.5",
            "--duration-s",
            "120",
            "--start-session",
        )
        out, err = sim.communicate(timeout=180)
        assert sim.returncode == 0, err
        assert json.loads(out.strip().splitlines()[-1])["session_seen_running"] is True
        controller.send_signal(signal.SIGINT)  # a clean stop closes the open recording
        _, err = controller.communicate(timeout=30)
        assert controller.returncode == 0, err
        exited_unix_ns = time.time_ns()
    finally:
        if controller.poll() is None:
            controller.kill()
            controller.communicate()
    [path] = find_recordings([folder])
    recording = read_recording(path)
    assert not recording.truncated
    assert recording.session["source"] == "live"
    assert recording.end["reason"] == "shutdown"
    assert recording.n_ticks > 200
    row = summarize_recording(path)
    assert row["duration_s"] > 2.0
    # The session lies within the controller's run: it starts after the launch and its last
    # tick comes before the exit (an order of events on one clock, not a speed).
    started_ns = recording.session["started_unix_ns"]
    assert launched_unix_ns <= started_ns
    assert started_ns + row["duration_s"] * 1e9 <= exited_unix_ns
    assert row["physical_distance_m"] > 0.5
    assert any(e["kind"] == "session" for e in recording.events)


def test_run_recovers_a_crashed_recording_at_start_up(broker, tmp_path):
    from mcap.reader import make_reader

    from controller.io.recorder import Recorder
    from controller.sim.record import session_info
    from controller.sim.session import SessionConfig, SimSession

    folder = tmp_path / "recordings"
    session = SimSession(SessionConfig(task="explore", duration_s=2.0, seed=4))
    crashed = folder / "crashed.mcap"
    rec = Recorder(crashed, session_info(session, "P9"), threaded=False, flush_period_s=0.0)
    rec.open()
    while not session.done:
        out = session.tick()
        rec.tick(session.inputs, out, session.config.dt_s)
    torn = crashed.read_bytes()  # no summary yet: what a SIGKILL leaves
    rec.close()
    crashed.write_bytes(torn[: int(len(torn) * 0.9)])
    lab = tmp_path / "lab.toml"
    lab.write_text(f'room = "lab-4x4"\n[mqtt]\nurl = "{broker.url}"\nroom = "recover"\n')
    controller = ahg(
        "run", "--config", str(lab), "--no-console", "--record", str(folder), "--duration-s", "1"
    )
    _, err = controller.communicate(timeout=120)
    assert controller.returncode == 0, err
    assert "crashed.mcap: recovered" in err and "crashed.mcap.crashed" in err
    with open(crashed, "rb") as f:
        assert len(list(make_reader(f).iter_messages())) > 0
    assert (folder / "crashed.mcap.crashed").read_bytes() == torn[: int(len(torn) * 0.9)]
