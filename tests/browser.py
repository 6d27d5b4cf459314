"""Headless Chromium for the tests that open a report: the system's /usr/bin/chromium driven
by playwright, with nothing that reaches the network (background updates, sync, QUIC)."""

from __future__ import annotations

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
