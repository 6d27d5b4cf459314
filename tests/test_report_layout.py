"""The report of an enrich run as a reader sees it first, in headless Chromium at 1,280 and
1,920 px: the summary and the results table lead, every column fits the window, the players'
captions are whole, the status colours say what they mean, the recipe's parameters wait
collapsed below. The run's record is written with the real ``save_run`` on a real catalog and
its page made by the real ``mana report``."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from browser import CHROMIUM, CHROMIUM_ARGS, sync_playwright
from catalogs import sample_catalog

from catalog.runs import RunRow, RunSummary, save_run

ROOT = Path(__file__).resolve().parents[1]
LABELS = ("walk_normal_001", "walk_elderly_001", "run_normal_001", "wave-right-hand_normal_001",
          "walk-turn-left_normal_001", "raise-up-left-hand_normal_001")  # fmt: skip
# A failure's reason as long as real ones get: it must wrap in its cell, not widen the table.
REASON = ("skeletons do not match: B has joints Hips, Spine, Chest, Neck, Head, Shoulder_L, UpperArm_L, "
          "LowerArm_L, Hand_L that A has not, and A has joints that B has not")  # fmt: skip
# Computed style colours of the status cells (viz/_report_css.py): red, amber, the text colour.
RED, AMBER, PLAIN = "rgb(178, 24, 43)", "rgb(154, 91, 0)", "rgb(29, 29, 31)"


@pytest.fixture(scope="module")
def run_report(tmp_path_factory) -> tuple[Path, dict[str, str]]:
    """A run of four targets (computed, cached, computed with warnings, failed) over the real
    sample clips; its B' are real clips of the catalog, so every player has motions to show.
    Returns the report and each target's expected status colour."""
    root = tmp_path_factory.mktemp("layout")
    cat = sample_catalog(root, LABELS)
    rows = {Path(r["source"]).stem.removeprefix("dataset-2_"): r for r in cat.table().to_pylist()}
    ids = {k: r["clip_id"] for k, r in rows.items()}

    def row(label: str, status: str, **kw) -> RunRow:
        r = rows[label]
        return RunRow(r["clip_id"], status, r["name"], tags=list(r["tags"]), **kw)

    metrics = {"fit_residual": 0.37, "length_ratio": 1.0, "foot_slide_after": 0.12, "cleanup_max_joint_change": 14.0,
               "style_score": 0.6172839}
    s = RunSummary(recipe="style-elderly", run_id="5eed1a7e" * 4, examples=[[ids["walk_normal_001"],
                   ids["walk_elderly_001"]]], recipe_params={"name": "style-elderly", "w_a": 8.0, "shrink": 0.5})
    s.rows = [
        row("run_normal_001", "computed", b_prime=ids["walk_elderly_001"], **metrics),
        row("wave-right-hand_normal_001", "cached", b_prime=ids["walk_normal_001"], **metrics),
        row("walk-turn-left_normal_001", "computed", b_prime=ids["walk_elderly_001"],
            **(metrics | {"fit_residual": 5.0, "cleanup_max_joint_change": 95.0}),
            verdict="pair 1 excluded: 12 frames, too short to align"),
        row("raise-up-left-hand_normal_001", "failed", reason=REASON),
    ]  # fmt: skip
    s.start(pid=1, host="elsewhere")  # a finished run: who ran it does not matter here
    s.finish()
    save_run(cat, s)
    out = root / "report"
    cmd = [sys.executable, "-m", "mana.cli", "report", "--catalog", cat.root, "--run", "5eed1a7e", "-o", out]
    p = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == str(out / "index.html")
    out = out / "index.html"
    colours = {ids["run_normal_001"]: PLAIN, ids["wave-right-hand_normal_001"]: PLAIN,
               ids["walk-turn-left_normal_001"]: AMBER, ids["raise-up-left-hand_normal_001"]: RED}  # fmt: skip
    return out, colours


@pytest.fixture(scope="module")
def browser():
    start = sync_playwright()
    with start() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        yield b
        b.close()


def _open(browser, path: Path, width: int):
    pg = browser.new_page(viewport={"width": width, "height": 900})
    errors: list[str] = []
    pg.on("console", lambda m: errors.append(m.text) if m.type in ("error", "warning") else None)
    pg.on("pageerror", lambda e: errors.append(str(e)))
    pg.goto(path.resolve().as_uri())
    pg.wait_for_function("window.manaFirstDraw !== undefined", timeout=15000)
    return pg, errors


def _box(pg, selector: str) -> dict:
    return pg.evaluate(f"(() => {{ const r = document.querySelector({selector!r}).getBoundingClientRect();"
                       " return {left: r.left, right: r.right, top: r.top, bottom: r.bottom}; })()")


@pytest.mark.parametrize("width", [1280, 1920])
def test_run_report_leads_with_results_that_fit(browser, run_report, width, tmp_path):
    path, colours = run_report
    pg, errors = _open(browser, path, width)
    try:
        pg.screenshot(path=str(tmp_path / f"report-{width}.png"))
        view_w = pg.evaluate("document.documentElement.clientWidth")
        # Nothing wider than the window, the table inside its box (no sideways scrolling).
        assert pg.evaluate("document.documentElement.scrollWidth") <= view_w
        table, wrap = _box(pg, "#targets"), _box(pg, ".tablewrap")
        assert 0 <= table["left"] and table["right"] <= min(view_w, wrap["right"])
        assert pg.evaluate("(() => { const w = document.querySelector('.tablewrap');"
                           " return w.scrollWidth - w.clientWidth; })()") <= 0
        headers = pg.locator("#targets th").all_inner_texts()
        assert len(headers) == 14 and headers[-1] == "warnings" and "style_score" in headers
        warn_th = _box(pg, "#targets th:last-child")
        assert warn_th["right"] <= wrap["right"] and warn_th["bottom"] < 900  # on the first screen
        # The summary first, then the table, both on the first screen; the player after them.
        summary = _box(pg, "#summaryline")
        assert summary["bottom"] <= table["top"] < 900 // 2
        assert "4 targets" in pg.inner_text("#summaryline")
        assert "2 computed" in pg.inner_text("#summaryline") and "1 failed" in pg.inner_text("#summaryline")
        assert table["top"] < _box(pg, "#view")["top"]
        # The recipe's parameters: below the table and collapsed.
        assert pg.evaluate("document.getElementById('recipe').open") is False
        assert not pg.locator("#recipe table.kv").is_visible()
        assert _box(pg, "#recipe")["top"] > table["bottom"]
        # Every clip id whole on one line: its text makes one line box.
        lines = pg.evaluate("[...document.querySelectorAll('#targets td.id')].filter((td) => td.textContent)"
                            ".map((td) => { const r = document.createRange(); r.selectNodeContents(td);"
                            " return r.getClientRects().length; })")
        assert lines == [1] * (4 + 3)  # the targets, and the three B' (the failed target has none)
        # Status colours by what they mean.
        for tr in pg.locator("#targets tbody tr").all():
            target = tr.locator("td").first.inner_text().lstrip("\u26a0 ").strip()
            colour = tr.locator("td.st-ok, td.st-warning, td.st-failed").evaluate("e => getComputedStyle(e).color")
            assert colour == colours[target], (target, tr.inner_text())
        assert errors == []
    finally:
        pg.close()


@pytest.mark.parametrize("width", [1280, 1920])
def test_run_report_captions_are_whole(browser, run_report, width):
    path, _ = run_report
    pg, errors = _open(browser, path, width)
    try:
        pg.wait_for_function("document.getElementById('view').dataset.shown === '0:4'")
        caps = pg.locator("#caps .cap")
        assert caps.count() == 4
        assert [caps.nth(k).locator("b").inner_text() for k in range(4)] == ["A", "A\u2032", "B", "B\u2032"]
        canvas = _box(pg, "#view")
        for k in range(4):
            cap = caps.nth(k)
            fit = cap.evaluate("e => [e.scrollWidth, e.clientWidth, e.scrollHeight, e.clientHeight]")
            assert fit[0] <= fit[1] and fit[2] <= fit[3], (k, fit)
            text = cap.inner_text()
            assert "dataset-2_" in text and " fps" in text and "frame 0 of " in text, text
            box = cap.bounding_box()  # over its own quarter of the canvas
            quarter = (canvas["right"] - canvas["left"]) / 4
            assert abs(box["x"] - (canvas["left"] + k * quarter)) <= 2
        pg.evaluate("(() => { const s = document.getElementById('scrub'); s.value = '1000';"
                    " s.dispatchEvent(new Event('input')); })()")
        assert "frame 0 of" not in caps.nth(0).inner_text()  # the caption follows the frame shown
        assert errors == []
    finally:
        pg.close()


def test_run_report_column_chooser_hides_and_shows(browser, run_report):
    path, _ = run_report
    pg, errors = _open(browser, path, 1280)
    try:
        before = pg.locator("#targets th").all_inner_texts()
        wide = _box(pg, "#targets")
        pg.click("#colpick summary")
        pg.uncheck("#colmenu input[data-k='2']")  # tags
        after = pg.locator("#targets th").all_inner_texts()
        assert "tags" in before and "tags" not in after and len(after) == len(before) - 1
        assert pg.locator("#targets tbody tr").first.locator("td").count() == len(after)
        assert _box(pg, "#targets")["bottom"] < wide["bottom"]  # fewer wrapped lines
        pg.check("#colmenu input[data-k='2']")
        assert pg.locator("#targets th").all_inner_texts() == before
        assert errors == []
    finally:
        pg.close()


@pytest.fixture(scope="module")
def set_report(tmp_path_factory) -> tuple[Path, dict[str, str]]:
    """The report of an example set's run: three pairs, two targets computed with their pair
    weights, one target that is an example A itself (its captured counterpart named)."""
    root = tmp_path_factory.mktemp("set")
    labels = ("walk_normal_001", "walk_elderly_001", "run_normal_001", "run_elderly_001",
              "raise-up-left-hand_normal_001", "raise-up-left-hand_elderly_001", "wave-right-hand_normal_001",
              "walk-turn-left_normal_001")  # fmt: skip
    cat = sample_catalog(root, labels)
    rows = {Path(r["source"]).stem.removeprefix("dataset-2_"): r for r in cat.table().to_pylist()}
    ids = {k: r["clip_id"] for k, r in rows.items()}
    kinds = ("raise-up-left-hand", "run", "walk")
    s = RunSummary(recipe="set-elderly", run_id="5e7a11ed" * 4,
                   examples=[[ids[f"{k}_normal_001"], ids[f"{k}_elderly_001"]] for k in kinds],
                   example_names=[[rows[f"{k}_normal_001"]["name"], rows[f"{k}_elderly_001"]["name"]] for k in kinds])
    metrics = {"fit_residual": 0.37, "length_ratio": 1.0, "foot_slide_after": 0.12, "cleanup_max_joint_change": 14.0}

    def row(label: str, status: str, **kw) -> RunRow:
        r = rows[label]
        return RunRow(r["clip_id"], status, r["name"], tags=list(r["tags"]), **kw)

    s.rows = [
        row("wave-right-hand_normal_001", "computed", b_prime=ids["raise-up-left-hand_elderly_001"],
            pair_weights=[0.7, 0.0, 0.3], **metrics),
        row("walk-turn-left_normal_001", "computed", b_prime=ids["walk_elderly_001"],
            pair_weights=[0.05, 0.15, 0.8], **metrics),
        row("run_normal_001", "captured counterpart", counterpart=ids["run_elderly_001"],
            counterpart_name=rows["run_elderly_001"]["name"]),
    ]  # fmt: skip
    s.start(pid=1, host="elsewhere")
    s.finish()
    save_run(cat, s)
    out = root / "set-report"  # a folder: its page is index.html
    cmd = [sys.executable, "-m", "mana.cli", "report", "--catalog", cat.root, "--run", "5e7a11ed", "-o", out]
    p = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert p.returncode == 0, p.stderr
    return out / "index.html", ids


@pytest.mark.parametrize("width", [1280, 1920])
def test_a_set_report_shows_each_targets_pair_weights(browser, set_report, width):
    path, ids = set_report
    pg, errors = _open(browser, path, width)
    try:
        view_w = pg.evaluate("document.documentElement.clientWidth")
        assert pg.evaluate("document.documentElement.scrollWidth") <= view_w
        assert pg.evaluate("(() => { const w = document.querySelector('.tablewrap');"
                           " return w.scrollWidth - w.clientWidth; })()") <= 0
        headers = pg.locator("#targets th").all_inner_texts()
        # The weights take the tags' room at first; the columns menu still has the tags.
        assert "pair_weights" in headers and "tags" not in headers and headers[-1] == "warnings"
        assert pg.locator("#colmenu input").count() == len(headers) + 1
        cells = pg.locator("#targets tbody tr").all()
        texts = [tr.inner_text() for tr in cells]
        weights = [tr.locator("td").nth(headers.index("pair_weights")).inner_text() for tr in cells]
        # Heaviest first, each pair by its kind of motion; the counterpart row last, naming its A'.
        assert [w.replace("\n", " ") for w in weights] == [
            "raise-up-left-hand 0.70, walk 0.30 (1 left out)", "walk 0.80, run 0.15, raise-up-left-hand 0.05", ""]
        assert "captured counterpart: dataset-2_run_elderly_001" in texts[2].replace("\n", " ")
        # The player shows each target with its heaviest pair, the menu giving every pair's weight.
        pg.wait_for_function("document.getElementById('view').dataset.shown === '0:4'")
        assert pg.evaluate("document.getElementById('pair').value") == "0"
        options = pg.locator("#pair option").all_inner_texts()
        assert [o.rsplit("(", 1)[-1] for o in options] == ["weight 0.70)", "weight 0.00)", "weight 0.30)"]
        cells[1].click()
        pg.wait_for_function("document.getElementById('view').dataset.shown === '1:4'")
        assert pg.evaluate("document.getElementById('pair').value") == "2"
        caps = pg.locator("#caps .cap").all_inner_texts()
        assert "dataset-2_walk_normal_001" in caps[0] and "dataset-2_walk_elderly_001" in caps[1]
        # The counterpart: its own pair, the target as A and its captured A'; no B' of its own.
        cells[2].click()
        pg.wait_for_function("document.getElementById('view').dataset.shown === '2:2'")
        assert pg.evaluate("document.getElementById('pair').value") == "1"
        caps = pg.locator("#caps .cap").all_inner_texts()
        assert "dataset-2_run_normal_001" in caps[0] and "dataset-2_run_elderly_001" in caps[1]
        assert all("weight" not in o for o in pg.locator("#pair option").all_inner_texts())
        assert errors == []
    finally:
        pg.close()
