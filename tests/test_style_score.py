"""The style score of derived clips (catalog/style_score.py): set at commit by the catalog's own
style classifier, ≈ 0 for B itself and ≈ 1 for a real capture of the target style, null where
there is no style to score, queryable."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pyarrow.parquet as pq
import pytest
from cli_json import json_rows

from catalog import Catalog
from catalog.enrich import commit_outcomes, compute_batch, prepare
from catalog.fsck import fsck
from catalog.ingest import ingest
from catalog.integrity import PART_DIGEST_ATTR
from catalog.query import sql
from catalog.recipes import parse_recipe
from catalog.runs import RunSummary, style_text
from catalog.schema import INDEX_SCHEMA
from catalog.style_score import fit, tag_value, train
from mana.run_output import print_summary
from tests.catalogs import BANDAI

ROOT = Path(__file__).resolve().parents[1]


def _recipe(set_tags: list[str], name: str = "elderly"):
    return parse_recipe(
        {
            "name": name,
            "examples": {"a": ["content:walk", "style:normal"], "a_prime": ["content:walk", "style:elderly"]},
            "targets": {"tags": ["content:run", "style:normal"]},
            "output": {"set_tags": set_tags},
            # A walk pair carried onto a run in full: the defaults trust a walk little on a run
            # (its change pulled toward the offset), and this test is about the score, not that.
            "engine": {"relevance": "equal"},
        },
        "test",
    )


@pytest.fixture()
def cat(tmp_path: Path) -> Catalog:
    """The sample walks and runs: every style of walk take 001, five of run take 001."""
    src = tmp_path / "src"
    src.mkdir()
    for f in BANDAI.glob("dataset-2_*.bvh"):
        if f.stem.startswith(("dataset-2_walk_", "dataset-2_run_")):
            shutil.copy(f, src / f.name)
    c = Catalog.create(tmp_path / "cat")
    assert ingest(c, [src], workers=1).ok
    return c


def _rows(cat: Catalog) -> dict[str, dict]:
    return {r["name"].removeprefix("dataset-2_"): r for r in cat.table().to_pylist()}


def _enrich(cat: Catalog, recipe) -> dict:
    plan = prepare(cat, recipe)
    outcomes = compute_batch(cat.root, recipe, plan.pair_ids(), plan.todo)
    ids = commit_outcomes(cat, plan, outcomes)
    assert len(ids) == 1
    (cid,) = ids.values()
    return Catalog(cat.root).clip_row(cid) | {"plan": plan, "outcome": outcomes[0]}


def test_a_derived_clip_is_scored_at_commit_and_queryable(cat):
    row = _enrich(cat, _recipe(["style:elderly"]))
    score = row["style_score"]
    assert score is not None and 0.0 <= score <= 1.0
    assert row["outcome"].diagnostics["style_score"] == score  # what the run's summary shows
    # Trained once for the run: the plan keeps the classifier its commit used.
    plan = row["plan"]
    model = plan.scorer.model(cat, row["skeleton_id"])
    assert model is plan.scorer.model(cat, row["skeleton_id"]) and model.centroids.labels[1] == "elderly"
    # B' moved towards the elderly style, nearer its centroid than normal's (B itself scores 0).
    assert score > 0.5, score
    out = subprocess.run(
        [sys.executable, "-m", "mana.cli", "query", "--catalog", str(cat.root), "--where",
         "style_score > 0.5", "--format", "json"],
        capture_output=True, text=True, timeout=300, cwd=ROOT, env=dict(os.environ),
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert [r["clip_id"] for r in json_rows(out.stdout)] == [row["clip_id"]]
    got = sql(cat, "SELECT clip_id, style_score FROM clips WHERE style_score IS NOT NULL")
    assert list(got["clip_id"]) == [row["clip_id"]] and got["style_score"][0] == pytest.approx(score)


def test_the_run_summary_line_says_the_median_style_score(cat, capsys):
    row = _enrich(cat, _recipe(["style:elderly"]))
    summary = RunSummary.planned(row["plan"], "run-1")
    summary.add(row["outcome"], row["clip_id"], "run_normal_001")
    assert summary.median_style_score == pytest.approx(row["style_score"])
    again = RunSummary.from_dict(json.loads(json.dumps(summary.to_dict())))
    assert again.rows[0].style_score == pytest.approx(row["style_score"])
    print_summary(summary, "table")
    assert f"median style score {row['style_score']:.2f}" in capsys.readouterr().out
    assert style_text([RunSummary.planned(row["plan"], "none")]) == ""


def test_b_scores_0_and_a_real_capture_of_the_target_style_1(cat):
    rows = _rows(cat)
    b, elderly = rows["run_normal_001"], rows["run_elderly_001"]
    model = train(cat, b["skeleton_id"])
    f_b = model.features[b["clip_id"]]
    assert model.score(f_b, f_b, "normal", "elderly") == pytest.approx(0.0, abs=1e-9)
    real = model.score(model.features[elderly["clip_id"]], f_b, "normal", "elderly")
    assert real == pytest.approx(1.0, abs=0.2), real
    # And the other way round: the elderly take looks like itself, not like the normal one.
    back = model.score(f_b, model.features[elderly["clip_id"]], "elderly", "normal")
    assert back == pytest.approx(1.0, abs=0.2), back
    # Of a style the catalog has no captures of, or to the same style: no score.
    assert model.score(f_b, f_b, "normal", "sleepy") is None
    assert model.score(f_b, f_b, "normal", "normal") is None


def test_a_held_out_capture_is_recognised_by_the_score(cat):
    """Trained without run take 001 (the runs' only group), its elderly take still scores
    nearer elderly than normal from its normal take."""
    rows = _rows(cat)
    model = train(cat, rows["run_normal_001"]["skeleton_id"])
    names = [n for n in rows if n.startswith("walk_")]
    x = np.stack([model.features[rows[n]["clip_id"]] for n in names])
    styles = [tag_value(rows[n]["tags"], "style") for n in names]
    centroids = fit(x, styles, [n.rsplit("_", 1)[1] for n in names])
    held = type(model)(model.joints, model.reference, centroids, {})
    f_b, f_e = (model.features[rows[f"run_{s}_001"]["clip_id"]] for s in ("normal", "elderly"))
    assert held.score(f_e, f_b, "normal", "elderly") > 0.5


def test_no_style_tag_set_means_no_score(cat):
    row = _enrich(cat, _recipe(["content:jog"], name="jog"))
    assert row["style_score"] is None


def test_a_part_from_before_the_style_score_column_still_reads(tmp_path):
    cat = Catalog.create(tmp_path / "cat")
    shutil.copy(BANDAI / "dataset-2_run_normal_001.bvh", tmp_path)
    assert ingest(cat, [tmp_path / "dataset-2_run_normal_001.bvh"], workers=1).ok
    (part,) = cat.records.parts()
    old = pq.read_table(part).drop_columns(["style_score"])
    pq.write_table(old, part)
    batch = part.name[len("part-") : -len(".parquet")]
    with h5py.File(cat.shards / f"shard-{batch}.h5", "a") as f:
        f.attrs[PART_DIGEST_ATTR] = hashlib.sha256(part.read_bytes()).hexdigest()
    fresh = Catalog(cat.root)
    table = fresh.table()
    assert fresh.skipped == {} and table.column("style_score").to_pylist() == [None]
    assert table.schema.equals(INDEX_SCHEMA)
    assert fsck(Catalog(cat.root)).problems == []
    field = INDEX_SCHEMA.field("style_score")
    assert b"style classifier" in field.metadata[b"description"]
