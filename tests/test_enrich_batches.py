"""catalog.enrich without Prefect: a batch's B' reaches the commit through the result cache,
and a lost or damaged cache entry costs one target, never the batch."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from catalog import Catalog
from catalog.cache import ResultCache
from catalog.descriptors import columns_of
from catalog.enrich import commit_outcomes, compute_batch, prepare
from catalog.ingest import ingest
from catalog.query import query
from catalog.recipe_parse import parse_recipe

BANDAI = Path(__file__).resolve().parents[1] / "data_samples" / "bandai"
RECIPE = parse_recipe(
    {
        "name": "elderly",
        "examples": {"a": ["content:walk", "style:normal"], "a_prime": ["content:walk", "style:elderly"]},
        "targets": {"tags": ["content:run"], "exclude": ["style:elderly"]},
        "output": {"set_tags": ["style:elderly"]},
    },
    "test",
)


@pytest.fixture()
def cat(tmp_path: Path) -> Catalog:
    src = tmp_path / "src"
    src.mkdir()
    for f in BANDAI.glob("dataset-2_*.bvh"):
        if f.stem.startswith(("dataset-2_walk_", "dataset-2_run_")):
            shutil.copy(f, src / f.name)
    c = Catalog.create(tmp_path / "cat")
    assert ingest(c, [src], workers=1).ok
    return c


def test_batch_results_travel_through_the_cache(cat):
    the_plan = prepare(cat, RECIPE)
    assert len(the_plan.todo) == 5
    outcomes = compute_batch(cat.root, RECIPE, the_plan.pair_ids(), the_plan.todo)
    assert [o.status for o in outcomes] == ["computed"] * 5
    assert all(o.channels is None for o in outcomes)  # nothing big in the task's result
    cache = ResultCache(cat.cache_dir / "results")
    expected = {o.job.target: cache.get(o.job.key).channels for o in outcomes}
    ids = commit_outcomes(cat, the_plan, outcomes)
    assert len(ids) == 5
    fresh = Catalog(cat.root)
    for target, cid in ids.items():
        np.testing.assert_array_equal(fresh.read_motion(cid).channels, expected[target])
    # The workers describe B' (their kinematics at hand); the index holds what B' read back gives.
    assert all(o.described is not None for o in outcomes)
    by_id = {r["clip_id"]: r for r in query(fresh, kind="derived").to_dict("records")}
    for cid in ids.values():
        again = columns_of(fresh.read_motion(cid))
        assert by_id[cid]["descriptor_version"] == again["descriptor_version"]
        np.testing.assert_array_equal(np.array(by_id[cid]["descriptor"]), np.array(again["descriptor"]))


def test_a_result_lost_before_the_commit_fails_alone(cat):
    the_plan = prepare(cat, RECIPE)
    outcomes = compute_batch(cat.root, RECIPE, the_plan.pair_ids(), the_plan.todo)
    lost = outcomes[2]
    cache = ResultCache(cat.cache_dir / "results")
    next((cat.cache_dir / "results").rglob(f"{lost.job.key}.npz")).unlink()
    ids = commit_outcomes(cat, the_plan, outcomes)
    assert lost.job.target not in ids and len(ids) == 4
    assert lost.status == "failed" and "left the cache" in lost.error
    assert len(query(Catalog(cat.root), kind="derived")) == 4
    # The rerun plans the lost one again, and only it.
    again = prepare(Catalog(cat.root), RECIPE)
    assert [j.target for j in again.todo] == [lost.job.target]
    assert cache.get(lost.job.key) is None


def test_a_damaged_cache_entry_is_a_miss(cat):
    the_plan = prepare(cat, RECIPE)
    job = the_plan.todo[0]
    first = compute_batch(cat.root, RECIPE, the_plan.pair_ids(), [job])
    assert first[0].status == "computed"
    path = next((cat.cache_dir / "results").rglob(f"{job.key}.npz"))
    path.write_bytes(path.read_bytes()[:100])  # what a power cut could leave
    cache = ResultCache(cat.cache_dir / "results")
    assert cache.get(job.key) is None
    again = compute_batch(cat.root, RECIPE, the_plan.pair_ids(), [job])
    assert again[0].status == "computed"  # recomputed, and the entry rewritten whole
    assert cache.get(job.key) is not None
    hit = compute_batch(cat.root, RECIPE, the_plan.pair_ids(), [job])
    assert hit[0].status == "cached"


def test_a_run_commits_through_a_catalog_that_keeps_no_descriptors(cat):
    # The flow's own Catalog (``RUN_WITHOUT``): its index without descriptors, the same rows
    # otherwise; what it commits is described in the index all the same.
    from catalog.enrich import RUN_WITHOUT
    from catalog.errors import CatalogError

    lean = Catalog(cat.root, without=RUN_WITHOUT)
    full = cat.table()
    assert "descriptor" not in lean.table().column_names
    assert lean.table().equals(full.drop_columns(["descriptor"]))
    with pytest.raises(CatalogError, match="keeps no descriptors"):
        lean.clips()
    the_plan = prepare(cat, RECIPE)
    outcomes = compute_batch(cat.root, RECIPE, the_plan.pair_ids(), the_plan.todo[:2])
    ids = commit_outcomes(lean, the_plan, outcomes)
    assert len(ids) == 2 and lean.table().num_rows == full.num_rows + 2
    after = Catalog(cat.root).clips()
    rows = {r["clip_id"]: r for r in after.to_pylist() if r["clip_id"] in ids.values()}
    assert len(rows) == 2
    for o in outcomes:
        np.testing.assert_allclose(rows[ids[o.job.target]]["descriptor"], o.described["descriptor"], rtol=1e-6)
