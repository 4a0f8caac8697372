"""Fixtures for the console: a running simulated demo and a headless Chromium.

The demo runs as ``ahg demo`` does, except that the controller's asyncio loop
runs in a background thread (the test's thread drives Playwright's sync API).
Chromium is Debian's (``/usr/bin/chromium``, installed by ``.ci/run``) with
the flags of docs/architecture.md, "Testing notes"; Playwright never downloads a browser.
"""

from __future__ import annotations

import asyncio
import re
import shutil
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from controller.benches.browsers import CHROMIUM
from controller.benches.browsers import CHROMIUM_FLAGS as BENCH_FLAGS
from controller.ports.control import Command
from controller.sim.session import SessionConfig
from tests.waiting import DEADLINE_S, Signal, on_ticks

CHROMIUM_FLAGS = list(BENCH_FLAGS)
ARTIFACTS = Path(__file__).resolve().parents[2] / "artifacts"


class Demo:
    """A simulated lab behind a live controller ticking at 90 Hz, with its console.

    :meth:`until` waits on the demo's own signals: it re-checks its condition after
    every controller tick, every frame the console draws and every browser that
    connects (a page's state in the browser is polled: :func:`tests.waiting.wait_until`).
    """

    def __init__(
        self,
        assets: tuple[Any, Any],
        start_session: bool = True,
        record_dir: Path | None = None,
        users: int = 1,
    ) -> None:
        from console import serve
        from controller.runtime.lab import simulated_controller
        from controller.runtime.session_recorder import ControllerRecorder

        room, city = assets
        self.controller, self.lab = simulated_controller(
            SessionConfig(task="explore", duration_s=3600.0, users=users), room=room, city=city
        )
        # With record_dir, sessions are recorded as `ahg demo --record` does and the
        # recorder is the console's questionnaire sink.
        self.recorder = (
            None
            if record_dir is None
            else ControllerRecorder(record_dir, room=room, city=city.name, source="demo").attach(
                self.controller
            )
        )
        self.console = serve(self.controller, "127.0.0.1", 0, questionnaire=self.recorder)
        self.url = self.console.url
        self.changed = Signal()
        on_ticks(self.controller, self.changed)
        self.console.render_hooks.append(self.changed.notify)
        self.console.server.on_client_connect(self.changed.notify)
        self._loop = asyncio.new_event_loop()
        self._stop: asyncio.Event | None = None
        ready = threading.Event()

        async def main() -> None:
            self._stop = asyncio.Event()
            ready.set()
            await self.controller.run(self._stop)

        self._thread = threading.Thread(
            target=self._loop.run_until_complete,
            args=(main(),),
            name="test-controller-loop",
            daemon=True,
        )
        self._thread.start()
        ready.wait(5.0)
        if start_session:
            self.controller.submit(
                Command("session", {"action": "start", "participant": "P-test"}, who="test")
            )
            self.until(lambda: self.controller.snapshot().session.running, what="session start")

    def until(self, predicate: Callable[[], Any], timeout_s: float = DEADLINE_S, what: str = ""):
        """``predicate()``'s first truthy value, re-checked on the demo's signals (above)."""
        return self.changed.wait(predicate, timeout_s, what)

    def close(self) -> None:
        if self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(5.0)
        self._loop.close()
        self.console.stop()
        if self.recorder is not None:
            self.recorder.close()


@pytest.fixture(scope="session")
def lab_assets() -> tuple[Any, Any]:
    from controller.core.city import load_city
    from controller.core.room import load_room

    return load_room("lab-4x4"), load_city("city")


@pytest.fixture(scope="module")
def demo(lab_assets: tuple[Any, Any]) -> Iterator[Demo]:
    running = Demo(lab_assets)
    yield running
    running.close()


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    """One Chromium per test module. Not session-wide: while Playwright's sync API is
    open its event loop counts as running in this thread, and later tests that call
    ``asyncio.run`` would fail."""
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.fail(
            "browser tests need Playwright's Python package (pip install '.[test]'); "
            "deselect them with -m 'not browser'"
        )
    if shutil.which(CHROMIUM) is None:
        pytest.fail(
            f"browser tests need Debian's chromium at {CHROMIUM} "
            "(apt-get install chromium); deselect them with -m 'not browser'"
        )
    with sync_playwright() as playwright:
        chromium = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_FLAGS)
        yield chromium
        chromium.close()


@pytest.fixture
def open_console(browser: Any, demo: Demo) -> Iterator[Callable[[], Any]]:
    """Open a new browser window (its own context) on the demo's console; closed after."""
    contexts: list[Any] = []

    def open_page() -> Any:
        before = set(demo.console.server.get_clients())
        context = browser.new_context(viewport={"width": 960, "height": 720})
        contexts.append(context)
        page = context.new_page()
        page.set_default_timeout(60_000)  # a loaded 2-core machine: software WebGL is slow
        page.goto(demo.url)
        page.get_by_text("Curvature radius (m)").wait_for()
        page.get_by_role("button", name="E-stop", exact=True).wait_for()
        new = demo.until(
            lambda: set(demo.console.server.get_clients()) - before,
            what="the browser to register with the server",
        )
        page.client_id = next(iter(new))  # type: ignore[attr-defined]
        return page

    yield open_page
    for context in contexts:
        context.close()


def gui_row(page: Any, label: str) -> Any:
    """The row of the GUI input labelled exactly ``label`` (viser's ``<label for>`` does not
    point at the input, so go up from the label to its row)."""
    exact = re.compile(f"^{re.escape(label)}$")
    return (
        page.locator("label")
        .filter(has_text=exact)
        .first.locator("xpath=ancestor::div[contains(@class, 'mantine-Flex-root')][1]")
    )


def open_folder(page: Any, title: str) -> None:
    """Expand the collapsed GUI folder titled exactly ``title``."""
    page.get_by_text(title, exact=True).click()


def slider_thumb(page: Any, label: str) -> Any:
    """The slider thumb of the GUI input labelled exactly ``label``."""
    exact = re.compile(f"^{re.escape(label)}$")
    target = page.locator("label").filter(has_text=exact).first.get_attribute("for")
    return page.locator(f'[id="{target}"]').get_by_role("slider")
