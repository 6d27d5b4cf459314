"""``mana browse`` as a reader uses it, in headless Chromium from file://: a real catalog (sample
clips, a hostile one, and a B' made by the real engine) written by the real CLI; the filters
and the player exercised in the page; lineage and similar links followed; and a synthetic
100,000-clip index, built by the same page-building function, opening in under 2 s."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
from browser import open_page
from catalogs import BANDAI

from catalog import Catalog
from catalog.derived import DerivedClip, Parent, add_derived
from catalog.ingest import ingest
from catalog.schema import QUALITY
from engine.analogy import analogize
from engine.bvh import read_bvh
from engine.bvh_write import write_bvh
from engine.config import AnalogyConfig
from engine.motion import Motion
from viz.browse import PAGE_ROWS, browse_index, write_browse

ROOT = Path(__file__).resolve().parents[1]
LABELS = ("walk_normal_001", "walk_elderly_001", "run_normal_001", "wave-right-hand_normal_001")
# Hostile text: markup, both quotes, and a tag of 10,000 characters.
EVIL_TAG = "evil:</script><script>window.pwned=1</script>"
LONG_TAG = "long:" + "x" * 10_000
EVIL_FILE = "dataset-2_<img src=x onerror=window.pwned=2>\"q'_normal_001.bvh"


def _mana(*args) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "mana.cli", *map(str, args)]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=ROOT)


@pytest.fixture(scope="module")
def catalog(tmp_path_factory) -> tuple[Catalog, dict[str, str]]:
    """The sample clips, one more under a hostile file name with hostile tags, and the B' of
    walk normal : walk elderly :: run normal, computed by the engine and committed with its
    lineage. Returns the catalog and the clip ids by label ("derived" for B')."""
    root = tmp_path_factory.mktemp("browse")
    src, evil = root / "src", root / "evil"
    src.mkdir()
    evil.mkdir()
    for label in LABELS:
        shutil.copy(BANDAI / f"dataset-2_{label}.bvh", src)
    run = read_bvh(BANDAI / "dataset-2_run_normal_001.bvh")
    ch = run.channels.copy()
    ch[:, -1] += 0.35  # a distinct digest; the root's path as it was, so the camera follows it
    write_bvh(Motion(run.skeleton, ch, run.frame_time, run.name), evil / EVIL_FILE)
    cat = Catalog.create(root / "cat")
    assert ingest(cat, [src], workers=1).ok
    assert ingest(cat, [evil], tags=[EVIL_TAG, LONG_TAG], workers=1).ok
    ids = {}
    for r in cat.table().to_pylist():
        stem = Path(r["source"]).stem.removeprefix("dataset-2_")
        ids["evil" if "onerror" in stem else stem] = r["clip_id"]
    a, ap, b = (cat.read_motion(ids[x]) for x in ("walk_normal_001", "walk_elderly_001", "run_normal_001"))
    res = analogize(a, ap, b, AnalogyConfig())
    d = res.diagnostics.to_dict()
    roles = zip(("a", "a_prime", "b"), ("walk_normal_001", "walk_elderly_001", "run_normal_001"), strict=True)
    parents = [Parent(role, ids[x], cat.row(ids[x])["digest"]) for role, x in roles]
    b_row = cat.row(ids["run_normal_001"])
    metrics = {k: d.get(k) for k in QUALITY}
    item = DerivedClip(motion=res.motion, parents=parents, recipe="style-elderly", params={}, b_tags=b_row["tags"],
                       set_tags=["style:elderly"], metrics=metrics, b_name=b_row["name"])  # fmt: skip
    (row,) = add_derived(cat, [item])
    ids["derived"] = row["clip_id"]
    return cat, ids


@pytest.fixture(scope="module")
def folder(catalog, tmp_path_factory) -> Path:
    """The whole catalog as ``mana browse`` writes it, two clips per data file."""
    cat, _ = catalog
    out = tmp_path_factory.mktemp("out") / "browse"
    p = _mana("browse", "--catalog", cat.root, "-o", out, "--clips-per-file", 2)
    assert p.returncode == 0, p.stderr
    assert f"browse: {out / 'index.html'}  (6 clips, 6 with positions, 3 clip files)" in p.stdout
    return out


def _open(browser, index: Path, width: int = 1280):
    requested: list[str] = []  # the clip files the page asked for, as the browser saw them
    pg, errors = open_page(
        browser, index.resolve().as_uri(), width=width, ready="window.manaFirstRender !== undefined", timeout=30000,
        on_request=lambda r: requested.append(r.url.rsplit("/", 1)[-1]) if "/clips/" in r.url else None,
    )
    pg.requested_clips = requested
    return pg, errors


def _count(pg) -> int:
    return int(pg.get_attribute("#nshown", "data-count"))


def _shot(pg, name: str) -> None:
    """A screenshot for a person to look at, in $MANA_SCREENS when set."""
    folder = os.environ.get("MANA_SCREENS")
    if folder:
        Path(folder).mkdir(parents=True, exist_ok=True)
        pg.screenshot(path=str(Path(folder) / name), full_page=True)


def _clip_files_loaded(pg) -> list[str]:
    return list(pg.requested_clips)


def test_browse_lists_every_clip_with_its_columns(browser, folder, catalog):
    cat, ids = catalog
    pg, errors = _open(browser, folder / "index.html")
    try:
        _shot(pg, "browse-1280.png")
        headers = pg.locator("#targets th").all_inner_texts()
        for col in ("name", "clip_id", "kind", "recipe", "frames", "fps", "duration", "fit_residual", "warnings",
                    "tags", "suggested_tags"):  # fmt: skip
            assert col in headers, headers
        assert _count(pg) == 6 and pg.locator("#targets tbody tr").count() == 6
        shown = set(pg.locator("#targets td.id").all_inner_texts())
        assert shown == set(ids.values())
        # The B' row's numbers are the index's (to the 4 digits the table shows).
        row = cat.row(ids["derived"])
        tr = pg.locator(f'#targets tbody tr:has(td.id:text-is("{ids["derived"]}"))')
        cells = dict(zip(headers, tr.locator("td").all_inner_texts(), strict=True))
        assert cells["kind"] == "derived" and cells["recipe"] == "style-elderly"
        assert cells["frames"] == str(row["frames"])
        assert float(cells["fit_residual"]) == pytest.approx(row["fit_residual"], rel=1e-3)
        assert cells["suggested_tags"] == ""  # no such column yet: an empty cell
        assert pg.evaluate("document.documentElement.scrollWidth") <= 1280
        assert not _clip_files_loaded(pg)  # nothing but the index until a row is opened
        assert errors == []
    finally:
        pg.close()


def test_browse_filters_by_tag_and_by_range(browser, folder, catalog):
    cat, _ = catalog
    rows = cat.clips().to_pylist()
    pg, errors = _open(browser, folder / "index.html")
    try:
        pg.fill("#tagfilter", "style:normal")
        normal = [r for r in rows if "style:normal" in r["tags"]]
        assert _count(pg) == len(normal) == pg.locator("#targets tbody tr").count() == 4
        pg.fill("#tagfilter", "style:normal content:run")
        assert _count(pg) == sum(1 for r in normal if "content:run" in r["tags"]) == 1
        pg.fill("#tagfilter", "")
        pg.select_option("#rangecol", "frames")
        pg.fill("#rangemin", "100")
        assert _count(pg) == sum(1 for r in rows if r["frames"] >= 100)
        pg.fill("#rangemax", "300")
        want = sum(1 for r in rows if 100 <= r["frames"] <= 300)
        assert _count(pg) == want == pg.locator("#targets tbody tr").count() and 0 < want < 6
        # A metric that only derived clips have: the captured ones (null) drop out.
        pg.select_option("#rangecol", "fit_residual")
        pg.fill("#rangemin", "0")
        pg.fill("#rangemax", "1e9")
        assert _count(pg) == 1
        pg.click("#clear")
        assert _count(pg) == 6
        assert errors == []
    finally:
        pg.close()


def test_browse_player_loads_a_clip_when_its_row_is_opened(browser, folder, catalog):
    _, ids = catalog
    pg, errors = _open(browser, folder / "index.html")
    try:
        order = pg.locator("#targets td.id").all_inner_texts()
        k = order.index(ids["walk_normal_001"])
        pg.click(f"#targets tbody tr:nth-child({k + 1})")
        pg.wait_for_function(f"document.getElementById('view').dataset.clip === {ids['walk_normal_001']!r}")
        # Only the one data file holding that row was loaded: rows k, k+1 go in file k // 2.
        assert _clip_files_loaded(pg) == [f"p{k // 2:05d}.js"]
        ink = pg.evaluate("(() => { const c = document.getElementById('view');"
                          " const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;"
                          " let n = 0; for (let i = 0; i < d.length; i += 4)"
                          "   if (Math.abs(d[i] - d[i + 1]) + Math.abs(d[i + 1] - d[i + 2]) > 60) n++;"
                          " return n; })()")  # fmt: skip
        assert ink > 200  # the figure's coloured bones, not only the grey grid
        f0 = int(pg.get_attribute("#view", "data-frame"))
        pg.click("#play")
        pg.wait_for_function(f"Number(document.getElementById('view').dataset.frame) > {f0 + 3}", timeout=5000)
        pg.click("#play")
        assert "walk_normal_001" in pg.inner_text("#cliptitle")
        _shot(pg, "browse-player-1280.png")
        assert errors == []
    finally:
        pg.close()


def test_browse_lineage_links_both_ways(browser, folder, catalog):
    cat, ids = catalog
    pg, errors = _open(browser, folder / "index.html")
    try:
        pg.goto((folder / "index.html").resolve().as_uri() + f"#clip={ids['derived']}")
        pg.wait_for_function(f"document.getElementById('view').dataset.clip === {ids['derived']!r}")
        links = pg.locator("#parents a")
        names = {r["clip_id"]: r["name"] for r in cat.table().to_pylist()}
        assert links.all_inner_texts() == [names[ids[x]] for x in ("walk_normal_001", "walk_elderly_001",
                                                                    "run_normal_001")]  # fmt: skip
        assert [t.split()[-1] for t in pg.locator("#parents li").all_inner_texts()] == ["A", "A′", "B"]
        pg.click("#parents li:nth-child(3) a")  # B
        pg.wait_for_function(f"document.getElementById('view').dataset.clip === {ids['run_normal_001']!r}")
        assert pg.locator("#children a").all_inner_texts() == [names[ids["derived"]]]
        assert pg.locator("#parents a").count() == 0
        pg.go_back()  # the address names the clip: back returns to B'
        pg.wait_for_function(f"document.getElementById('view').dataset.clip === {ids['derived']!r}")
        assert errors == []
    finally:
        pg.close()


def test_browse_similar_links_come_from_the_parameter(browser, catalog, tmp_path):
    cat, ids = catalog
    near = {ids["walk_normal_001"]: [(ids["walk_elderly_001"], 0.25), ("c_not_here", 0.5)]}
    done = write_browse(tmp_path / "b", cat.clips(), cat.read_motions, similar=near)
    pg, errors = _open(browser, done.index)
    try:
        pg.goto(done.index.resolve().as_uri() + f"#clip={ids['walk_normal_001']}")
        pg.wait_for_selector("#similar li")
        items = pg.locator("#similar li").all_inner_texts()
        assert len(items) == 2 and "distance 0.25" in items[0] and "c_not_here" in items[1]
        assert "not in this folder" in items[1] and pg.locator("#similar a").count() == 1
        pg.click("#similar a")
        pg.wait_for_function(f"document.getElementById('view').dataset.clip === {ids['walk_elderly_001']!r}")
        assert pg.inner_text("#similar") == "—"  # no list for this clip: none shown
        assert errors == []
    finally:
        pg.close()


def test_browse_escapes_hostile_names_and_tags(browser, folder, catalog):
    _, ids = catalog
    pg, errors = _open(browser, folder / "index.html")
    try:
        pg.goto((folder / "index.html").resolve().as_uri() + f"#clip={ids['evil']}")
        pg.wait_for_function(f"document.getElementById('view').dataset.clip === {ids['evil']!r}")
        assert pg.evaluate("window.pwned") is None
        assert pg.evaluate("document.scripts.length") == 3  # the index, the player, the browser
        assert pg.locator("img").count() == 0
        chips = pg.locator('#detail dd[data-col="tags"] .chip').all_inner_texts()
        assert EVIL_TAG in chips
        assert any(c.startswith("long:xxx") and c.endswith("…") for c in chips)  # cut, not 10,000 wide
        assert "onerror=window.pwned=2>\"q'" in pg.inner_text("#cliptitle")
        # Nothing wider than the window, the long tag folded inside its cell.
        assert pg.evaluate("document.documentElement.scrollWidth") <= 1280
        _shot(pg, "browse-hostile-1280.png")
        assert errors == []
    finally:
        pg.close()


def test_browse_a_selection_and_refusals(catalog, tmp_path):
    cat, ids = catalog
    out = tmp_path / "derived"
    p = _mana("browse", "--catalog", cat.root, "--kind", "derived", "-o", out)
    assert p.returncode == 0, p.stderr
    text = (out / "index.html").read_text()
    index = json.loads(re.search(r'id="mana-index">(.*?)</script>', text, re.S).group(1))
    assert index["n"] == 1 and index["columns"][1]["values"] == [ids["derived"]]
    # Its parents are not in the selection: named by id, not linked.
    assert [p[0] for p in index["parents"]["0"]] == [ids[x] for x in ("walk_normal_001", "walk_elderly_001",
                                                                      "run_normal_001")]  # fmt: skip
    p = _mana("browse", "--catalog", cat.root, "--tag", "no:such", "-o", tmp_path / "none")
    assert p.returncode == 1 and p.stderr.count("\n") == 1 and "no clip matches" in p.stderr
    p = _mana("browse", "--catalog", cat.root, "-o", Path(cat.root) / "inside")
    assert p.returncode != 0 and not (Path(cat.root) / "inside").exists()


def _synthetic(n: int) -> pa.Table:
    """``n`` clips as ``Catalog.clips()`` has them: every fourth derived from the three before."""
    i = np.arange(n)
    derived = i % 4 == 3
    contents, styles = np.array(["walk", "run", "wave"]), np.array(["normal", "elderly", "tired", "proud", "old"])
    tags = [[f"content:{contents[k % 3]}", f"style:{styles[k % 5]}", f"take:{k % 97:03d}"] for k in range(n)]
    ids = [f"c{k:016x}" for k in range(n)]
    parents = [[{"role": r, "pair": 0, "clip_id": ids[k - 3 + j], "digest": "0"} for j, r in
                enumerate(("a", "a_prime", "b"))] if derived[k] else None for k in range(n)]  # fmt: skip
    return pa.table({
        "clip_id": ids,
        "name": [f"clip <{k}> \"take\"" for k in range(n)],
        "kind": np.where(derived, "derived", "captured"),
        "recipe": pa.array([("style-elderly" if d else None) for d in derived], pa.string()),
        "frames": (i * 7919) % 500 + 10,
        "fps": np.full(n, 30.0),
        "duration": ((i * 7919) % 500 + 10) / 30.0,
        "fit_residual": pa.array([(k % 1000) / 1000 if derived[k] else None for k in range(n)], pa.float64()),
        "tags": tags,
        "warnings": [["fit_residual"] if derived[k] and k % 1000 > 900 else [] for k in range(n)],
        "parents": pa.array(parents, pa.list_(pa.struct([("role", pa.string()), ("pair", pa.int32()),
                                                          ("clip_id", pa.string()), ("digest", pa.string())]))),
    })  # fmt: skip


def test_browse_100k_clips_first_render_under_2s(browser, tmp_path):
    n = 100_000
    table = _synthetic(n)
    done = write_browse(tmp_path / "big", table, None, title="synthetic")
    assert done.files == 0 and not (tmp_path / "big" / "clips").exists()
    pg, errors = _open(browser, done.index)
    try:
        first = pg.evaluate("window.manaFirstRender")
        print(f"100,000 clips: first render after {first:.0f} ms")
        assert first < 2000, f"first render after {first:.0f} ms"
        assert _count(pg) == n and pg.locator("#targets tbody tr").count() == PAGE_ROWS
        assert "page 1 of 1000" in pg.inner_text("#pageno")
        # Filters over the columnar arrays, every row checked.
        tags = table.column("tags").to_pylist()
        pg.fill("#tagfilter", "style:elderly content:run")
        assert _count(pg) == sum(1 for t in tags if "style:elderly" in t and "content:run" in t)
        pg.fill("#tagfilter", "")
        pg.select_option("#rangecol", "frames")
        pg.fill("#rangemin", "100")
        pg.fill("#rangemax", "199")
        frames = table.column("frames").to_numpy()
        assert _count(pg) == int(((frames >= 100) & (frames <= 199)).sum())
        t0 = pg.evaluate("performance.now()")
        pg.fill("#rangemax", "150")
        assert pg.evaluate("performance.now()") - t0 < 1000  # a filter answers while one types
        pg.click("#next")
        assert "page 2 of" in pg.inner_text("#pageno")
        # A derived row: its parents are linked; the player says there are no positions here.
        pg.click("#clear")
        pg.goto(done.index.resolve().as_uri() + "#clip=c0000000000000007")
        pg.wait_for_selector("#parents a")
        assert pg.locator("#parents a").all_inner_texts() == ['clip <4> "take"', 'clip <5> "take"', 'clip <6> "take"']
        assert errors == []
    finally:
        pg.close()


def test_browse_index_is_columnar(catalog):
    cat, ids = catalog
    index = browse_index(cat.clips())
    cols = {c["name"]: c for c in index["columns"]}
    assert cols["kind"]["type"] == "cat" and sorted(cols["kind"]["levels"]) == ["captured", "derived"]
    assert cols["tags"]["type"] == "list" and len(cols["tags"]["offsets"]) == index["n"] + 1
    assert cols["suggested_tags"]["offsets"] is None and index["similar"] == {}
    row = cols["clip_id"]["values"].index(ids["derived"])
    assert set(index["parents"]) == {str(row)}
    parents = [cols["clip_id"]["values"][t] for t, _, _ in index["parents"][str(row)]]
    assert parents == [ids[x] for x in ("walk_normal_001", "walk_elderly_001", "run_normal_001")]
    assert [index["roles"][r] for _, r, _ in index["parents"][str(row)]] == ["a", "a_prime", "b"]


def test_browse_neighbours_are_the_similar_commands(catalog):
    """One list per clip, the nearest first, as ``catalog.similar.neighbours`` gives them."""
    from catalog.similar import neighbours
    from viz.browse import catalog_neighbours

    cat, ids = catalog
    got = catalog_neighbours(cat, list(ids.values()), 3)
    assert set(got) == set(ids.values()) and all(len(v) == 3 for v in got.values())
    for cid, found in got.items():
        assert found == [(n.clip_id, n.distance) for n in neighbours(cat, cid, 3)]


def test_browse_shows_suggested_tags_with_their_confidence(catalog):
    """The clip view's suggested tags ({tag, confidence}) become "tag 0.92" chips."""
    from viz.browse import browse_index

    cat, _ = catalog
    table = cat.clips()
    kind = pa.struct([("tag", pa.string()), ("confidence", pa.float64())])
    rows = [[{"tag": "content:walk", "confidence": 0.9234}]] + [None] * (table.num_rows - 1)
    at = table.schema.get_field_index("suggested_tags")
    column = pa.array(rows, pa.list_(kind))
    table = table.set_column(at, "suggested_tags", column) if at >= 0 else table.append_column("suggested_tags", column)
    col = {c["name"]: c for c in browse_index(table, None, positions=False)["columns"]}["suggested_tags"]
    assert col["vocab"] == ["content:walk 0.92"] and col["offsets"][:3] == [0, 1, 1]
