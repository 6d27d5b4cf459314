"""The enrich pipeline in a real Prefect run (prefect_test_harness): results, provenance,
incremental reruns by content, per-target failures, broken recipes."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
from catalogs import ELDERLY
from prefect.testing.utilities import prefect_test_harness
from report_files import page_meta, target_clips

from catalog import Catalog
from catalog.ingest import ingest
from catalog.query import query
from catalog.recipes import RecipeError, load_recipe, parse_recipe, resolve
from engine.bvh import read_bvh, write_bvh
from engine.motion import Motion
from flows.enrich import enrich, nightly, summary_of

ROOT = Path(__file__).resolve().parents[1]
BANDAI = ROOT / "data_samples" / "bandai"
RECIPE = ELDERLY


@pytest.fixture(scope="module", autouse=True)
def harness():
    with prefect_test_harness(server_startup_timeout=120):
        yield


def _catalog(tmp_path: Path, labels: list[str] | None = None) -> Catalog:
    src = tmp_path / "src"
    src.mkdir()
    for f in sorted(BANDAI.glob("*.bvh")):
        if labels is None or any(f.stem.endswith(lbl) for lbl in labels):
            shutil.copy(f, src / f.name)
    cat = Catalog.create(tmp_path / "cat")
    assert ingest(cat, [src], workers=1).ok
    return cat


def _perturbed(src: Path, dst: Path, delta: float) -> None:
    m = read_bvh(src)
    values = m.channels.copy()
    values[:, 4] += delta  # a small change of one rotation channel: a new clip by content
    write_bvh(Motion(m.skeleton, values, m.frame_time), dst)


def test_enrich_end_to_end_with_provenance(tmp_path):
    cat = _catalog(tmp_path)
    s = enrich(str(cat.root), RECIPE)
    assert s.targets == 5 and s.computed == 5 and s.failed == 0 and s.skipped == 0
    out = query(cat, tags_all=["style:elderly", "recipe:elderly"], kind="derived")
    assert sorted(out["clip_id"]) == sorted(s.clips)
    b_rows = {r.target: r for r in s.rows}
    for _, row in out.iterrows():
        parents = {p["role"]: p for p in row["parents"]}
        assert set(parents) == {"a", "a_prime", "b"}
        b = cat.row(parents["b"]["clip_id"])
        assert row["length_ratio"] == pytest.approx(row["frames"] / b["frames"])
        assert row["fit_residual"] == pytest.approx(b_rows[b["clip_id"]].fit_residual)
        assert row["flow_run_id"] == s.run_id and row["flow_run_name"]
        assert json.loads(row["params"])["w_a"] == 8.0 and row["engine_version"] and row["derivation_key"]
        assert "style:normal" not in row["tags"] and "kind:captured" not in row["tags"]
        assert row["name"] == f"{b['name']} -> elderly" and b["name"] == Path(b["source"]).stem
        assert row["fps"] == 30 and row["frame_time"] == b["frame_time"] == 0.0333333
        with h5py.File(cat.shards / row["shard"], "r") as f:
            assert f["clips"][row["clip_id"]].attrs["name"] == row["name"]
    run = json.loads((cat.root / "runs" / f"{s.run_id}.json").read_text())
    assert run["computed"] == 5 and len(run["rows"]) == 5
    html = Path(s.report).read_text()
    assert Path(s.report).name == "index.html" and Path(s.report).parent.parent == cat.root / "reports"
    assert all(t in html for t in b_rows) and "http://" not in html.replace("http://www.w3.org", "")
    again = subprocess.run(
        [
            sys.executable,
            "-m",
            "mana.cli",
            "report",
            "--catalog",
            str(cat.root),
            "--run",
            s.run_id[:8],
            "-o",
            str(tmp_path / "r"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert again.returncode == 0, again.stderr
    assert all(t in (tmp_path / "r" / "index.html").read_text() for t in b_rows)
    # The flow's report (streamed, players encoded in the workers) shows the same frames as
    # one written afterwards from the catalog.
    def blocks(page: Path) -> dict[str, str]:
        return {c[r]["id"]: c[r]["data"] for c in target_clips(page) for r in ("b", "bp") if c[r]}

    streamed, rewritten = blocks(Path(s.report)), blocks(tmp_path / "r" / "index.html")
    assert len(streamed) == 10 and streamed == rewritten
    # The recipe's example pair is in the page once, for the player next to every target; each
    # target's row carries its tags (for the page's filter).
    meta = page_meta(Path(s.report))
    assert [(e["a"]["id"], e["ap"]["id"]) for e in meta["examples"]] == [("e0a", "e0ap")]
    assert html.count('"id":"e0a"') == 1
    assert all(c[r]["curves"] for c in target_clips(Path(s.report)) for r in ("b", "bp"))
    tags = meta["rows"][0][meta["columns"].index("tags")]
    assert "content:" in tags and set(tags.split()) == set(cat.row(meta["rows"][0][0])["tags"])


def test_reruns_compute_only_what_is_new(tmp_path):
    cat = _catalog(tmp_path)
    first = enrich(str(cat.root), RECIPE)
    assert first.computed == 5
    again = enrich(str(cat.root), RECIPE)
    assert (again.computed, again.cached, again.skipped) == (0, 0, 5)
    # three new targets
    new = tmp_path / "new"
    new.mkdir()
    for k, lbl in enumerate(["run_normal_001", "wave-right-hand_normal_001", "raise-up-left-hand_normal_001"]):
        _perturbed(BANDAI / f"dataset-2_{lbl}.bvh", new / f"dataset-2_{lbl.rsplit('_', 1)[0]}_00{k + 7}.bvh", 0.01)
    assert len(ingest(cat, [new], workers=1).added) == 3
    more = enrich(str(cat.root), RECIPE)
    assert (more.computed, more.skipped) == (3, 5)
    # a changed parameter recomputes everything
    changed = {**RECIPE, "engine": {"w_a": 4.0}}
    assert enrich(str(cat.root), changed).computed == 8
    # a changed example clip changes every derivation key of the recipe
    ex = tmp_path / "ex"
    ex.mkdir()
    _perturbed(BANDAI / "dataset-2_walk_elderly_001.bvh", ex / "dataset-2_walk_elderly_009.bvh", 0.01)
    ingest(cat, [ex], workers=1)
    pinned = {**RECIPE, "examples": {"pairs": [[_id(cat, "walk_normal_001"), _id(cat, "walk_elderly_009")]]}}
    assert enrich(str(cat.root), pinned).computed == 8


def _id(cat: Catalog, label: str) -> str:
    df = cat.frame()
    return df[df["source"].str.endswith(f"dataset-2_{label}.bvh")]["clip_id"].iloc[0]


def test_failing_targets_fail_alone(tmp_path):
    cat = _catalog(tmp_path, ["walk_normal_001", "walk_elderly_001", "run_normal_001", "wave-right-hand_normal_001"])
    ingest(cat, [ROOT / "data_samples" / "cmu"], tags=["style:normal"], workers=1)  # another skeleton
    wave = _id(cat, "wave-right-hand_normal_001")
    row = cat.row(wave)
    with h5py.File(cat.shards / row["shard"], "r+") as f:
        del f["clips"][wave]["channels"]  # a corrupt shard
    recipe = {**RECIPE, "targets": {"tags": ["style:normal"], "exclude": ["content:walk"], "kind": "captured"}}
    state = enrich(str(cat.root), recipe, return_state=True)
    s = summary_of(state)  # the summary of a run that ends Failed, as `run_enrich` returns it
    assert s.computed == 1 and s.failed == 2
    assert state.is_failed() and state.message.startswith("2 of 3 target(s) failed: "), state.message
    reasons = {f["target"]: f["reason"] for f in s.failures}
    assert wave in reasons and "shard" in reasons[wave]
    cmu = [t for t in reasons if t != wave][0]
    assert "skeletons do not match" in reasons[cmu]
    assert len(query(cat, kind="derived")) == 1
    # A rerun reports the engine's failure from the cache (no batch runs for it); the reading
    # error is tried again, as the shard may have been repaired since.
    again = summary_of(enrich(str(cat.root), recipe, return_state=True))
    known = {f["target"]: f.get("known", False) for f in again.failures}
    assert (again.computed, again.skipped, again.failed) == (0, 1, 2)
    assert known == {cmu: True, wave: False}
    assert {f["target"]: f["reason"] for f in again.failures}[cmu] == reasons[cmu]
    retried = summary_of(enrich(str(cat.root), recipe, retry_failed=True, return_state=True))
    assert [f.get("known", False) for f in retried.failures] == [False, False] and retried.failed == 2


def test_dry_run_lists_without_computing(tmp_path):
    cat = _catalog(tmp_path)
    s = enrich(str(cat.root), RECIPE, dry_run=True)
    assert len(s.would_compute) == 5 and s.computed == 0 and len(query(cat, kind="derived")) == 0


def test_nightly_runs_every_recipe_and_reports_broken_ones(tmp_path):
    cat = _catalog(tmp_path)
    recipes = tmp_path / "recipes"
    recipes.mkdir()
    for name in ("style-elderly.toml", "rhythm-exhausted.toml"):
        shutil.copy(ROOT / "recipes" / name, recipes / name)
    (recipes / "broken.toml").write_text('name = "broken"\n[examples]\na = ["content:walk"]\n')
    # Sorted first: a slope limit that once ran out of memory fails its own recipe as it is read.
    huge = (ROOT / "recipes" / "style-elderly.toml").read_text().replace("[engine]", "[engine]\nslope = 1000000000000")
    (recipes / "a-huge-slope.toml").write_text(huge.replace('name = "style-elderly"', 'name = "huge"'))
    state = nightly(str(cat.root), str(recipes), return_state=True)
    r = summary_of(state)
    assert state.is_failed() and state.message.startswith("2 of 4 recipe(s) failed: "), state.message
    assert [x.recipe for x in r["recipes"]] == ["rhythm-exhausted", "style-elderly"]
    assert r["computed"] == 5 + 3
    reasons = sorted(b["reason"] for b in r["broken"])
    assert len(reasons) == 2 and "a-huge-slope.toml: engine.slope: must be" in reasons[0]
    assert "broken.toml" in reasons[1]


def test_shipped_recipes_resolve_on_the_samples(tmp_path):
    cat = _catalog(tmp_path)
    counts = {}
    for path in sorted((ROOT / "recipes").glob("*.toml")):
        resolved = resolve(cat, load_recipe(path))
        counts[path.stem] = (len(resolved.pairs), len(resolved.targets), len(resolved.counterparts))
    # An example set pairs every kind held in both styles; its targets that are an example A
    # have a captured counterpart and are not enriched (tests/test_example_sets.py).
    assert counts == {
        "content-run": (1, 6, 0),
        "multi-masculine": (1, 5, 0),
        "rhythm-exhausted": (1, 3, 0),
        "set-active": (2, 5, 2),
        "set-elderly": (4, 3, 4),
        "set-exhausted": (2, 5, 2),
        "set-feminine": (2, 5, 2),
        "set-masculine": (3, 4, 3),
        "set-youthful": (2, 5, 2),
        "style-elderly": (1, 5, 0),
    }


@pytest.mark.parametrize(
    ("data", "field"),
    [
        ({**RECIPE, "colour": "red"}, "colour: unknown key"),
        ({**RECIPE, "engine": {"w_a": "much"}}, "engine.w_a: must be float"),
        ({**RECIPE, "engine": {"root": "sideways"}}, "engine.root: must be one of"),
        ({**RECIPE, "targets": {"tags": []}}, "targets: empty query"),
        ({**RECIPE, "examples": {"a": ["content:walk"]}}, "examples.a_prime: required"),
        (
            {**RECIPE, "examples": {"a": ["walk"], "a_prime": ["content:walk"]}},
            "examples.a: tag 'walk' is not KEY:VALUE",
        ),
        ({k: v for k, v in RECIPE.items() if k != "name"}, "name: required"),
    ],
)
def test_broken_recipes_name_the_field(data, field):
    with pytest.raises(RecipeError, match="recipe bad.toml: " + field.replace("(", r"\(")):
        parse_recipe(data, "bad.toml")


def test_recipe_queries_are_checked_against_the_catalog(tmp_path):
    cat = _catalog(tmp_path)
    ingest(cat, [ROOT / "data_samples" / "cmu"], tags=["content:walk", "style:elderly", "take:002"], workers=1)
    with pytest.raises(RecipeError, match="examples: example clips have 2 different skeletons"):
        resolve(cat, parse_recipe(RECIPE, "r.toml"))
    with pytest.raises(RecipeError, match="examples.a: query .* matches no clip"):
        resolve(cat, parse_recipe({**RECIPE, "examples": {"a": ["content:fly"], "a_prime": ["content:walk"]}}, "r"))
    p = subprocess.run(
        [sys.executable, "-m", "mana.cli", "enrich", "--catalog", str(cat.root), "--recipe", str(tmp_path / "no.toml")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 1 and "no.toml: cannot read" in p.stderr and len(p.stderr.strip().splitlines()) == 1


def test_cached_results_are_reused_by_content(tmp_path):
    """A result computed but never committed (a killed run) is picked up from CAT/cache."""
    cat = _catalog(tmp_path)
    s = enrich(str(cat.root), RECIPE)
    derived = query(cat, kind="derived")
    # Forget the committed clips (as if the run died before its commit) but keep the cache.
    for part in cat.index_dir.glob("part-*.parquet"):
        import pyarrow.parquet as pq

        if pq.read_table(part).column("kind").to_pylist()[0] == "derived":
            part.unlink()
    assert len(query(Catalog(cat.root), kind="derived")) == 0
    again = enrich(str(cat.root), RECIPE)
    assert (again.computed, again.cached) == (0, 5)
    assert sorted(again.clips) == sorted(s.clips) == sorted(derived["clip_id"])
    assert np.isfinite(query(Catalog(cat.root), kind="derived")["fit_residual"]).all()


def test_a_fragment_take_is_left_out_and_said_so(tmp_path):
    """pair_by = "take" pairs take 003 of the walks, whose normal take is a 31-frame fragment
    (NOTES 21): every B' leaves it out, its rows and the run summary say so."""
    cat = _catalog(tmp_path, ["walk_normal_001", "walk_elderly_001", "run_normal_001", "wave-right-hand_normal_001"])
    extra = tmp_path / "takes"
    extra.mkdir()
    walk = read_bvh(BANDAI / "dataset-2_walk_normal_002.bvh")
    write_bvh(walk.trim(100, 131), extra / "dataset-2_walk_normal_003.bvh")
    _perturbed(BANDAI / "dataset-2_walk_elderly_001.bvh", extra / "dataset-2_walk_elderly_003.bvh", 0.01)
    assert len(ingest(cat, [extra], workers=1).added) == 2
    recipe = {**RECIPE, "targets": {"tags": ["style:normal"], "exclude": ["content:walk"]}}
    s = enrich(str(cat.root), recipe)
    assert s.computed == 2 and s.failed == 0
    frag = _id(cat, "walk_normal_003")
    verdict = s.rows[0].verdict
    assert s.to_dict()["excluded_pairs"] == [
        {"pair": 1, "a": frag, "a_prime": _id(cat, "walk_elderly_003"), "targets": 2, "verdict": verdict}
    ]
    assert verdict == "pair 1 excluded: A/A' lengths 31/414 frames 13.4 > 5"
    assert all(r.excluded_pairs == [1] and r.verdict == verdict for r in s.rows)
    assert "&#9888; 2 target(s): pair 1 excluded: A/A&#x27; lengths 31/414" in Path(s.report).read_text()
    out = query(cat, kind="derived")
    assert len(out) == 2
    for _, row in out.iterrows():
        assert list(row["excluded_pairs"]) == [1] and row["verdict"].startswith("pair 1 excluded")
        scores = json.loads(row["pair_scores"])
        assert [p["excluded"] for p in scores] == [False, True] and scores[1]["frames_a"] == 31
        assert {p["role"]: p["pair"] for p in row["parents"] if p["clip_id"] == frag} == {"a": 1}


def test_feet_a_skeleton_lacks_fail_each_target_by_name(tmp_path):
    cat = _catalog(tmp_path, ["walk_normal_001", "walk_elderly_001", "run_normal_001"])
    recipe = {**RECIPE, "engine": {"feet": [["Heel_L", "Toes_L"], ["Foot_R", "Toes_R"]], "cleanup": True}}
    s = summary_of(enrich(str(cat.root), recipe, return_state=True))
    assert (s.computed, s.failed) == (0, 1)
    (failure,) = s.failures
    assert failure["target"] == _id(cat, "run_normal_001")
    assert "run_normal_001" in failure["reason"] and "no joint named 'Heel_L'" in failure["reason"]
    assert "\n" not in failure["reason"]
