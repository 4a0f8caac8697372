"""The console in a real browser: headless Chromium driven by Playwright.

Each test opens fresh browser windows on one running demo (module fixture);
state a test changes (e-stop, parameters) is put back or asserted relative
to the value before.
"""

from __future__ import annotations

import io
import math
import socket

import pytest
from PIL import Image

from controller.core.params import SCHEMA
from controller.ports.control import Command
from tests.waiting import wait_until

from .conftest import ARTIFACTS, Demo, slider_thumb

pytestmark = pytest.mark.browser

REQUIRED_SLIDERS = {
    "Curvature radius (m)": "curvature_radius_m",
    "Max rotation gain": "max_rotation_gain",
    "Min rotation gain": "min_rotation_gain",
    "Leash slack (m)": "leash_slack_m",
    "Tug tension (N)": "tug_tension_n",
    "Guidance trigger distance (m)": "guidance_trigger_distance_m",
    "Robot max speed (m/s)": "robot_max_speed_mps",
}


def _nudge(page, label, name, demo):
    """Press an arrow key on the slider; return (expected new value, who it should log)."""
    spec = SCHEMA[name]
    old = demo.controller.params.value(name)
    key, new = (
        ("ArrowRight", old + spec.step)
        if old + spec.step <= spec.hi
        else ("ArrowLeft", old - spec.step)
    )
    if name == "min_rotation_gain":  # must stay <= max_rotation_gain: go down
        key, new = "ArrowLeft", old - spec.step
    thumb = slider_thumb(page, label)

    def shows(value: float) -> bool:
        return math.isclose(float(thumb.get_attribute("aria-valuenow")), value, abs_tol=1e-9)

    # A key press can land while the panel re-renders (it rebuilds a slider when the
    # server's values arrive) and be lost: press again while the slider still shows the
    # old value, never once it shows the new one (so never two steps).
    for _ in range(6):
        thumb.focus()
        page.keyboard.press(key)
        try:
            wait_until(lambda: shows(new) or None, timeout_s=10.0, what="the slider to move")
            break
        except AssertionError:
            assert shows(old), thumb.get_attribute("aria-valuenow")
    return new


def test_each_required_slider_changes_the_controller_parameter(demo: Demo, open_console):
    page = open_console()
    for label, name in REQUIRED_SLIDERS.items():
        new = _nudge(page, label, name, demo)
        demo.until(
            lambda n=name, v=new: math.isclose(getattr(demo.controller.params, n), v, abs_tol=1e-9),
            what=f"{name} to become {new}",
        )
    changes = [e.data for _, e in demo.controller.events_since(0) if e.kind == "params"]
    whos = {d["who"] for d in changes}
    assert f"console:{page.client_id}" in whos
    assert set(REQUIRED_SLIDERS.values()) <= {n for d in changes for n in d["changes"]}


def test_a_second_browser_follows_the_first(demo: Demo, open_console):
    first = open_console()
    second = open_console()
    label, name = "Leash slack (m)", "leash_slack_m"
    new = _nudge(first, label, name, demo)
    demo.until(
        lambda: math.isclose(demo.controller.params.leash_slack_m, new),
        what="the controller to take the change",
    )
    thumb = slider_thumb(second, label)
    wait_until(
        lambda: math.isclose(float(thumb.get_attribute("aria-valuenow")), new),
        what="the second browser's slider to follow",
    )
    # A change from outside the console (MQTT, a test) shows in both browsers too.
    demo.controller.submit(Command("params", {"leash_slack_m": 1.5}, who="test"))
    for page in (first, second):
        t = slider_thumb(page, label)
        wait_until(
            lambda t=t: float(t.get_attribute("aria-valuenow")) == 1.5,
            what="both sliders to show an outside change",
        )


def test_manual_reset_starts_a_reset(demo: Demo, open_console):
    page = open_console()
    button = page.get_by_role("button", name="Manual reset")

    def manual_reset_started(since):
        return any(
            e.kind == "reset_start" and e.data.get("manual")
            for _, e in demo.controller.events_since(since)
        )

    def clear_of_walls() -> bool:
        # No reset, and the walker well inside: an automatic reset cannot start before
        # the click's command reaches the loop (a reset during a reset is refused).
        out = demo.controller.snapshot().outputs
        return out.reset is None and out.distance_to_boundary_m > 1.2

    def reset_ack(since):
        return next(
            (
                e.data
                for _, e in demo.controller.events_since(since)
                if e.kind == "command" and e.data.get("command") == "reset"
            ),
            None,
        )

    refusals = []
    for _attempt in range(6):  # an automatic reset may still win the race; try again
        demo.until(clear_of_walls, what="no reset in progress, 1.2 m from walls")
        since = demo.controller.snapshot().event_seq
        button.click()
        ack = demo.until(lambda s=since: reset_ack(s), what="the reset command to reach the loop")
        if not ack["ok"]:  # refused: an automatic reset started first
            refusals.append(ack["reason"])
            continue
        # Accepted: the next tick starts it (a liveness bound, not a timing figure).
        demo.until(lambda s=since: manual_reset_started(s), what="the accepted manual reset")
        break
    else:
        pytest.fail(f"Manual reset refused six times: {refusals}")
    commands = [
        e.data
        for _, e in demo.controller.events_since(0)
        if e.kind == "command" and e.data.get("command") == "reset"
    ]
    assert commands[-1]["who"] == f"console:{page.client_id}"
    # The event log (a folded panel) keeps the reset; the banner shows it only while it
    # lasts, a few seconds, which a console starved on a loaded machine can miss.
    page.get_by_text("reset (manual", exact=False).first.wait_for(state="attached")


def test_estop_stops_the_robot_latches_and_releases(demo: Demo, open_console):
    page = open_console()
    link = lambda: demo.lab.world.robot  # noqa: E731
    demo.until(lambda: link().commands != (0, 0), what="the robot to drive")
    page.get_by_role("button", name="E-stop", exact=True).click()
    demo.until(lambda: demo.controller.snapshot().estop, what="the e-stop to latch")
    page.locator('[data-estop="latched"]').wait_for()
    release = page.get_by_role("button", name="Release e-stop")
    release.wait_for()
    # The motors stay stopped while the participant keeps walking (about 1.5 s).
    ticks0 = demo.controller.loop_stats.ticks

    def stopped_for_135_ticks() -> bool:  # checked after every tick
        assert link().commands == (0, 0)
        return demo.controller.loop_stats.ticks >= ticks0 + 135

    demo.until(stopped_for_135_ticks, what="135 ticks under the e-stop")
    truth = demo.lab.robot_truth()
    assert abs(truth.left_mps) < 1e-6
    assert abs(truth.right_mps) < 1e-6
    assert demo.controller.snapshot().estop
    events = [e.data for _, e in demo.controller.events_since(0) if e.kind == "estop"]
    assert events[-1] == {"engaged": True, "who": f"console:{page.client_id}"}

    release.click()
    demo.until(lambda: not demo.controller.snapshot().estop, what="the release")
    page.locator('[data-estop="released"]').wait_for()

    # The keyboard shortcut: E, with the focus anywhere but a text field.
    page.mouse.click(300, 500)  # into the 3D view
    page.keyboard.press("e")
    demo.until(lambda: demo.controller.snapshot().estop, what="the e-stop key")
    page.get_by_role("button", name="Release e-stop").click()
    demo.until(lambda: not demo.controller.snapshot().estop, what="the release")


def test_page_renders_the_scene(demo: Demo, open_console):
    page = open_console()
    demo.until(lambda: demo.console.renders > 20, what="the console to render")
    page.get_by_text("SESSION RUNNING").or_(page.get_by_text("RESET IN PROGRESS")).wait_for()
    canvas = page.locator("canvas").first
    canvas.wait_for()
    # Close viser's "software WebGL" notice so the picture shows the scene.
    for close in page.locator(".mantine-Notification-closeButton").all():
        close.click()
    page.get_by_role("button", name="Top-down view").click()
    page.wait_for_timeout(500)  # let the camera settle (there is nothing to wait on)
    ARTIFACTS.mkdir(exist_ok=True)
    png = page.screenshot(path=str(ARTIFACTS / "console.png"))
    image = Image.open(io.BytesIO(png)).convert("RGB")
    scene = image.crop((0, 0, image.width // 2, image.height))  # left of the control panel
    colors = scene.getcolors(maxcolors=1 << 16)
    assert colors is None or len(colors) > 50, "the 3D view looks blank"
    # Room markings are drawn: the orange reset buffer is somewhere on screen.
    orange = [c for c in colors or [] if c[1][0] > 200 and 100 < c[1][1] < 180 and c[1][2] < 60]
    assert orange, "the reset buffer (orange) is not on screen"


def test_server_port_is_released_on_shutdown(lab_assets):
    running = Demo(lab_assets, start_session=False)
    port = running.console.port
    with socket.create_connection(("127.0.0.1", port), timeout=2.0):
        pass
    running.close()
    probe = socket.socket()
    try:
        assert probe.connect_ex(("127.0.0.1", port)) != 0
    finally:
        probe.close()
    with socket.socket() as server:
        server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        server.bind(("127.0.0.1", port))
        server.listen()
