"""An example-set recipe (``pair_by = ["content", "take"]``) through real runs: ``mana enrich``'s
dry run, the enrich flow and the nightly in a real Prefect run (prefect_test_harness): which
targets are enriched, which are reported with their captured counterpart, and the pair
weights each B' keeps (run record, provenance, report, lineage)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from prefect.testing.utilities import prefect_test_harness

from catalog import Catalog
from catalog.enrich import _examples, _prepared
from catalog.ingest import ingest
from catalog.query import lineage, query
from catalog.recipe_parse import load_recipe
from catalog.recipes import resolve
from catalog.runs import COMPUTED, COUNTERPART
from engine.config import AnalogyConfig
from flows.enrich import enrich, nightly, summary_of

ROOT = Path(__file__).resolve().parents[1]
BANDAI = ROOT / "data_samples" / "bandai"
SET = ROOT / "recipes" / "set-elderly.toml"
ENRICHED = ["walk-turn-left_normal_001", "walk_normal_002", "wave-right-hand_normal_001"]
COUNTERPARTS = {
    "raise-up-left-hand_normal_001": "raise-up-left-hand_elderly_001",
    "raise-up-right-hand_normal_001": "raise-up-right-hand_elderly_001",
    "run_normal_001": "run_elderly_001",
    "walk_normal_001": "walk_elderly_001",
}


@pytest.fixture(scope="module", autouse=True)
def harness():
    with prefect_test_harness(server_startup_timeout=120):
        yield


def _catalog(root: Path) -> Catalog:
    cat = Catalog.create(root / "cat")
    assert ingest(cat, [BANDAI], workers=1).ok
    return cat


def _short(name: str | None) -> str:
    return (name or "").removeprefix("dataset-2_")


def _mana(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mana.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=300)  # fmt: skip


def test_the_dry_run_names_unpaired_clips_and_counterparts(tmp_path):
    cat = _catalog(tmp_path)
    p = _mana("enrich", "--catalog", cat.root, "--recipe", SET, "--dry-run")
    assert p.returncode == 0, p.stderr
    out = p.stdout
    assert "recipe set-elderly: 3 to compute, 0 already derived, 0 failed before, 4 with a captured counterpart" in out
    for name in ENRICHED:
        assert f"would compute dataset-2_{name} (" in out
    for target, a_prime in COUNTERPARTS.items():
        assert f"captured counterpart dataset-2_{target} (c" in out and f"its A' dataset-2_{a_prime} (c" in out
    unpaired = sorted(line.split(" (")[0].strip() for line in out.splitlines() if line.strip().startswith("unpaired"))
    assert unpaired == [f"unpaired A dataset-2_{n}" for n in sorted(ENRICHED)]  # no elderly take of theirs
    p = _mana("enrich", "--catalog", cat.root, "--recipe", SET, "--dry-run", "--format", "json")
    got = json.loads(p.stdout)
    assert [_short(e["a_name"]) for e in got["examples"]] == sorted(COUNTERPARTS)
    assert {_short(c["name"]): _short(c["a_prime_name"]) for c in got["counterparts"]} == COUNTERPARTS
    assert sorted(_short(u["name"]) for u in got["unpaired"]) == sorted(ENRICHED) and len(got["would_compute"]) == 3


def test_enrich_and_nightly_run_an_example_set(tmp_path):
    cat = _catalog(tmp_path)
    resolved = resolve(cat, load_recipe(SET))
    pair_ids = [[a["clip_id"], ap["clip_id"]] for a, ap in resolved.pairs]
    s = enrich(str(cat.root), str(SET))
    assert (s.targets, s.computed, s.failed, s.with_counterpart) == (7, 3, 0, 4)
    assert s.examples == pair_ids and len(pair_ids) == 4
    done = {_short(r.name): r for r in s.rows if r.status == COMPUTED}
    assert sorted(done) == ENRICHED
    assert {_short(r.name): _short(r.counterpart_name) for r in s.rows if r.status == COUNTERPART} == COUNTERPARTS
    assert all(r.b_prime is None for r in s.rows if r.status == COUNTERPART)
    # No B' of a target that has its own elderly take: only the three without one.
    derived = query(cat, kind="derived", recipe="set-elderly")
    assert sorted(_short(n).removesuffix(" -> set-elderly") for n in derived["name"]) == ENRICHED
    for name, row in done.items():
        w = row.pair_weights
        # Every pair has a weight; those used sum to 1, a pair left out weighs 0.
        assert len(w) == 4 and sum(w) == pytest.approx(1.0) and all(x >= 0 for x in w), (name, w)
        assert all(w[k] == 0.0 for k in row.excluded_pairs or []), (name, w, row.excluded_pairs)
        # The provenance keeps every pair, by id and name, with its weight, heaviest first.
        prov = cat.provenance(row.b_prime)["example_pairs"]
        assert sorted(p["pair"] for p in prov) == [0, 1, 2, 3]
        assert [p["weight"] for p in prov] == sorted(w, reverse=True)
        assert all([p["a"], p["a_prime"]] == pair_ids[p["pair"]] and w[p["pair"]] == p["weight"] for p in prov)
        assert {_short(p["a_prime_name"]) for p in prov} == set(COUNTERPARTS.values())
        # The whole set was fitted: four A and four A' parents, and B.
        parents = query(cat, kind="derived").set_index("clip_id").loc[row.b_prime, "parents"]
        assert sorted((p["role"], p["pair"]) for p in parents) == sorted(
            [("a", k) for k in range(4)] + [("a_prime", k) for k in range(4)] + [("b", 0)])  # fmt: skip
        # mana lineage shows the weights: on the node, and on each A and A' parent.
        tree = lineage(cat, row.b_prime)
        assert [p["weight"] for p in tree["example_pairs"]] == [p["weight"] for p in prov]
        assert all(p["weight"] == w[p["pair"]] for p in tree["parents"] if p["role"] in ("a", "a_prime"))
    # `mana lineage` says each A's and A''s weight, as the provenance holds it.
    wave = done["wave-right-hand_normal_001"]
    p = _mana("lineage", "--catalog", cat.root, wave.b_prime)
    assert p.returncode == 0, p.stderr
    said = sorted(line.split()[0] + " " + line.rsplit(" ", 1)[-1] for line in p.stdout.splitlines() if "weight" in line)
    assert said == sorted(f"[{role}{k}] {w:.2f}" for k, w in enumerate(wave.pair_weights) for role in ("a", "a_prime"))
    # The report: each computed target's pair weights, the counterparts named.
    html = Path(s.report).read_text(encoding="utf-8")
    meta = json.loads(html.split('<script type="application/json" id="mana-meta">')[1].split("</script>")[0])
    cols = meta["columns"]
    rows = {_short(r[cols.index("name")]): dict(zip(cols, r, strict=True)) for r in meta["rows"]}
    assert sorted(rows) == sorted([*ENRICHED, *COUNTERPARTS])
    for name in ENRICHED:
        ranked = sorted(enumerate(done[name].pair_weights), key=lambda kw: (-kw[1], kw[0]))
        top_k, top_w = ranked[0]
        kind = _short(resolved.example_pairs()[top_k]["a_name"]).removesuffix("_normal_001")
        assert rows[name]["pair_weights"].startswith(f"{kind} {top_w:.2f}"), rows[name]  # the pair by its kind
        assert players_pair(meta, name) == top_k
    for k, (target, a_prime) in enumerate(COUNTERPARTS.items()):
        assert rows[target]["status"] == f"captured counterpart: dataset-2_{a_prime}"
        assert players_pair(meta, target) == k  # shown with its own pair: itself as A, its A'
    assert meta["hidden"] == ["tags"]

    # The nightly: the same set is done (same derivation keys), another style's set is computed.
    recipes = tmp_path / "recipes"
    recipes.mkdir()
    for name in ("set-elderly.toml", "set-exhausted.toml"):
        shutil.copy(ROOT / "recipes" / name, recipes / name)
    state = nightly(str(cat.root), str(recipes), workers=2, return_state=True)
    r = summary_of(state)
    assert state.is_completed(), state.message
    by = {x.recipe: x for x in r["recipes"]}
    assert (by["set-elderly"].computed, by["set-elderly"].skipped, by["set-elderly"].with_counterpart) == (0, 3, 4)
    ex = by["set-exhausted"]
    assert (ex.computed, ex.with_counterpart, len(ex.examples)) == (5, 2, 2), ex.to_dict()
    assert {_short(r.name) for r in ex.rows if r.status == COUNTERPART} == {"walk_normal_001",
                                                                              "wave-right-hand_normal_001"}
    assert all(len(r.pair_weights) == 2 and sum(r.pair_weights) == pytest.approx(1.0)
               for r in ex.rows if r.status == COMPUTED)  # fmt: skip


def players_pair(meta: dict, name: str) -> int | None:
    """The example pair the report's player shows first with target ``name``."""
    return next(p.get("pair") for p in meta["targets"] if _short(p["title"].split("  ")[0]) == name)


def test_a_set_is_read_once_per_worker_and_kept_whole(tmp_path):
    """A set of 10 pairs (20 clips, more than the memo keeps of other sets) is read once: the
    next batch gets the very same Motions, none evicted by the set itself."""
    cat = _catalog(tmp_path)
    ids = list(cat.table().column("clip_id").to_pylist())[:20]
    pairs = list(zip(ids[0::2], ids[1::2], strict=True))
    first = _examples(cat, pairs)
    again = _examples(Catalog(cat.root), pairs)
    assert len(first[0]) == len(first[1]) == 10
    assert all(x is y for x, y in zip(first[0] + first[1], again[0] + again[1], strict=True))
    assert [m.name for m in first[0]] == [cat.row(a)["name"] for a, _ in pairs]


def test_a_set_is_prepared_once_per_worker(tmp_path):
    """The work that depends on the examples alone (their A'->A alignments, scores) is done
    once per worker and recipe, not once per target."""
    cat = _catalog(tmp_path)
    resolved = resolve(cat, load_recipe(SET))
    pairs = [(a["clip_id"], ap["clip_id"]) for a, ap in resolved.pairs]
    config = AnalogyConfig()
    first = _prepared(cat, pairs, config)
    assert first.n_pairs == 4 and [m.name for m in first.a_prime] == [ap["name"] for _, ap in resolved.pairs]
    assert _prepared(Catalog(cat.root), pairs, config) is first
    other = _prepared(cat, pairs, AnalogyConfig(root_mode="world"))  # other settings: prepared again
    assert other is not first and other.n_pairs == 4
