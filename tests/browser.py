"""Headless Chromium for the tests that open a report: the system's /usr/bin/chromium driven
by playwright, with nothing that reaches the network (background updates, sync, QUIC);
``launched`` starts one (the ``browser`` fixture of ``conftest.py``) and ``open_page`` opens a
page in it, collecting what the page complains of."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-quic",
]


def sync_playwright():
    """playwright's ``sync_playwright``, or a skip naming what is missing."""
    if not CHROMIUM.exists():
        pytest.skip("/usr/bin/chromium is missing (apt-get install chromium)")
    try:
        from playwright.sync_api import sync_playwright as start
    except ImportError:
        pytest.skip("playwright is missing (pip install playwright)")
    return start


def launched() -> Iterator:
    """A headless Chromium browser, closed when the generator is (a fixture's body)."""
    start = sync_playwright()
    with start() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        yield b
        b.close()


def open_page(
    browser,
    url: str,
    *,
    width: int = 1280,
    height: int = 900,
    ready: str | None = None,
    timeout: int = 30000,
    on_request: Callable | None = None,
):
    """A new page of ``width`` x ``height`` pixels at ``url``, and the list its console errors
    and warnings and its uncaught errors are collected in.

    ``on_request`` is called with every request the page makes, from the first (the page's
    own); ``ready``, a JavaScript expression, is waited for (``timeout`` ms) after loading.
    """
    pg = browser.new_page(viewport={"width": width, "height": height})
    errors: list[str] = []
    pg.on("console", lambda m: errors.append(m.text) if m.type in ("error", "warning") else None)
    pg.on("pageerror", lambda e: errors.append(str(e)))
    if on_request is not None:
        pg.on("request", on_request)
    pg.goto(url)
    if ready is not None:
        pg.wait_for_function(ready, timeout=timeout)
    return pg, errors
