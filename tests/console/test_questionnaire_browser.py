"""The questionnaire form in a real browser: the scores land in the session's recording."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from controller.io.recorder import read_recording
from controller.ports.control import Command
from controller.study.questionnaire import SSQ_ITEMS
from tests.waiting import wait_until

from .conftest import Demo, gui_row, open_folder

pytestmark = pytest.mark.browser

PRESENCE = [5, 6, 4, 7, 5, 3]
SSQ_PRE = [i % 2 for i in range(16)]


@pytest.fixture(scope="module")
def recorded_demo(lab_assets, tmp_path_factory) -> Iterator[Demo]:
    running = Demo(lab_assets, record_dir=tmp_path_factory.mktemp("sessions"))
    # The city costs headless Chromium's software WebGL most of each frame, and every
    # Playwright action waits for a frame: draw the room only (this test is about forms).
    for layer, box in running.console.scene.layer_boxes.items():
        if layer.startswith("City"):
            box.value = False
    yield running
    running.close()


FILL_JS = """async ([labels, values]) => {
    // What typing does to a React-controlled input: set the native value, fire "input".
    // A pause between fields: viser's client sends every GUI change (and button click)
    // through one 50 ms throttle that keeps only the latest message, so changes to
    // several fields within 50 ms would reach the server as the last one only.
    const setter = Object.getOwnPropertyDescriptor(HTMLInputElement.prototype, "value").set;
    for (let i = 0; i < labels.length; i++) {
        const el = [...document.querySelectorAll("label")].find(l => l.textContent === labels[i]);
        const input = el.closest(".mantine-Flex-root").querySelector("input");
        await new Promise(resolve => setTimeout(resolve, 80));
        setter.call(input, values[i]);
        input.dispatchEvent(new Event("input", {bubbles: true}));
    }
    await new Promise(resolve => setTimeout(resolve, 80));
}"""


def _fill(page, labels, values):
    """Fill many fields in one page call (a Playwright ``fill`` per field waits for a
    rendered frame each, about 0.5 s in software WebGL)."""
    page.evaluate(FILL_JS, [list(labels), [str(v) for v in values]])


def test_form_stores_the_entered_scores_in_the_recording(recorded_demo: Demo, browser):
    demo = recorded_demo
    context = browser.new_context(viewport={"width": 960, "height": 900})
    try:
        page = context.new_page()
        page.set_default_timeout(20_000)
        page.goto(demo.url)
        open_folder(page, "Questionnaire")
        page.get_by_text("For participant P-test").wait_for()
        open_folder(page, "Presence (1 low - 7 high)")
        open_folder(page, "SSQ before (0 none - 3 severe)")
        presence_labels = [f"Presence item {i}" for i in range(1, 7)]
        ssq_labels = [f"Before: {name}" for name in SSQ_ITEMS]
        save = page.get_by_role("button", name="Save questionnaire")

        # A bad value: a notification names the item and nothing is stored.
        _fill(page, presence_labels, [*PRESENCE[:2], 9, *PRESENCE[3:]])
        save.click()
        page.get_by_text("Presence: item 3: 9 is outside 1-7").wait_for()

        gui_row(page, presence_labels[2]).locator("input").fill(str(PRESENCE[2]))
        page.wait_for_timeout(80)  # see FILL_JS
        _fill(page, ssq_labels, SSQ_PRE)
        save.click()
        page.get_by_text("Questionnaire saved").wait_for()
        wait_until(
            lambda: gui_row(page, "Presence item 1").locator("input").input_value() == "",
            what="the form to clear",
        )
    finally:
        context.close()
    path = demo.recorder.questionnaire_target().path
    demo.controller.submit(Command("session", {"action": "stop"}, who="test"))
    demo.until(lambda: not demo.controller.snapshot().session.running, what="session stop")
    demo.recorder.close()  # the file is finished
    recording = read_recording(path)
    assert recording.session["participant_id"] == "P-test"
    stored = {q["kind"]: q for q in recording.questionnaires}
    assert set(stored) == {"presence", "ssq_pre"}  # nothing invented for the SSQ after
    assert stored["presence"]["items"] == PRESENCE
    assert stored["presence"]["scores"]["mean"] == pytest.approx(sum(PRESENCE) / 6)
    assert stored["ssq_pre"]["items"] == SSQ_PRE
    assert stored["presence"]["who"].startswith("console:")
