"""The console of a two-user demo in real headless Chromium: every user drawn; each browser
follows its own user."""

import io
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from PIL import Image

from tests.console.conftest import Demo

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def demo(lab_assets: tuple[Any, Any]) -> Iterator[Demo]:
    running = Demo(lab_assets, users=2)
    yield running
    running.close()


def test_two_users_drawn_and_one_followed(demo: Demo, open_console):
    page = open_console()
    scene = demo.console.scene
    frame = demo.until(
        lambda: (
            scene.frame is not None
            and scene.frame.others
            and scene.frame.others[0].user_P is not None
            and scene.frame
        ),
        what="the other user drawn",
    )
    assert frame.user_id == "u1" and [o.user_id for o in frame.others] == ["u2"]
    assert "u2" in scene._others, "u2's nodes (user, robot, dog) were not made"
    page.get_by_text("P-test-u2: BiPs", exact=False).wait_for()

    # Follow u2 with the dropdown in one browser, as an experimenter would; a second
    # browser keeps following u1.
    other = open_console()
    console = demo.console
    _choose(page, "u2")
    browser = demo.until(
        lambda: (
            console.browser_user(page.client_id) == "u2"
            and (b := console._browsers[page.client_id]).overlay is not None
            and b.overlay.frame is not None
            and b
        ),
        what="the first browser to follow u2",
    )
    overlay = browser.overlay
    assert overlay.frame.user_id == "u2"
    assert [o.user_id for o in overlay.frame.others] == ["u1"]
    # u2's trail so far, kept while nobody followed u2, not one started at the switch.
    assert overlay.trails is console._trails_of("u2") and len(overlay.trail_p) > 5
    # Nothing changed for the other browser: it draws the shared scene, which follows u1.
    assert console.browser_user(other.client_id) is None
    assert console._browsers[other.client_id].overlay is None
    assert scene.frame.user_id == "u1"
    assert _chosen(other) == "u1" and _chosen(page) == "u2"
    # Each browser's city is drawn through its own user's T_VP.
    assert overlay.frame.T_VP != scene.frame.T_VP

    def u2_position():
        out = demo.controller.snapshot().users[1].outputs
        drawn = overlay.frame.user_P
        return drawn is not None and abs(drawn.x_m - out.user_P.x_m) < 0.5

    demo.until(u2_position, what="the followed user at u2's position")

    # The manual reset goes to the followed user.
    button = page.get_by_role("button", name="Manual reset")
    for _attempt in range(5):  # an automatic reset in progress refuses it; try again
        since = demo.controller.snapshot().event_seq
        button.click()
        logged = demo.until(
            lambda s=since: [
                e
                for _, e in demo.controller.events_since(s)
                if e.kind == "command" and e.data.get("command") == "reset"
            ],
            what="the reset command",
        )
        if logged[0].data.get("ok"):
            assert logged[0].data.get("user") == "u2"
            break
        demo.until(
            lambda: demo.controller.snapshot().users[1].outputs.reset is None,
            what="u2's reset to end",
        )
    else:
        pytest.fail("the manual reset of u2 was never taken")

    # No user followed: every user drawn alike and no city; then back to the shared scene.
    _choose(page, "none")
    demo.until(
        lambda: overlay.frame.user_id == "" and not overlay.h_city.visible,
        what="the first browser to follow no one",
    )
    assert {o.user_id for o in overlay.frame.others} == {"u1", "u2"}
    # In the browsers themselves: the first shows no city (its own hidden frame shadows
    # the shared one, meshes and all), the second still does.
    mine, theirs = (_pixels(p) for p in (page, other))
    assert np.mean(np.any(np.abs(mine - theirs) > 40, axis=-1)) > 0.25
    _choose(page, "u1")
    demo.until(lambda: browser.overlay is None, what="the first browser back on the shared scene")
    assert scene.frame.user_id == "u1" and _chosen(other) == "u1"


def _choose(page, user):
    page.get_by_role("combobox", name="Follow user").click()
    page.get_by_role("option", name=user, exact=True).click()


def _pixels(page):
    png = page.locator("canvas").first.screenshot()
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int16)


def _chosen(page):
    return page.get_by_role("combobox", name="Follow user").input_value()
