"""The console against a live controller and a real viser server, without a browser.

The controller is ticked by hand on a virtual clock and the console's
``render_once`` is called directly, so these tests check what the scene
and the GUI are set to, deterministically.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from console import Console, serve
from console.geometry import city_frame_pose
from controller.ports.control import Command
from controller.runtime.lab import simulated_controller
from controller.sim.session import SessionConfig

DT = 1 / 90

DRAWN_TO_M = 0.0005 + 1e-9
"""Positions are drawn rounded to the millimetre (console/assigned.py)."""


@pytest.fixture
def rig(lab_assets):
    room, city = lab_assets
    controller, _ = simulated_controller(
        SessionConfig(task="explore", duration_s=600.0), room=room, city=city
    )
    # state every tick (the default is 30 Hz), so the console draws the last tick
    console = serve(controller, "127.0.0.1", 0, state_rate_hz=90.0)
    console.stop_rendering()  # no render thread: the test calls render_once itself
    clock = {"t": 100.0}

    def run(seconds, panels=False):
        for _ in range(max(1, round(seconds / DT))):
            clock["t"] += DT
            controller.tick(clock["t"])
        console.render_once(panels=panels)

    yield controller, console, run
    console.stop()


def test_city_frame_follows_the_redirection(rig):
    controller, console, run = rig
    controller.submit(Command("session", {"action": "start", "participant": "p"}, who="t"))
    run(8.0)
    out = controller.snapshot().outputs
    assert out.T_VP.yaw_rad != 0.0
    wxyz, (x, y, _) = city_frame_pose(out.T_VP)
    assert np.allclose(console.scene.h_city.wxyz, wxyz)
    assert np.allclose(console.scene.h_city.position, (x, y, 0.0), rtol=0.0, atol=DRAWN_TO_M)
    assert np.allclose(console.scene.h_user.position[:2], out.user_P.xy, rtol=0.0, atol=DRAWN_TO_M)
    # The dog is drawn in V under the city frame at dog_V.
    assert np.allclose(
        console.scene.h_dog.position[:2], (out.dog.x_m, out.dog.y_m), rtol=0.0, atol=DRAWN_TO_M
    )


def test_sliders_follow_parameter_changes_without_echoing_commands(rig):
    controller, console, run = rig
    controller.submit(
        Command("params", {"curvature_radius_m": 12.5, "tug_tension_n": 4.2}, who="mqtt:lab")
    )
    run(DT)
    commands = controller.counters["commands"]
    run(DT, panels=True)
    assert console.sliders["curvature_radius_m"].value == 12.5
    assert console.sliders["tug_tension_n"].value == pytest.approx(4.2)
    run(0.1)
    assert controller.counters["commands"] == commands  # setting a slider sent nothing


def test_zones_redraw_when_their_parameters_change(rig):
    controller, console, run = rig
    before = np.array(console.scene.h_reset_zone.points)
    controller.submit(Command("params", {"reset_buffer_m": 0.8}, who="t"))
    run(DT)
    after = np.array(console.scene.h_reset_zone.points)
    assert after.shape == before.shape
    assert np.abs(after[:, :, :2]).max() == pytest.approx(2.0 - 0.8)


def test_refused_commands_are_counted_and_the_console_survives(rig):
    controller, console, run = rig
    console._submit("reset", {}, 7, "Manual reset")  # no session is running: refused
    run(DT)
    assert controller.counters["refused"] == 1
    assert console.render_errors == 0
    refused = [e.data for _, e in controller.events_since(0) if e.kind == "command"]
    assert refused[-1]["who"] == "console:7"
    assert not refused[-1]["ok"]


def test_render_hz_is_capped():
    with pytest.raises(ValueError, match="render_hz"):
        Console(None, None, None, None, render_hz=60.0)  # type: ignore[arg-type]


def test_health_panel_shows_loop_and_broker(rig):
    controller, console, run = rig
    controller.submit(Command("session", {"action": "start", "participant": "p"}, who="t"))
    run(1.0, panels=True)
    text = console.m_health.content
    assert "Broker: in-process" in text
    assert "overruns" in text
    assert "Tracking: HMD" in text
    assert math.isfinite(controller.snapshot().session.elapsed_s)


def test_session_panel_shows_the_guidance_metrics(rig):
    controller, console, run = rig
    controller.submit(Command("session", {"action": "start", "participant": "p"}, who="t"))
    run(20.0, panels=True)
    figures = controller.snapshot().metrics
    assert figures["bips_per_100m"] is not None and figures["bips_per_100m"] > 0.0
    text = console.m_session.content
    assert f"BiPs/100 m **{figures['bips_per_100m']:.1f}**" in text
    assert "first BiP **" in text and "guidance → reset < 3 s **" in text
    assert "robot behind **" in text and "leash taut **" in text


def test_every_users_trail_is_kept_whether_or_not_anyone_follows_them(lab_assets):
    from controller.core.city import load_city
    from controller.core.room import load_room

    controller, _ = simulated_controller(
        SessionConfig(room="lab-6x6", task="explore", duration_s=600.0, users=2),
        room=load_room("lab-6x6"),
        city=load_city("city"),
    )
    console = serve(controller, "127.0.0.1", 0, state_rate_hz=90.0)
    console.stop_rendering()
    try:
        controller.submit(Command("session", {"action": "start", "participant": "p"}, who="t"))
        t = 100.0
        walked = []
        for _ in range(round(10.0 / DT)):
            t += DT
            controller.tick(t)
            console.render_once()
            walked.append(controller.snapshot().users[1].outputs.user_P)
        u2 = console._trails_of("u2")
        assert len(u2.p) > 10 and len(u2.v) > 10
        # Its newest point is where u2 is; the first user's trail is the shared scene's.
        assert np.allclose(u2.p.points()[-1, :2], walked[-1].xy, atol=0.06)
        assert "u1" not in console._user_trails and len(console.scene.trail_p) > 10
        # A new session starts every trail afresh.
        controller.submit(Command("session", {"action": "stop"}, who="t"))
        controller.submit(Command("session", {"action": "start", "participant": "q"}, who="t"))
        for _ in range(3):
            t += DT
            controller.tick(t)
            console.render_once()
        assert 1 <= len(u2.p) <= 2
        # A renderer that takes them (a browser's overlay following u2) draws them whole
        # on its next send.
        for _ in range(round(3.0 / DT)):
            t += DT
            controller.tick(t)
            console.render_once()
        console.scene.use_trails(u2)
        console.scene.send_trails()
        assert len(u2.p) > 10
        assert np.allclose(np.asarray(console.scene.h_trail_p.points), u2.p.segments())
    finally:
        console.stop()
