"""The report at 10,000 targets in headless Chromium, from ``file://``: the page shows a page of
rows, filters, sorts and pages over all of them, and a row far down the table shows *its*
target's clips, loaded from its clip file when it is shown (and no other file before).

The 10,000 rows are cheap: four real clips, cut to a second and encoded once, are reused with
each target's own name in its clips' metadata (what the player's caption shows), so the test
checks which target's data arrived without encoding 20,000 clips.
"""

from __future__ import annotations

import dataclasses

import pytest
from browser import CHROMIUM, CHROMIUM_ARGS, sync_playwright
from report_files import page_meta

from viz.report import PAGE_ROWS, TARGETS_PER_FILE, PlayerClip, ReportWriter, encode_player

N = 10_000
LABELS = ("run_normal_001", "walk-turn-left_normal_001", "wave-right-hand_normal_001", "walk_normal_002")
WARNED = 7  # every 7th target has a fit residual that calls for a warning
FAR = 7_345  # a target in the middle of a far clip file


def _cut(m, frames: int = 30) -> PlayerClip:
    """A real clip's first ``frames`` frames, for the player (no curves: they are the same
    size whatever the clip, and tested on whole clips in test_viz)."""
    full = PlayerClip.from_motion(m)
    return dataclasses.replace(full, positions=full.positions[:frames])


def _named(enc, name: str):
    return dataclasses.replace(enc, meta=enc.meta | {"name": name})


@pytest.fixture(scope="module")
def big_report(clip, tmp_path_factory):
    bs = [encode_player(_cut(clip(label))) for label in LABELS]
    w = ReportWriter(tmp_path_factory.mktemp("scale") / "report", "10,000 targets", {"name": "scale"},
                     [("walk_normal_001", "walk_elderly_001")],
                     example_clips=[(_cut(clip("walk_normal_001")), _cut(clip("walk_elderly_001")))])  # fmt: skip
    for i in range(N):
        b = bs[i % len(bs)]
        row = {"target": f"t{i:05d}", "tags": f"content:{LABELS[i % len(LABELS)].split('_')[0]}",
               "status": "computed", "fit_residual": 5.0 if i % WARNED == 0 else 0.001 * (i % 500),
               "length_ratio": 1.0 + i / N, "title": f"t{i:05d} → scale"}  # fmt: skip
        w.add(row, {"b": _named(b, f"B of t{i:05d}"), "bp": _named(b, f"B' of t{i:05d}")})
    return w.close()


@pytest.fixture(scope="module")
def browser():
    start = sync_playwright()
    with start() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        yield b
        b.close()


def _wait_shown(pg, i: int) -> None:
    pg.wait_for_function(f"document.getElementById('view').dataset.shown === '{i}:4'", timeout=20000)


def test_a_report_of_10000_targets_pages_and_loads_each_targets_clips(big_report, browser):
    page = big_report
    meta = page_meta(page)
    assert len(meta["rows"]) == N and meta["files"] == N // TARGETS_PER_FILE
    assert "data" not in meta["targets"][0] and page.stat().st_size < 4 * 2**20  # the clips are not in the page
    pg = browser.new_page(viewport={"width": 1280, "height": 1000})
    errors, requests = [], []
    pg.on("console", lambda m: errors.append(m.text) if m.type in ("error", "warning") else None)
    pg.on("pageerror", lambda e: errors.append(str(e)))
    pg.on("request", lambda r: requests.append(r.url.removeprefix(page.parent.as_uri() + "/")))
    try:
        pg.goto(page.as_uri())
        _wait_shown(pg, 0)  # the first target, drawn with its clips
        assert requests == ["index.html", "clips/00000.js"]
        assert "B of t00000" in pg.inner_text("#caps")
        # A page of rows, of all 10,000.
        assert pg.locator("#targets tbody tr").count() == PAGE_ROWS
        assert pg.text_content("#nshown") == f"{N} of {N} shown"
        assert pg.text_content("#pageno").startswith(f"rows 1\u2013{PAGE_ROWS} ")
        pg.click("#next")
        assert pg.locator("#targets tbody tr td:first-child").first.inner_text().endswith(f"t{PAGE_ROWS:05d}")
        # A target far down: found by the filter, shown with its own clips from its own file.
        pg.fill("#filter", f"t{FAR:05d}")
        assert pg.locator("#targets tbody tr").count() == 1
        pg.click("#targets tbody tr")
        _wait_shown(pg, FAR)
        caps = pg.inner_text("#caps")
        assert f"B of t{FAR:05d}" in caps and f"B' of t{FAR:05d}" in caps
        assert pg.text_content("#ptitle") == f"t{FAR:05d} → scale"
        assert requests[2:] == [f"clips/{FAR // TARGETS_PER_FILE:05d}.js"]
        # Filters and sorting over all rows, not the page shown.
        pg.fill("#filter", "")
        pg.check("#onlywarn")
        warned = len(range(0, N, WARNED))
        assert pg.text_content("#nshown") == f"{warned} of {N} shown"
        pg.uncheck("#onlywarn")
        pg.click("#targets th:has-text('length_ratio')")
        pg.click("#targets th:has-text('length_ratio')")  # descending: the last target first
        top = pg.locator("#targets tbody tr").first
        assert top.locator("td").first.inner_text().endswith(f"t{N - 1:05d}")
        top.click()
        _wait_shown(pg, N - 1)
        assert f"B of t{N - 1:05d}" in pg.inner_text("#caps")
        assert requests[-1] == f"clips/{(N - 1) // TARGETS_PER_FILE:05d}.js"
        assert all(r == "index.html" or r.startswith("clips/") for r in requests)
        assert errors == []
    finally:
        pg.close()


def test_a_clip_file_that_is_missing_is_said_on_the_canvas(big_report, browser, tmp_path):
    """index.html copied alone: the table works, the player says what is missing."""
    import shutil

    lone = tmp_path / "index.html"
    shutil.copy(big_report, lone)
    pg = browser.new_page(viewport={"width": 1280, "height": 1000})
    try:
        pg.goto(lone.as_uri())
        pg.wait_for_function("document.getElementById('view').dataset.note", timeout=20000)
        assert "cannot load clips/00000.js" in pg.get_attribute("#view", "data-note")
        assert pg.locator("#targets tbody tr").count() == PAGE_ROWS
    finally:
        pg.close()
