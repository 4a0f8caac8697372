"""The participant page in headless Chromium: it renders the city, follows T_VP, runs a
WebXR session on an emulated headset (IWER) whose poses reach a real Controller, serves
over TLS, and stores the end-of-session questionnaire in the recording."""

from __future__ import annotations

import io
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image

from controller.benches.xr import LiveXrRig, enter_emulated_vr
from controller.core.frames import Pose2, Transform2, wrap_angle
from controller.io.recorder import read_recording
from controller.ports.control import Command
from controller.study.questionnaire import SSQ_ITEMS
from tests.waiting import Signal, on_ticks

from .conftest import ARTIFACTS, Demo

pytestmark = pytest.mark.browser

# On the street y = 40 between the intersections x = 0 and x = 40, looking along it.
A = Transform2(0.0, 20.0, 40.0)
HMD = Pose2(0.2, -0.1, 0.05)


def show(rig: LiveXrRig, page: Any, T_VP: Transform2, hmd: Pose2) -> np.ndarray:
    """Tick the controller once with ``hmd`` tracked and ``T_VP`` set; the canvas once the
    page has drawn that tick."""
    # A first tick takes the move to ``hmd`` (redirection may turn the city on a head turn);
    # the second, standing still, injects nothing, so the page gets exactly ``T_VP``.
    rig.source.offer("hmd", hmd, time.time())
    rig.controller.tick(time.monotonic())
    rig.controller.state = rig.controller.state._replace(T_VP=T_VP)
    rig.source.offer("hmd", hmd, time.time())
    rig.controller.tick(time.monotonic())
    snap = rig.controller.snapshot()
    assert snap.outputs is not None
    assert snap.outputs.T_VP._values() == pytest.approx(T_VP._values())
    t_s = snap.t_s
    page.wait_for_function(f"ahg.frame && ahg.frame.t_s === {t_s!r}")
    rendered = page.evaluate("ahg.rendered")
    page.wait_for_function(f"ahg.rendered > {rendered + 1}")  # drawn after the frame arrived
    return canvas(page)


def canvas(page: Any) -> np.ndarray:
    png = page.locator("canvas").screenshot()
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int16)


def diff(a: np.ndarray, b: np.ndarray) -> float:
    """Fraction of pixels that differ by more than 24 levels in some channel."""
    return float((np.abs(a - b).max(axis=2) > 24).mean())


def test_page_renders_the_city(still_rig: LiveXrRig, new_page: Any) -> None:
    page = new_page(still_rig.url)
    img = show(still_rig, page, A, HMD)
    colours = len(np.unique(img.reshape(-1, 3), axis=0))
    assert colours > 50, f"the canvas looks blank ({colours} colours)"
    page.evaluate("ahg.scene.getObjectByName('city').visible = false")
    rendered = page.evaluate("ahg.rendered")
    page.wait_for_function(f"ahg.rendered > {rendered + 1}")
    without = canvas(page)
    # Buildings, streets and sidewalks fill most of a street-level view.
    assert diff(img, without) > 0.4
    ARTIFACTS.mkdir(exist_ok=True)
    Image.fromarray(img.astype(np.uint8)).save(ARTIFACTS / "participant-page.png")


def test_view_follows_t_vp(still_rig: LiveXrRig, new_page: Any) -> None:
    page = new_page(still_rig.url)
    view_a = show(still_rig, page, A, HMD)
    expected = A.apply_pose(HMD)
    seen = page.evaluate("ahg.viewInV()")
    assert seen["x"] == pytest.approx(expected.x_m, abs=1e-6)
    assert seen["y"] == pytest.approx(expected.y_m, abs=1e-6)
    assert seen["z"] == pytest.approx(1.6, abs=1e-6)
    assert wrap_angle(seen["yaw_rad"] - expected.yaw_rad) == pytest.approx(0.0, abs=1e-6)
    # The same virtual pose through another T_VP and another room pose: the same view.
    D = Transform2(0.7, 0.4, -0.3)  # a rigid motion of the user in the room
    hmd_b = D.apply_pose(HMD)
    B = A.compose(D.inverse())
    view_b = show(still_rig, page, B, hmd_b)
    ARTIFACTS.mkdir(exist_ok=True)
    for name, img in (("a", view_a), ("b", view_b)):
        Image.fromarray(img.astype(np.uint8)).save(ARTIFACTS / f"participant-view-{name}.png")
    assert diff(view_a, view_b) < 0.01, "same virtual pose, different view"
    # A different T_VP (the city turned by 10 degrees about the user): a different view.
    C = A.rotated_about(math.radians(10.0), *A.apply(HMD.x_m, HMD.y_m))
    view_c = show(still_rig, page, C, HMD)
    assert diff(view_a, view_c) > 0.05, "the view did not follow T_VP"


def test_boundary_shows_only_during_a_reset(lab_assets: tuple[Any, Any], new_page: Any) -> None:
    demo = Demo(lab_assets)
    import participant

    xr = participant.serve(demo.controller, "127.0.0.1", 0)
    try:
        page = new_page(xr.url)
        # The simulated walker resets at walls on its own: start between two resets.
        page.wait_for_function(
            "ahg.frame && ahg.frame.redirection.reset === null && "
            "!ahg.scene.getObjectByName('boundary').visible",
            timeout=60_000,
        )
        demo.controller.submit(Command("reset", {}, who="test"))
        # The boundary and the turn prompt appear with the reset, and go with it.
        page.wait_for_function(
            "ahg.frame.redirection.reset !== null && "
            "ahg.scene.getObjectByName('boundary').visible && "
            "ahg.scene.getObjectByName('turn-arrow').visible"
        )
        assert page.evaluate("ahg.scene.getObjectByName('dog').visible") is True
        page.wait_for_function(
            "ahg.frame.redirection.reset === null && "
            "!ahg.scene.getObjectByName('boundary').visible && "
            "!ahg.scene.getObjectByName('turn-arrow').visible",
            timeout=60_000,
        )
    finally:
        xr.stop()
        demo.close()


def test_webxr_session_poses_reach_the_controller(live_rig: LiveXrRig, new_page: Any) -> None:
    ticked = Signal()  # the controller's ticks: where page poses show
    on_ticks(live_rig.controller, ticked)
    page = new_page(live_rig.url + "?emulate=quest3")
    enter_emulated_vr(page)
    theta = 0.6  # the emulated head turned left by 0.6 rad about XR's +y (up)
    page.evaluate(
        f"""() => {{
        const d = ahg.emulatedDevice;
        d.position.set(0.8, 1.7, -0.5);
        d.quaternion.set(0, {math.sin(theta / 2)}, 0, {math.cos(theta / 2)});
        d.controllers.right.position.set(0.5, 1.1, -0.9);
    }}"""
    )

    def hmd() -> Any:
        snap = live_rig.controller.snapshot()
        pose = snap.tracking.hmd
        return snap if pose is not None and abs(pose.x_m - 0.8) < 1e-6 else None

    snap = ticked.wait(hmd, what="the emulated headset pose in the controller's tracking")
    # XR (x, y, z) with y up and -z ahead is P (x, -z, y); XR's -z is P's +y (yaw pi/2).
    pose = snap.tracking.hmd
    assert pose.y_m == pytest.approx(0.5, abs=1e-6)
    assert wrap_angle(pose.yaw_rad - (math.pi / 2 + theta)) == pytest.approx(0.0, abs=1e-5)
    assert live_rig.xr.latest["hmd"].position_m[2] == pytest.approx(1.7, abs=1e-6)

    # The right controller is the leash handle.
    # The first leash pose may predate the moved controller: wait for the moved one. The grip pose
    # sits a few centimetres from IWER's controller origin.
    def moved_leash() -> Any:
        leash = live_rig.controller.snapshot().tracking.leash
        return (
            leash
            if leash is not None and math.dist((leash.x_m, leash.y_m), (0.5, 0.9)) < 0.1
            else None
        )

    leash = ticked.wait(moved_leash, what="the leash pose at the moved right controller")
    sent_right = live_rig.xr.latest["right"].pose2()
    assert (leash.x_m, leash.y_m) == pytest.approx((sent_right.x_m, sent_right.y_m), abs=1e-9)
    # The controller ticks on these poses as fresh tracking.
    ticked.wait(lambda: live_rig.controller.snapshot().tracking_ok, what="tracking_ok")
    sent = page.evaluate("ahg.posesSent")
    page.wait_for_function(f"ahg.posesSent > {sent + 20}", timeout=60_000)  # more XR frames
    assert live_rig.xr.figures().rejected == 0


def test_page_over_tls(lab_assets: tuple[Any, Any], new_page: Any, tmp_path: Path) -> None:
    rig = LiveXrRig(*lab_assets, tls=True, cert_dir=tmp_path)
    try:
        assert rig.url.startswith("https://")
        page = new_page(rig.url, ignore_https_errors=True)
        assert page.evaluate("window.isSecureContext") is True
        assert page.evaluate("'xr' in navigator") is True
        assert page.evaluate("ahg.frames") > 0  # the WebSocket (wss) works
    finally:
        rig.close()


def test_questionnaire_at_the_end_is_stored(
    lab_assets: tuple[Any, Any], new_page: Any, tmp_path: Path
) -> None:
    import participant

    demo = Demo(lab_assets, record_dir=tmp_path)
    xr = participant.serve(demo.controller, "127.0.0.1", 0, questionnaire=demo.recorder)
    try:
        page = new_page(xr.url)
        page.wait_for_function("ahg.frame.session.running")
        assert page.locator("#form").is_hidden()
        demo.controller.submit(Command("session", {"action": "stop"}, who="test"))
        page.locator("#form").wait_for(state="visible")
        presence = [5, 6, 4, 7, 3, 6]
        ssq_post = [1, 0, 2, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0]
        for i, v in enumerate(presence):
            page.locator(f'input[name="presence-{i}"][value="{v}"]').check()
        for i, v in enumerate(ssq_post):
            page.locator(f'input[name="ssq_post-{i}"][value="{v}"]').check()
        page.get_by_role("button", name="Save").click()
        page.wait_for_function("ahg.saved !== null")
        assert page.evaluate("ahg.saved.ok") is True, page.evaluate("ahg.saved")
        target = demo.recorder.questionnaire_target()
        assert target is not None
        recording = read_recording(target.path)
        stored = {q["kind"]: q for q in recording.questionnaires}
        assert stored["presence"]["items"] == presence
        assert stored["ssq_post"]["items"] == ssq_post
        assert stored["presence"]["who"] == "participant:u1"
        assert "ssq_pre" not in stored
        assert len(SSQ_ITEMS) == len(ssq_post)
    finally:
        xr.stop()
        demo.close()


def test_estop_notice_in_front_of_the_eyes(still_rig: LiveXrRig, new_page: Any) -> None:
    page = new_page(still_rig.url)
    show(still_rig, page, A, HMD)
    assert page.evaluate("ahg.scene.getObjectByName('notice').visible") is False
    for engage, expected in ((True, "E-STOP: please stand still"), (False, "")):
        still_rig.controller.submit(Command("estop", {"engage": engage}, who="test"))
        still_rig.controller.tick(time.monotonic())
        t_s = still_rig.controller.snapshot().t_s
        page.wait_for_function(f"ahg.frame && ahg.frame.t_s === {t_s!r}")
        assert page.evaluate("ahg.notice") == expected
        visible = page.evaluate("ahg.scene.getObjectByName('notice').visible")
        assert visible is bool(expected)


# --- a second user: their own page -------------------------------------------------------------


def test_second_users_page_follows_their_t_vp(still_rig2: LiveXrRig, new_page: Any) -> None:
    rig = still_rig2
    page = new_page(rig.url + "u2/")
    assert page.evaluate("ahg.user") == "u2"
    assert page.evaluate("ahg.hello.user") == "u2"
    hmd = {"u1": HMD, "u2": Pose2(-0.9, 0.6, 2.2)}
    T_VP = {"u1": A, "u2": Transform2(-0.4, 40.0, 20.0)}
    controller = rig.controller
    controller.submit(Command("session", {"action": "start", "participant": "p"}, who="test"))
    for _ in range(2):  # the move first, then standing still: exactly these T_VP
        for k, user in enumerate(("u1", "u2")):
            rig.sources[user].offer("hmd", hmd[user], time.time())
            controller.set_state(k, controller.states[k]._replace(T_VP=T_VP[user]))
        controller.tick(time.monotonic())
    snap = controller.snapshot()
    assert snap.users[1].outputs.T_VP._values() == pytest.approx(T_VP["u2"]._values())
    page.wait_for_function(f"ahg.frame && ahg.frame.t_s === {snap.t_s!r}")
    rendered = page.evaluate("ahg.rendered")
    page.wait_for_function(f"ahg.rendered > {rendered + 1}")
    expected = T_VP["u2"].apply_pose(hmd["u2"])
    seen = page.evaluate("ahg.viewInV()")
    assert seen["x"] == pytest.approx(expected.x_m, abs=1e-6)
    assert seen["y"] == pytest.approx(expected.y_m, abs=1e-6)
    assert wrap_angle(seen["yaw_rad"] - expected.yaw_rad) == pytest.approx(0.0, abs=1e-6)
    # Not u1's view: u1 stands elsewhere in the city.
    other = T_VP["u1"].apply_pose(hmd["u1"])
    assert math.dist((seen["x"], seen["y"]), (other.x_m, other.y_m)) > 5.0
    # u2's reset shows u2's boundary; u1's page stays without one.
    page_u1 = new_page(rig.url + "u1/")
    controller.submit(Command("reset", {"user": "u2"}, who="test"))
    for user in ("u1", "u2"):
        rig.sources[user].offer("hmd", hmd[user], time.time())
    controller.tick(time.monotonic())
    snap = controller.snapshot()
    assert snap.users[1].outputs.reset is not None and snap.users[0].outputs.reset is None
    for p in (page, page_u1):
        p.wait_for_function(f"ahg.frame && ahg.frame.t_s === {snap.t_s!r}")
    assert page.evaluate("ahg.scene.getObjectByName('boundary').visible") is True
    assert page_u1.evaluate("ahg.scene.getObjectByName('boundary').visible") is False


def test_second_users_webxr_poses_are_theirs(live_rig2: LiveXrRig, new_page: Any) -> None:
    rig = live_rig2
    ticked = Signal()
    on_ticks(rig.controller, ticked)
    page = new_page(rig.url + "u2/?emulate=quest3")
    enter_emulated_vr(page)
    page.evaluate("ahg.emulatedDevice.position.set(-1.3, 1.7, -0.4)")

    def u2_hmd() -> Any:
        user = rig.controller.snapshot().users[1]
        pose = user.tracking.hmd
        return user if pose is not None and abs(pose.x_m + 1.3) < 1e-6 else None

    user = ticked.wait(u2_hmd, what="u2's emulated headset pose in u2's tracking")
    assert user.user_id == "u2"
    assert user.tracking.hmd.y_m == pytest.approx(0.4, abs=1e-6)
    ticked.wait(lambda: rig.controller.snapshot().users[1].tracking_ok, what="u2 tracking_ok")
    snap = rig.controller.snapshot()
    assert snap.users[0].tracking.hmd is None  # nothing reached u1
    assert not snap.users[0].tracking_ok
    assert rig.xr.poses_by_user["u1"]["hmd"] == 0
    assert rig.xr.poses_by_user["u2"]["hmd"] > 0
    assert rig.xr.figures().rejected == 0


def test_clock_offset_comes_from_the_worker(still_rig: LiveXrRig, new_page: Any) -> None:
    """The page's clock sync runs in a worker (clock-worker.js, its own /clock socket), so a
    reply does not wait for the render loop; one host: the true offset is 0, and the
    applied one is within half the accepted round trip (at most 1.5x the shortest)."""
    page = new_page(still_rig.url + "u1/")
    page.wait_for_function("ahg.clockSource === 'worker' && ahg.workerSyncs >= 8", timeout=60_000)
    offset_s, rtt_s, errors = page.evaluate("[ahg.clockOffsetS, ahg.rttS, ahg.errors]")
    assert errors == []
    assert abs(offset_s) <= 0.75 * rtt_s + 0.001


def test_each_page_shows_the_other_user_and_their_dog_where_they_are(
    still_rig2: LiveXrRig, new_page: Any
) -> None:
    """u1's page draws u2 as an avatar and u2's robot as u2's dog, each at its place in the
    room mapped through u1's own T_VP (docs/xr.md, "Several users"): the frame's
    ``others`` is the vr/others payload, and the page puts the bodies where it says."""
    rig = still_rig2
    controller = rig.controller
    page = new_page(rig.url + "u1/")
    # u2 stands 2.5 m in front of u1 and u2's robot 1.6 m ahead, a little to the left,
    # so both are in u1's first-person view; u1's own robot is behind u1.
    ahead = Transform2(HMD.yaw_rad, HMD.x_m, HMD.y_m)
    hmd = {"u1": HMD, "u2": ahead.apply_pose(Pose2(2.5, 0.0, math.pi))}
    robot = {
        "u1": ahead.apply_pose(Pose2(-1.0, 0.0, 0.0)),
        "u2": ahead.apply_pose(Pose2(1.6, 0.4, 1.0)),
    }
    T_VP = {"u1": A, "u2": Transform2(-0.4, 40.0, 20.0)}
    controller.submit(Command("session", {"action": "start", "participant": "p"}, who="test"))
    for _ in range(2):  # the move first, then standing still: exactly these T_VP
        for k, user in enumerate(("u1", "u2")):
            rig.sources[user].offer("hmd", hmd[user], time.time())
            rig.sources[user].offer("robot", robot[user], time.time())
            controller.set_state(k, controller.states[k]._replace(T_VP=T_VP[user]))
        controller.tick(time.monotonic())
    snap = controller.snapshot()
    T_u1 = snap.users[0].outputs.T_VP
    assert T_u1._values() == pytest.approx(A._values())
    page.wait_for_function(f"ahg.frame && ahg.frame.t_s === {snap.t_s!r}")
    rendered = page.evaluate("ahg.rendered")
    page.wait_for_function(f"ahg.rendered > {rendered + 1}")

    expected = {"avatar": T_u1.apply_pose(hmd["u2"]), "dog": T_u1.apply_pose(robot["u2"])}
    bodies = page.evaluate("ahg.frame.others.bodies")
    assert [(b["user"], b["kind"]) for b in bodies] == [("u2", "avatar"), ("u2", "dog")]
    for b in bodies:
        want = expected[b["kind"]]
        assert b["position"][:2] == pytest.approx([want.x_m, want.y_m], abs=1e-6)
        assert wrap_angle(b["yaw_rad"] - want.yaw_rad) == pytest.approx(0.0, abs=1e-6)
    for kind, want in expected.items():
        visible, x, y, yaw = page.evaluate(
            f"(() => {{ const o = ahg.scene.getObjectByName('{kind}-u2');"
            " return [o.visible, o.position.x, o.position.y, o.rotation.z]; })()"
        )
        assert visible is True
        assert (x, y) == pytest.approx((want.x_m, want.y_m), abs=1e-5)
        assert wrap_angle(yaw - want.yaw_rad) == pytest.approx(0.0, abs=1e-5)
    # Not u1 themselves, and not in u2's own city place: u2 is drawn beside u1 in u1's city.
    assert page.evaluate("ahg.scene.getObjectByName('avatar-u1') === undefined") is True
    assert math.dist(expected["avatar"].xy, T_VP["u2"].apply_pose(hmd["u2"]).xy) > 5.0
    # And in the picture: the two bodies are in u1's view (hiding them changes it).
    shown = canvas(page)
    page.evaluate("ahg.scene.getObjectByName('others').visible = false")
    rendered = page.evaluate("ahg.rendered")
    page.wait_for_function(f"ahg.rendered > {rendered + 1}")
    assert diff(shown, canvas(page)) > 0.01
