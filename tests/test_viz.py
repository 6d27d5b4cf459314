"""The views on real clips: preview PNG/GIF pixels, the Fig. 4 curve plot, the HTML report in
headless Chromium, and the CLI commands that write them."""

from __future__ import annotations

import base64
import json
import re
import shutil
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest
from browser import CHROMIUM, CHROMIUM_ARGS, sync_playwright
from PIL import Image
from report_files import page_meta, target_clips

from engine.analogy import analogize
from engine.kinematics import positions
from engine.motion import channel_curve, travelling_root
from engine.represent import to_matrix
from viz.curves import CurveInputs, plot_dof
from viz.preview import HEADER_PX, LABEL_PX, VizError, preview
from viz.report import CURVE_LEVELS, PlayerClip, encode_clip, encode_curves, warnings_of, write_report

SAMPLES = Path(__file__).resolve().parents[1] / "data_samples"


def _s(label: str) -> Path:
    return SAMPLES / "bandai" / f"dataset-2_{label}.bvh"


@pytest.fixture(scope="module")
def quad(clip):
    """A : A' :: B → B' on real Bandai clips (walk → elderly walk, applied to a run)."""
    a, ap, b = clip("walk_normal_001"), clip("walk_elderly_001"), clip("run_normal_001")
    result = analogize(a, ap, b)
    return a, ap, b, result


def _figure_mask(rgb: np.ndarray) -> np.ndarray:
    """Pixels of the stick figure: strongly saturated (the floor, frames and text are grey)."""
    hsv = np.asarray(Image.fromarray(rgb).convert("HSV")).astype(int)
    return hsv[..., 1] > 90


def _drawn_points(m, frame: int) -> np.ndarray:
    """FK positions of the points a figure draws: the travelling root and everything below it."""
    sk = m.skeleton
    root = travelling_root(sk, [m])
    parents = np.concatenate([sk.parents, sk.end_parents])
    keep = np.zeros(parents.size, dtype=bool)
    keep[root] = True
    for i in range(parents.size):
        keep[i] |= parents[i] >= 0 and keep[parents[i]]
    return positions(m)[frame][keep]


# ---- preview ---------------------------------------------------------------------------------


def test_preview_png_size_and_panels_differ(quad, tmp_path):
    a, ap, b, result = quad
    out = tmp_path / "p.png"
    layout = preview([a, ap, b, result.motion], ["A", "A'", "B", "B'"], out, moments=6, panel_px=(170, 230))
    img = np.asarray(Image.open(out).convert("RGB"))
    assert img.shape[1::-1] == layout.size == (LABEL_PX + 6 * 170, HEADER_PX + 4 * 230)
    assert len(layout.panels) == 24
    # Matched moments: first and last frame of every clip, evenly between.
    assert layout.frames[0] == [0, 54, 109, 163, 218, 272]
    assert layout.frames[3][-1] == result.motion.n_frames - 1
    for (r, c), (x0, y0, x1, y1) in layout.panels.items():
        panel = img[y0:y1, x0:x1]
        assert _figure_mask(panel).sum() > 150, f"panel {(r, c)} has no figure"
        # The floor: a grey line across the panel near its bottom.
        grey = (np.abs(panel.astype(int) - 0x7A).max(axis=2) < 12).mean(axis=1)
        assert grey[-40:].max() > 0.8
    x0, y0, x1, y1 = layout.panels[(0, 2)]
    p_a = img[y0:y1, x0:x1].astype(float)
    x0, y0, x1, y1 = layout.panels[(3, 2)]
    p_bp = img[y0:y1, x0:x1].astype(float)
    assert np.abs(p_a - p_bp).mean() > 1.0
    assert _figure_mask(p_a.astype(np.uint8)).sum() != _figure_mask(p_bp.astype(np.uint8)).sum()


@pytest.mark.parametrize("which", ["bandai", "cmu"])
def test_preview_figure_extent_matches_forward_kinematics(which, quad, cmu_clip, tmp_path):
    motions = list(quad[:3]) + [quad[3].motion] if which == "bandai" else [cmu_clip]
    out = tmp_path / "p.png"
    layout = preview(motions, None, out, moments=5)
    img = np.asarray(Image.open(out).convert("RGB"))
    slack = 3  # anti-aliased edges and pixel rounding
    for (r, c), (x0, y0, x1, y1) in layout.panels.items():
        m, frame = motions[r], layout.frames[r][c]
        ys, xs = np.nonzero(_figure_mask(img[y0:y1, x0:x1]))
        pts = _drawn_points(m, frame)
        # Drawn extent = FK extent at the plotting scale, plus one joint dot (half at each end).
        want_w = np.ptp(pts @ layout.camera.right) * layout.px_per_unit + layout.marker_px
        want_h = np.ptp(pts[:, 1]) * layout.px_per_unit + layout.marker_px
        got_w, got_h = np.ptp(xs), np.ptp(ys)
        assert abs(got_w - want_w) < slack, (r, c, got_w, want_w)
        assert abs(got_h - want_h) < slack, (r, c, got_h, want_h)
        # And where: the FK bounding box mapped through the panel's own root centring.
        px = layout.to_pixels(r, c, pts)
        assert abs(x0 + xs.min() - (px[:, 0].min() - layout.marker_px / 2)) < slack
        assert abs(y0 + ys.min() - (px[:, 1].min() - layout.marker_px / 2)) < slack
    # The scale is what fits the tallest clip: its figure fills most of a panel's height.
    tallest = max(np.ptp(positions(m)[..., 1], axis=1).max() for m in motions) * layout.px_per_unit
    assert 0.5 * (230 - 22) < tallest <= 230 - 22


def test_preview_gif_has_several_different_frames(quad, tmp_path):
    a, ap, b, result = quad
    out = tmp_path / "p.gif"
    layout = preview([a, ap, b, result.motion], ["A", "A'", "B", "B'"], out, fps=10, max_images=40)
    gif = Image.open(out)
    assert gif.n_frames == layout.n_images == 40
    assert gif.size == layout.size == (4 * 170, HEADER_PX + 230)
    frames = []
    for k in (0, 13, 26, 39):
        gif.seek(k)
        frames.append(np.asarray(gif.convert("RGB")).astype(int))
    for f in frames:
        assert _figure_mask(f.astype(np.uint8)).sum() > 400
    for i in range(len(frames) - 1):
        assert np.abs(frames[i] - frames[i + 1]).sum() > 1000


def test_preview_rejects_what_it_cannot_write(quad, tmp_path):
    with pytest.raises(VizError, match=r"\.png or \.gif"):
        preview([quad[0]], None, tmp_path / "p.jpg")
    with pytest.raises(VizError, match="labels"):
        preview([quad[0]], ["A", "B"], tmp_path / "p.png")


# ---- plot_dof --------------------------------------------------------------------------------


def test_plot_dof_channel_name(quad, tmp_path):
    a, ap, b, result = quad
    out = tmp_path / "c.png"
    plot = plot_dof(CurveInputs(a, ap, b, result=result), "Spine.Xrotation", out)
    assert (plot.channel, plot.dof, plot.units) == ("Spine.Xrotation", "Spine.rx", "degrees")
    col = result.layout.column("Spine.rx")
    np.testing.assert_array_equal(plot.a, result.model.a[:, col])
    np.testing.assert_array_equal(plot.b, result.model.b[:, col])
    sk = result.motion.skeleton
    j = sk.names.index("Spine")
    raw = result.motion.channels[:, sk.channel_start[j] + sk.channels[j].index("Xrotation")]
    np.testing.assert_allclose(plot.curves["B'"], np.unwrap(raw, period=360.0))
    assert [plot.curves[k].size for k in ("A", "A'", "B", "B'")] == [
        a.n_frames, ap.n_frames, b.n_frames, result.motion.n_frames
    ]
    img = np.asarray(Image.open(out).convert("RGB")).astype(int)
    assert img.shape[:2] == (720, 900)
    # The B' curve (red) and a(t) (purple) are drawn.
    red = (np.abs(img - [0xD0, 0x45, 0x2B]).max(axis=2) < 30).sum()
    purple = (np.abs(img - [0x6A, 0x3D, 0x9A]).max(axis=2) < 30).sum()
    assert red > 300 and purple > 300


def test_plot_dof_root_channel_and_analogy_dof(quad, tmp_path):
    a, ap, b, result = quad
    plot = plot_dof(CurveInputs(a, ap, b, result=result), "Hips.Yposition", tmp_path / "h.png")
    assert plot.dof == "root.height" and plot.units == "skeleton units"
    plot = plot_dof(CurveInputs(a, ap, b, result=result), "UpperLeg_L.rz", tmp_path / "l.png")
    assert plot.channel is None and plot.units == "rad"
    col = result.layout.column("UpperLeg_L.rz")
    np.testing.assert_allclose(plot.curves["B"], to_matrix(b, result.layout)[:, col])
    with pytest.raises(VizError, match="no joint"):
        plot_dof(CurveInputs(a, ap, b, result=result), "Tail.Xrotation", tmp_path / "x.png")
    with pytest.raises(VizError, match="above the travelling root"):
        plot_dof(CurveInputs(a, ap, b, result=result), "joint_Root.Xrotation", tmp_path / "x.png")


def test_plot_dof_runs_the_analogy_from_plain_clips(quad, tmp_path):
    a, ap, b, result = quad
    plot = plot_dof([a, ap, b], "Hips.Xrotation", tmp_path / "c.png")
    assert plot.dof == "root.tilt_x"
    np.testing.assert_allclose(plot.a, result.model.a[:, result.layout.column("root.tilt_x")])


# ---- report data -----------------------------------------------------------------------------


def _decode(meta: dict, data: str) -> np.ndarray:
    q = np.frombuffer(zlib.decompress(base64.b64decode(data)), dtype="<i2").reshape(meta["frames"], -1, 3)
    q = np.cumsum(q.astype(np.int64), axis=0).astype(np.int16)  # the page's wrap-around sums
    return q * meta["quantum"] + np.array(meta["origin"])


def test_encoded_clip_round_trip(cmu_clip, clip):
    for m in (cmu_clip, clip("walk-turn-left_normal_001")):
        pc = PlayerClip.from_motion(m)
        meta, data = encode_clip(pc, "c0", max_fps=15)
        assert meta["fps"] <= 15.01
        step = meta["step"]
        assert step == (8 if m is cmu_clip else 2)
        want = pc.positions[::step]
        got = _decode(meta, data)
        assert got.shape == want.shape
        assert np.abs(got - want).max() <= meta["quantum"] / 2 + 1e-9
        assert meta["quantum"] < 0.001 * meta["height"]


# ---- the report in a browser -----------------------------------------------------------------


# The planted target: real clips, numbers that each call for a warning.
PLANTED = {"fit_residual": 5.0, "cleanup_max_joint_change": 95.0, "verdict": "pair 1 excluded: <img src=x id=evil>"}


@pytest.fixture(scope="module")
def report(quad, clip, cmu_clip, tmp_path_factory):
    a, ap, _, _ = quad
    targets = []
    for label in ("run_normal_001", "walk-turn-left_normal_001", "wave-right-hand_normal_001", "run_active_001"):
        b = clip(label)
        r = analogize(a, ap, b)
        d = r.diagnostics
        targets.append(
            {"target": label, "tags": f"content:{label.split('_')[0]} style:{label.split('_')[1]}",
             "B' id": f"{label}'", "status": "ok", "frames": r.motion.n_frames,
             "fit_residual": d.fit_residual, "length_ratio": d.length_ratio,
             "cleanup_max_joint_change": min(d.cleanup_max_joint_change, 79.0), "verdict": "",
             "b": b, "b_prime": r.motion}
        )
    targets[3] |= PLANTED
    targets.append(
        {"target": "131_01 <cmu>", "tags": "", "B' id": None, "status": "failed: skeletons do not match",
         "frames": None, "fit_residual": None, "length_ratio": None, "cleanup_max_joint_change": None,
         "verdict": "", "b": cmu_clip, "b_prime": None}
    )
    path = write_report(tmp_path_factory.mktemp("report") / "report", "walk : elderly walk",
                        {"a": "walk_normal_001", "weights": {"w_a": 8}}, [("walk_normal_001", "walk_elderly_001")],
                        targets, example_clips=[(a, ap)])  # fmt: skip
    return path, targets


@pytest.fixture(scope="module")
def page(report):
    start = sync_playwright()
    path, _ = report
    with start() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        pg = browser.new_page(viewport={"width": 1280, "height": 1000})
        log = {"console": [], "requests": [], "url": path.resolve().as_uri()}
        pg.on("console", lambda msg: log["console"].append((msg.type, msg.text)))
        pg.on("pageerror", lambda err: log["console"].append(("pageerror", str(err))))
        pg.on("request", lambda req: log["requests"].append(req.url))
        pg.goto(log["url"])
        pg.wait_for_function("window.manaFirstDraw !== undefined", timeout=15000)
        yield pg, log
        browser.close()


def _canvas(pg) -> np.ndarray:
    import io

    return np.asarray(Image.open(io.BytesIO(pg.locator("#view").screenshot())).convert("RGB")).astype(int)


def _own_files(log: dict, page: Path) -> None:
    """Every request was for the page or its first clip file (the report's five targets)."""
    assert set(log["requests"]) == {log["url"], (page.parent / "clips" / "00000.js").resolve().as_uri()}


def test_report_loads_offline_without_errors(page, report):
    pg, log = page
    assert [c for c in log["console"] if c[0] in ("error", "pageerror", "warning")] == []
    path, targets = report
    _own_files(log, path)
    assert path.name == "index.html" and sorted(p.name for p in path.parent.iterdir()) == ["clips", "index.html"]
    for text in [path.read_text(), *(f.read_text() for f in (path.parent / "clips").iterdir())]:
        assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", text)


def test_report_player_draws_and_plays(page):
    pg, _ = page
    still = _canvas(pg)
    assert _figure_mask(still.astype(np.uint8)).sum() > 500  # both figures drawn
    assert len(np.unique(still.reshape(-1, 3), axis=0)) > 20
    pg.click("#play")
    pg.wait_for_timeout(400)
    one = _canvas(pg)
    pg.wait_for_timeout(400)
    two = _canvas(pg)
    pg.click("#play")  # pause again
    assert np.abs(one - two).sum() > 5000
    assert np.abs(still - two).sum() > 5000


def test_report_table_lists_every_target_and_sorts(page, report):
    pg, _ = page
    _, targets = report
    cells = pg.locator("#targets tbody tr td:first-child").all_inner_texts()
    assert sorted(cells) == sorted(t["target"] for t in targets)
    headers = pg.locator("#targets th").all_inner_texts()
    assert headers == ["target", "tags", "B' id", "status", "frames", "fit_residual", "length_ratio",
                       "cleanup_max_joint_change", "verdict", "warnings"]
    k = headers.index("frames") + 1

    def column() -> list[str]:
        return pg.locator(f"#targets tbody tr td:nth-child({k})").all_inner_texts()

    pg.click("#targets th:has-text('frames')")
    asc = column()
    nums = [int(v) for v in asc if v]
    assert nums == sorted(nums) and asc[-1] == ""  # the failed target's empty cell last
    pg.click("#targets th:has-text('frames')")
    desc = [int(v) for v in column() if v]
    assert desc == sorted(nums, reverse=True)
    assert pg.get_attribute("#targets th:has-text('frames')", "aria-sort") == "descending"


def test_report_selecting_a_row_shows_that_target(page):
    pg, _ = page
    before = _canvas(pg)
    shown = "document.getElementById('view').dataset.shown"
    pg.click("#targets tbody tr:has-text('wave-right-hand_normal_001')")
    pg.wait_for_function(f"{shown} === '2:4'")  # target 2 (in the order given): A, A', B, B'
    assert pg.text_content("#ptitle") == "wave-right-hand_normal_001"
    assert np.abs(_canvas(pg) - before).sum() > 5000
    assert pg.locator("#targets tbody tr.selected").inner_text().startswith("wave-right-hand_normal_001")
    # A failed target has only B: the player shows it with the examples.
    pg.click("#targets tbody tr:has-text('131_01')")
    pg.wait_for_function(f"{shown} === '4:3'")
    assert pg.text_content("#clock").count("B") == 1


def _show(pg, label: str, views: int) -> None:
    i = pg.get_attribute(f"#targets tbody tr:has-text('{label}')", "data-i")
    pg.click(f"#targets tbody tr:has-text('{label}')")
    pg.wait_for_function(f"document.getElementById('view').dataset.shown === '{i}:{views}'")


def _frames(pg) -> list[int]:
    return [int(x) for x in pg.get_attribute("#view", "data-frames").split(",")]


def test_report_four_clips_play_in_step(page, report):
    pg, _ = page
    _show(pg, "run_normal_001", 4)
    assert pg.get_attribute("#view", "data-roles") == "A,A\u2032,B,B\u2032"
    meta, own = json.loads(pg.text_content("#mana-meta")), target_clips(report[0])
    i = int(pg.get_attribute("#targets tbody tr.selected", "data-i"))
    n = np.array([meta["examples"][0]["a"]["frames"], meta["examples"][0]["ap"]["frames"],
                  own[i]["b"]["frames"], own[i]["bp"]["frames"]])
    assert len(set(n)) >= 3  # clips of different lengths, on one timeline
    for u in (0, 250, 500, 1000):
        pg.evaluate(f"(() => {{ const s = document.getElementById('scrub'); s.value = '{u}';"
                    "s.dispatchEvent(new Event('input')); })()")
        assert _frames(pg) == [int(np.floor(u / 1000 * (k - 1) + 0.5)) for k in n]  # JS Math.round
    pg.click("#play")
    seen = []
    for _ in range(6):
        pg.wait_for_timeout(120)
        seen.append(np.array(_frames(pg)))
    pg.click("#play")
    # Every sample: the four at the same normalised time (within a frame of each).
    for f in seen:
        t = f / (n - 1)
        assert t.max() - t.min() <= 1.0 / (n.min() - 1) + 1e-9
    assert len({tuple(f) for f in seen}) >= 3  # and they advanced, together
    for f0, f1 in zip(seen, seen[1:], strict=False):  # all forward, or all back at the loop's wrap
        assert (f1 >= f0).all() or (f1 <= f0).all()


def test_report_curve_panel_draws_the_chosen_channel(page):
    pg, _ = page
    _show(pg, "wave-right-hand_normal_001", 4)
    options = pg.locator("#dof option").all_inner_texts()
    assert "UpperArm_R.Zrotation" in options and len(options) > 50
    pg.select_option("#dof", "UpperArm_R.Zrotation")
    paths = pg.locator("#curves path.curve")
    assert paths.count() == 4
    ds = {paths.nth(k).get_attribute("data-role"): paths.nth(k).get_attribute("d") for k in range(4)}
    assert set(ds) == {"A", "A\u2032", "B", "B\u2032"}
    for d in ds.values():
        assert d.count("L") == 100  # 101 points of normalised time
    assert ds["B"] != ds["B\u2032"] and ds["A"] != ds["A\u2032"]
    before = ds["B"]
    pg.select_option("#dof", "Hips.Xrotation")
    assert pg.locator("#curves path.curve[data-role='B']").get_attribute("d") != before
    # The choice stays when another target is shown.
    _show(pg, "run_normal_001", 4)
    assert pg.input_value("#dof") == "Hips.Xrotation"


def _visible(pg) -> list[str]:
    return pg.locator("#targets tbody tr td:first-child").all_inner_texts()


def test_report_filters_hide_rows(page, report):
    pg, _ = page
    _, targets = report
    pg.fill("#filter", "style:active")
    assert _visible(pg) == ["run_active_001"]
    pg.fill("#filter", "content:run")
    assert sorted(_visible(pg)) == ["run_active_001", "run_normal_001"]
    pg.fill("#filter", "")
    assert len(_visible(pg)) == len(targets)
    pg.select_option("#metric", label="fit_residual")
    pg.fill("#threshold", "1")
    assert _visible(pg) == ["run_active_001"]  # the planted 5.0
    pg.select_option("#op", "le")
    low = [t["target"] for t in targets if t["fit_residual"] is not None and t["fit_residual"] <= 1]
    assert sorted(_visible(pg)) == sorted(low) and len(low) == 3
    assert pg.text_content("#nshown") == f"3 of {len(targets)} shown"
    pg.fill("#threshold", "")
    pg.check("#onlywarn")
    warned = [t["target"] for t in targets if warnings_of(t)]
    assert sorted(_visible(pg)) == sorted(warned) and "run_active_001" in warned
    pg.uncheck("#onlywarn")
    assert len(_visible(pg)) == len(targets)


def test_report_warns_on_suspect_numbers(page, report):
    pg, _ = page
    cell = pg.locator("#targets tbody tr:has-text('run_active_001') td").last.inner_text()
    assert cell == "; ".join(warnings_of(PLANTED))
    for what in ("high fit residual 5", "cleanup turned a joint 95\u00b0", "example pair left out: pair 1"):
        assert what in cell
    assert "warned" in pg.get_attribute("#targets tbody tr:has-text('run_active_001')", "class")
    assert pg.locator("#evil").count() == 0  # the verdict's markup is text, in the table and above it
    assert "&lt;img src=x id=evil&gt;" in pg.inner_html("#summary")
    _show(pg, "run_active_001", 4)
    assert "high fit residual" in pg.text_content("#pwarn")
    assert "1 with a warning" in pg.text_content("#warnsummary")
    _show(pg, "run_normal_001", 4)
    assert pg.text_content("#pwarn") == ""
    # Each threshold alone, and its edge.
    assert warnings_of({"cleanup_max_joint_change": 80.0}) and not warnings_of({"cleanup_max_joint_change": 79.9})
    assert warnings_of({"length_ratio": 4.5}) and warnings_of({"length_ratio": 0.2})
    assert not warnings_of({"length_ratio": 3.75, "fit_residual": 0.78, "verdict": ""})
    assert not warnings_of({"fit_residual": float("nan"), "length_ratio": None})


def test_report_legend_and_1400px_layout(page):
    pg, _ = page
    terms = pg.locator("#legend dt").all_inner_texts()
    for k in ("fit_residual", "length_ratio", "foot_slide_after", "cleanup_max_joint_change", "verdict"):
        assert k in terms
    assert "degrees" in pg.text_content("#legend")
    pg.set_viewport_size({"width": 1400, "height": 900})
    try:
        assert pg.evaluate("document.documentElement.scrollWidth") <= 1400
        box = pg.locator("#view").bounding_box()
        assert box["width"] > 1200  # the four views use the width
    finally:
        pg.set_viewport_size({"width": 1280, "height": 1000})


def test_report_made_no_requests_while_used(page, report):
    _, log = page
    _own_files(log, report[0])
    assert [c for c in log["console"] if c[0] in ("error", "pageerror", "warning")] == []


def test_curve_block_round_trip(quad):
    a = quad[0]
    enc = encode_curves(a, samples=101)
    raw = zlib.decompress(base64.b64decode(enc.data))
    c = len(enc.channels)
    lo = np.frombuffer(raw[: 4 * c], "<f4")
    hi = np.frombuffer(raw[4 * c : 8 * c], "<f4")
    q = np.cumsum(np.frombuffer(raw[8 * c :], np.uint8).reshape(c, 101).astype(np.int64), axis=1) & 255
    got = lo[:, None] + q * ((hi - lo) / CURVE_LEVELS)[:, None]
    t = np.linspace(0, a.n_frames - 1, 101)
    for k, spec in enumerate(enc.channels):  # every channel, as channel_curve gives it
        want = np.interp(t, np.arange(a.n_frames), channel_curve(a, spec))
        assert np.abs(got[k] - want).max() <= (hi[k] - lo[k]) / CURVE_LEVELS / 2 + 1e-3, spec
    assert hi[enc.channels.index("Hips.Xrotation")] - lo[enc.channels.index("Hips.Xrotation")] > 1.0


def _folder_size(page: Path) -> int:
    return sum(p.stat().st_size for p in page.parent.rglob("*") if p.is_file())


def test_report_holds_the_examples_once(quad, tmp_path):
    a, ap, b, result = quad
    bp = result.motion
    sizes = []
    for n in (1, 2, 3):
        targets = [{"target": f"t{i}", "b": b, "b_prime": bp} for i in range(n)]
        page = write_report(tmp_path / f"r{n}", "t", {}, [("a", "ap")], targets, example_clips=[(a, ap)])
        sizes.append(_folder_size(page))
    meta, own = page_meta(page), target_clips(page)
    # The examples in the page, once; each target's clips in its clip file, with its curves.
    assert [(e["a"]["id"], e["ap"]["id"]) for e in meta["examples"]] == [("e0a", "e0ap")]
    assert page.read_text().count('"id":"e0a"') == 1 and len(own) == 3
    examples = sum(len(e[r]["data"]) + len(e[r]["curves"]["data"]) for e in meta["examples"] for r in ("a", "ap"))
    one_target = sum(len(own[1][r]["data"]) + len(own[1][r]["curves"]["data"]) for r in ("b", "bp"))
    step1, step2 = sizes[1] - sizes[0], sizes[2] - sizes[1]
    assert abs(step2 - step1) < 0.01 * step1
    # A target adds its own blocks and a little metadata, not the examples again.
    assert one_target < step1 < one_target + 3000 < one_target + examples
    # Two pairs: both in the page once each, for the page's choice of pair.
    page = write_report(tmp_path / "two", "t", {}, [("a", "ap"), ("b", "bp")], [{"target": "t", "b": b, "b_prime": bp}],
                        example_clips=[(a, ap), (b, bp)])  # fmt: skip
    meta = page_meta(page)
    assert [e["label"] for e in meta["examples"]] == ["a : ap", "b : bp"]
    assert [e["a"]["id"] for e in meta["examples"]] == ["e0a", "e1a"]


def test_report_is_a_folder_put_in_place_whole(quad, tmp_path):
    """Clip files of ``targets_per_file`` targets, written as they fill, in a hidden folder
    that becomes the report at the end; a report that stops on the way leaves nothing, and a
    report replaces the one before it (not a folder of someone else's)."""
    from catalog.files import PathRefused
    from viz.report import ReportWriter

    a, ap, b, result = quad
    out = tmp_path / "r"
    w = ReportWriter(out, "t", {}, [("a", "ap")], example_clips=[(a, ap)], targets_per_file=2)
    for i in range(5):
        w.add({"target": f"t{i}", "b": b if i != 3 else None, "b_prime": result.motion})
    (staged,) = tmp_path.glob(".r.*.report.tmp")
    assert sorted(p.name for p in (staged / "clips").iterdir()) == ["00000.js", "00001.js"]  # the full ones
    assert not out.exists()
    page = w.close()
    assert page == out / "index.html" and list(tmp_path.glob(".*")) == []
    own = target_clips(page)
    assert [c["b"] is None for c in own] == [False, False, False, True, False]
    assert [c["bp"]["id"] for c in own] == [f"c{i}bp" for i in range(5)]
    assert page_meta(page)["per_file"] == 2 and page_meta(page)["files"] == 3
    # Written again over itself: replaced whole (one clip file now).
    write_report(out, "t", {}, [], [{"target": "x", "b": b, "b_prime": None}])
    assert sorted(p.name for p in (out / "clips").iterdir()) == ["00000.js"] and len(target_clips(page)) == 1
    # A report that fails on the way leaves what was there.
    def boom():
        yield {"target": "y", "b": b, "b_prime": None}
        raise RuntimeError("stop")

    with pytest.raises(RuntimeError):
        write_report(out, "t", {}, [], boom())
    assert [r[0] for r in page_meta(page)["rows"]] == ["x"] and list(tmp_path.glob(".*")) == []
    # A folder with files of its own is not a report's to replace.
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("mine")
    with pytest.raises(PathRefused, match="files of its own"):
        write_report(mine, "t", {}, [], [{"target": "x", "b": b}])
    assert [p.name for p in mine.iterdir()] == ["notes.txt"] and list(tmp_path.glob(".*")) == []


# ---- CLI -------------------------------------------------------------------------------------


def _mana(*args) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "mana.cli", *map(str, args)], capture_output=True, text=True, timeout=300
    )


def test_cli_preview_plot_dof_and_report_files(tmp_path):
    a, ap, b = _s("walk_normal_001"), _s("walk_elderly_001"), _s("walk-turn-left_normal_001")
    bp = tmp_path / "bp.bvh"
    assert _mana("analogize", a, ap, b, "-o", bp).returncode == 0
    p = _mana("preview", a, ap, b, bp, "-o", tmp_path / "p.png", "--moments", "4")
    assert p.returncode == 0, p.stderr
    assert Image.open(tmp_path / "p.png").size == (LABEL_PX + 4 * 170, HEADER_PX + 4 * 230)
    p = _mana("plot-dof", a, ap, b, bp, "--dof", "Hips.Xrotation", "-o", tmp_path / "c.png")
    assert p.returncode == 0, p.stderr
    assert "root.tilt_x" in p.stdout and Image.open(tmp_path / "c.png").size == (900, 720)
    cmu = SAMPLES / "cmu" / "131_01.bvh"
    p = _mana("report-files", a, ap, b, _s("run_normal_001"), cmu, "-o", tmp_path / "r")
    assert p.returncode == 0, p.stderr
    assert f"report: {tmp_path / 'r' / 'index.html'}  (3 target(s), 1 failed)" in p.stdout
    data, own = page_meta(tmp_path / "r" / "index.html"), target_clips(tmp_path / "r" / "index.html")
    assert [r[0] for r in data["rows"]] == ["dataset-2_walk-turn-left_normal_001", "dataset-2_run_normal_001", "131_01"]
    status = data["columns"].index("status")
    assert [r[status] for r in data["rows"]][:2] == ["ok", "ok"] and data["rows"][2][status].startswith("failed")
    assert own[2]["bp"] is None and own[0]["bp"]["frames"] > 0
    # The example pair is in the page once, with its curves, for the player next to every target.
    ex = data["examples"]
    assert len(ex) == 1 and ex[0]["a"]["frames"] > 0 and ex[0]["ap"]["curves"]["samples"] == 101
    assert "cleanup_max_joint_change" in data["columns"] and "warnings" in data["columns"]


def test_cli_errors_are_one_line(tmp_path):
    p = _mana("preview", _s("walk_normal_001"), "-o", tmp_path / "p.jpg")
    assert p.returncode == 1 and p.stderr.strip().count("\n") == 0 and ".png or .gif" in p.stderr
    p = _mana("plot-dof", _s("walk_normal_001"), _s("walk_elderly_001"), _s("run_normal_001"),
              "--dof", "Nope.Xrotation", "-o", tmp_path / "c.png")
    assert p.returncode == 1 and "no joint 'Nope'" in p.stderr and "Traceback" not in p.stderr
    p = _mana("preview", tmp_path / "missing.bvh", "-o", tmp_path / "p.png")
    assert p.returncode == 1 and "no such file" in p.stderr


def test_cli_preview_from_a_catalog(tmp_path):
    from catalog import Catalog
    from catalog.ingest import ingest

    folder = tmp_path / "clips"
    folder.mkdir()
    for label in ("walk_normal_001", "walk_elderly_001"):
        shutil.copy(_s(label), folder)
    cat = Catalog.create(tmp_path / "cat")
    report = ingest(cat, [folder], workers=1)
    ids = report.added
    assert len(ids) == 2
    p = _mana("preview", *ids, "--catalog", tmp_path / "cat", "-o", tmp_path / "p.png", "--moments", "3")
    assert p.returncode == 0, p.stderr
    assert Image.open(tmp_path / "p.png").size == (LABEL_PX + 3 * 170, HEADER_PX + 2 * 230)
    p = _mana("preview", "zzzz", "--catalog", tmp_path / "cat", "-o", tmp_path / "q.png")
    assert p.returncode == 1 and "zzzz" in p.stderr
