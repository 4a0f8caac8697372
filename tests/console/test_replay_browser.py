"""``ahg replay`` end to end: a recording made with ``ahg sim --record``, replayed by the
command in its own process, scrubbed in a real browser."""

from __future__ import annotations

import io
import math
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from PIL import Image

from controller.study.replay import Timeline
from tests.waiting import wait_until

from .conftest import ARTIFACTS, gui_row

pytestmark = pytest.mark.browser

ROOT = Path(__file__).resolve().parents[2]
POSE = re.compile(r"User \(P\): x (-?\d+\.\d+) m, y (-?\d+\.\d+) m, yaw (-?\d+\.\d+)°")


def _ahg(*args: str, **kwargs) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "controller", *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kwargs,
    )


@pytest.fixture(scope="module")
def replayed(tmp_path_factory):
    path = tmp_path_factory.mktemp("replay") / "session.mcap"
    sim = _ahg("sim", "--record", str(path), "--duration-s", "20", "--participant", "P-replay")
    _, err = sim.communicate(timeout=60)
    assert sim.returncode == 0, err
    server = _ahg("replay", str(path), "--port", "0")
    try:
        line = server.stdout.readline()
        match = re.match(r"Console: (http://\S+)", line)
        assert match, f"no URL in {line!r}: {server.stderr.read() if server.poll() else ''}"
        yield match.group(1), path, server
    finally:
        if server.poll() is None:
            server.send_signal(signal.SIGINT)
            server.wait(10)


def _state_text(page) -> str:
    return page.get_by_text("User (P):").inner_text()


def test_scrubbing_shows_the_recorded_pose_at_that_time(replayed, browser):
    url, path, server = replayed
    timeline = Timeline.open(path)
    context = browser.new_context(viewport={"width": 960, "height": 720})
    try:
        page = context.new_page()
        page.set_default_timeout(20_000)
        page.goto(url)
        header = page.locator('[data-replay="header"]')
        header.wait_for()
        assert "Replay of session.mcap" in header.inner_text()
        assert "participant P-replay, condition haptics, recorded at" in header.inner_text()
        # No live controls in a replay.
        for live in ("E-stop", "Manual reset", "Start session"):
            assert page.get_by_role("button", name=live, exact=True).count() == 0
        assert page.get_by_role("slider").count() == 1  # the time slider; no tuning sliders

        # Scrub: type a time into the slider's box.
        box = gui_row(page, "Time (s)").locator("input.mantine-NumberInput-input")
        box.fill("7.5")
        box.press("Enter")
        wait_until(
            lambda: "t = 7.50 s" in _state_text(page),
            timeout_s=15,
            what="the replay to show t = 7.5 s",
        )
        shown = POSE.search(_state_text(page))
        assert shown, _state_text(page)
        want = timeline.state_at(7.5).user_P
        assert float(shown.group(1)) == pytest.approx(want.x_m, abs=6e-4)
        assert float(shown.group(2)) == pytest.approx(want.y_m, abs=6e-4)
        assert float(shown.group(3)) == pytest.approx(math.degrees(want.yaw_rad), abs=0.06)

        # Play moves the time on; Pause stops it.
        page.get_by_role("button", name="Play").click()
        page.get_by_role("button", name="Pause").click(timeout=15_000)
        text = _state_text(page)
        t_after = float(re.search(r"t = (\d+\.\d+) s", text).group(1))
        assert t_after > 7.5

        for close in page.locator(".mantine-Notification-closeButton").all():
            close.click()
        header.scroll_into_view_if_needed()  # the picture shows the header and the state
        page.wait_for_timeout(500)  # let a frame render (there is nothing to wait on)
        ARTIFACTS.mkdir(exist_ok=True)
        png = page.screenshot(path=str(ARTIFACTS / "replay.png"))
        scene = Image.open(io.BytesIO(png)).convert("RGB")
        colors = scene.crop((0, 0, scene.width // 2, scene.height)).getcolors(1 << 16)
        assert colors is None or len(colors) > 50, "the 3D view looks blank"
    finally:
        context.close()
    server.send_signal(signal.SIGINT)
    assert server.wait(10) == 0
