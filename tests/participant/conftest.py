"""Fixtures for the participant page: a live controller fed by the page, and Chromium.

The browser and the asset fixtures are the console's (Debian's chromium with
the flags DESIGN.md lists, through Playwright; never a downloaded browser).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import pytest

from controller.benches.xr import LiveXrRig
from tests.console.conftest import ARTIFACTS, Demo, browser, lab_assets

__all__ = ["ARTIFACTS", "Demo", "browser", "lab_assets"]


@pytest.fixture
def new_page(browser: Any) -> Iterator[Callable[..., Any]]:
    """A fresh browser context and page (closed after the test)."""
    contexts: list[Any] = []

    def open_page(url: str, **context_options: Any) -> Any:
        context = browser.new_context(viewport={"width": 640, "height": 480}, **context_options)
        contexts.append(context)
        page = context.new_page()
        page.set_default_timeout(60_000)
        page.goto(url)
        page.wait_for_function("window.ahg && window.ahg.ready")
        return page

    yield open_page
    for context in contexts:
        context.close()


@pytest.fixture
def still_rig(lab_assets: tuple[Any, Any]) -> Iterator[LiveXrRig]:
    """A controller that ticks only when the test says (so T_VP can be set to known values)."""
    rig = LiveXrRig(*lab_assets, run_loop=False)
    yield rig
    rig.close()


@pytest.fixture
def live_rig(lab_assets: tuple[Any, Any]) -> Iterator[LiveXrRig]:
    """A controller on its paced 90 Hz loop, tracking from the page (``--tracking xr``)."""
    rig = LiveXrRig(*lab_assets)
    yield rig
    rig.close()


@pytest.fixture
def still_rig2(lab_assets: tuple[Any, Any]) -> Iterator[LiveXrRig]:
    """:func:`still_rig` with two users, ``u1`` and ``u2``, each with their own page."""
    rig = LiveXrRig(*lab_assets, run_loop=False, users=2)
    yield rig
    rig.close()


@pytest.fixture
def live_rig2(lab_assets: tuple[Any, Any]) -> Iterator[LiveXrRig]:
    """:func:`live_rig` with two users, ``u1`` and ``u2``, tracked from their pages."""
    rig = LiveXrRig(*lab_assets, users=2)
    yield rig
    rig.close()
