"""One clip, many derivations: two recipes with the same engine settings make the same B' of
the targets they share; the index keeps one row per clip and a derivation record for each
later derivation (catalog/README.md, "Derivation records"). Real clips, real enrich (through
catalog.enrich and the CLI), real fsck."""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import h5py
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest

from catalog import Catalog
from catalog.derivations import DIGEST_ATTR, file_name
from catalog.enrich import Job, Outcome, commit_outcomes, compute_batch, prepare
from catalog.fsck import fsck
from catalog.query import lineage, query, sql
from catalog.recipe_parse import parse_recipe
from catalog.recipes import Recipe
from catalog.runs import RunSummary, warnings_text
from catalog.schema import DERIVATION_SCHEMA
from engine.flags import NAMES, warning_names
from tests.catalogs import RECIPE, copy_catalog, sample_catalog
from tests.subprocs import child_env
from viz.report import warnings_of

LABELS = [
    "walk_normal_001", "walk_elderly_001", "run_normal_001", "wave-right-hand_normal_001",
    "raise-up-left-hand_normal_001", "wave-right-hand_exhausted_001",
]  # fmt: skip
NARROW = 3  # style-elderly: the normal clips that are not walks
WIDE = 4  # elderly-all: the exhausted one too (not the walks: its B' of a walk would be an example)
WIDE_TARGETS = {"any_tags": ["style:normal", "style:exhausted"], "exclude": ["content:walk"]}


def _recipes() -> tuple[Recipe, Recipe, dict]:
    data = tomllib.loads(RECIPE.read_text())
    wide = {**data, "name": "elderly-all", "targets": WIDE_TARGETS}
    return parse_recipe(data, str(RECIPE)), parse_recipe(wide, "elderly-all"), wide


def _enrich(cat: Catalog, recipe: Recipe) -> RunSummary:
    """A whole run through catalog.enrich: plan, compute, commit, summary."""
    plan = prepare(cat, recipe)
    summary = RunSummary.planned(plan, "run-" + recipe.name)
    if plan.todo:
        outcomes = compute_batch(cat.root, recipe, plan.pair_ids(), plan.todo)
        ids = commit_outcomes(cat, plan, outcomes, {"flow_run_id": "run-" + recipe.name})
        for o in outcomes:
            summary.add(o, ids.get(o.job.target), plan.name_of(o.job.target))
    return summary


@pytest.fixture(scope="module")
def two_recipes(tmp_path_factory) -> tuple[Catalog, RunSummary, RunSummary]:
    cat = sample_catalog(tmp_path_factory.mktemp("deriv"), LABELS)
    narrow, wide, _ = _recipes()
    first = _enrich(cat, narrow)
    second = _enrich(Catalog(cat.root), wide)
    return Catalog(cat.root), first, second


def test_the_second_recipe_records_its_derivations_on_the_clips_it_shares(two_recipes):
    cat, first, second = two_recipes
    assert (first.computed, first.failed) == (NARROW, 0)
    assert (second.computed, second.failed) == (WIDE, 0)
    derived = cat.table().filter(pc.equal(cat.table().column("kind"), "derived"))
    assert derived.num_rows == WIDE  # one row per clip: the shared B' are not added twice
    records = cat.derivations()
    assert records.num_rows == NARROW and set(records.column("recipe").to_pylist()) == {"elderly-all"}
    # The records name the clips the first recipe made, with their digests, and the second
    # recipe's own derivation keys, parents and run.
    shared = {r.b_prime for r in first.rows}
    assert set(records.column("clip_id").to_pylist()) == shared
    by_id = {r["clip_id"]: r for r in derived.to_pylist()}
    for rec in records.to_pylist():
        row = by_id[rec["clip_id"]]
        assert rec["digest"] == row["digest"] and rec["derivation_key"] != row["derivation_key"]
        assert row["recipe"] == "style-elderly" and rec["flow_run_id"] == "run-elderly-all"
        assert "recipe:elderly-all" in rec["tags"] and rec["parents"][-1]["role"] == "b"
        assert rec["parents"] == row["parents"]  # same examples, same B: the same lineage
    # The run counts every target as computed and stored, each row naming its clip.
    assert sorted(second.clips) == sorted(by_id) and all(r.b_prime in by_id for r in second.rows)


def test_queries_find_each_clip_under_every_recipe_that_made_it(two_recipes):
    cat, first, second = two_recipes
    assert len(query(cat, recipe="style-elderly")) == first.computed == NARROW
    assert len(query(cat, recipe="elderly-all")) == second.computed == WIDE
    assert len(query(cat, tags_all=["recipe:elderly-all"])) == WIDE
    assert len(query(cat, tags_all=["recipe:style-elderly", "recipe:elderly-all"])) == NARROW
    df = sql(cat, "SELECT count(*) AS n FROM clips WHERE list_contains(recipes, 'elderly-all')")
    assert int(df["n"][0]) == WIDE
    df = sql(cat, "SELECT recipe, count(*) AS n FROM derivations GROUP BY recipe")
    assert df.to_dict("records") == [{"recipe": "elderly-all", "n": NARROW}]
    clip = first.rows[0].b_prime
    tree = lineage(cat, clip)
    assert tree["recipe"] == "style-elderly"
    assert [d["recipe"] for d in tree["also_derived"]] == ["elderly-all"]
    assert tree["also_derived"][0]["parents"][-1]["clip_id"] == first.rows[0].target
    row = cat.clip_row(clip)
    assert row["recipes"] == ["style-elderly", "elderly-all"] and len(row["derivations"]) == 1


def test_reruns_of_either_recipe_compute_nothing(two_recipes):
    cat, _, _ = two_recipes
    narrow, wide, _ = _recipes()
    for recipe, n in ((narrow, NARROW), (wide, WIDE)):
        plan = prepare(cat, recipe)
        assert plan.todo == [] and len(plan.done) == n
    before = (len(cat.records.parts()), cat.derivations().num_rows)
    # Committing the same results again adds no row, no record, no part.
    plan = prepare(cat, wide)
    assert _enrich(cat, wide).computed == 0 and (len(cat.records.parts()), cat.derivations().num_rows) == before
    assert set(plan.done.values()) == set(query(cat, recipe="elderly-all")["clip_id"])


def test_fsck_is_clean_and_names_forged_or_dangling_records(two_recipes, tmp_path):
    cat, _, _ = two_recipes
    r = fsck(Catalog(cat.root))
    assert r.clean and r.problems == [], r.problems
    forged = Catalog(copy_catalog(cat.root, tmp_path / "forged"))
    (good,) = forged.derivation_files.paths()
    batch = good.name[len("derivations-") : -len(".parquet")]
    recs = pq.read_table(good).to_pylist()
    rec = recs[0]
    # 1. A record file the catalog never wrote, for a committed batch: not in its record.
    other = next(p for p in forged.records.parts() if batch not in p.name)
    other_batch = other.name[len("part-") : -len(".parquet")]
    unrecorded = forged.derivation_files.dir / file_name(other_batch)
    pq.write_table(pa.Table.from_pylist([{**rec, "batch": other_batch}], schema=DERIVATION_SCHEMA), unrecorded)
    # 2. A dangling record, its file's digest forged on the shard too: names no clip.
    dangling = {**rec, "clip_id": "c0000000000000000", "derivation_key": "f" * 64}
    pq.write_table(pa.Table.from_pylist([*recs, dangling], schema=DERIVATION_SCHEMA), good)
    with h5py.File(forged.shards / f"shard-{batch}.h5", "a") as f:
        f.attrs[DIGEST_ATTR] = hashlib.sha256(good.read_bytes()).hexdigest()
    r = fsck(Catalog(forged.root))
    assert any(p.startswith(f"derivations/{unrecorded.name}: not in the commit record") for p in r.problems), r.problems
    assert any("c0000000000000000, which is not in the index" in p and "ffffffffffff" in p for p in r.problems)
    assert len(r.problems) == 2, r.problems
    # Readers leave both out: the dangling key is not "done", the counts are as before.
    fresh = Catalog(forged.root)
    assert fresh.derivations().num_rows == NARROW
    assert len(query(fresh, recipe="elderly-all")) == WIDE


def _mana(*args, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "mana.cli", *map(str, args)], cwd=cwd, env=child_env(),
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip


def test_the_cli_sees_both_derivations(two_recipes, tmp_path):
    cat, first, _ = two_recipes
    root = copy_catalog(cat.root, tmp_path / "cli")
    _, _, wide = _recipes()
    recipe_file = tmp_path / "elderly-all.toml"
    shutil.copy(RECIPE, recipe_file)
    text = RECIPE.read_text().replace('name = "style-elderly"', 'name = "elderly-all"')
    recipe_file.write_text(text.replace('tags = ["style:normal"]', 'any_tags = ["style:normal", "style:exhausted"]'))
    assert tomllib.loads(recipe_file.read_text())["targets"] == wide["targets"]
    for recipe, n in ((RECIPE, NARROW), (recipe_file, WIDE)):
        r = _mana("enrich", "--recipe", recipe, "--catalog", root, "--format", "json", cwd=tmp_path)
        assert r.returncode == 0, r.stderr
        out = json.loads(r.stdout)
        assert (out["computed"], out["already_derived"]) == (0, n)
        r = _mana("query", "--catalog", root, "--recipe", out["recipe"], "--format", "ids", cwd=tmp_path)
        assert r.returncode == 0 and len(r.stdout.split()) == n, r.stderr
    clip = first.rows[0].b_prime
    r = _mana("show", "--catalog", root, clip, "--format", "json", cwd=tmp_path)
    shown = json.loads(r.stdout)
    assert shown["recipes"] == ["style-elderly", "elderly-all"] and shown["derivations"][0]["recipe"] == "elderly-all"
    r = _mana("lineage", "--catalog", root, clip, cwd=tmp_path)
    assert r.returncode == 0 and "also derived by recipe elderly-all" in r.stdout, r.stdout + r.stderr
    r = _mana("fsck", "--catalog", root, cwd=tmp_path)
    assert r.returncode == 0 and "0 problem(s)" in r.stdout, r.stdout


def test_warnings_are_an_index_column_and_the_runs_count_them(two_recipes, capsys):
    from mana.run_output import print_recipe_line

    cat, first, second = two_recipes
    derived = cat.table().filter(pc.equal(cat.table().column("kind"), "derived")).to_pylist()
    for row in derived:  # decided at commit by the one definition the report uses too
        assert row["warnings"] == warning_names(row)
        assert len(row["warnings"]) == len(warnings_of(row))
    by_clip = {row["clip_id"]: row["warnings"] for row in derived}
    for run in (first, second):
        rows = [r for r in run.rows if r.status == "computed"]
        assert all(r.warnings == by_clip[r.b_prime] for r in rows)
        assert run.with_warnings == sum(bool(r.warnings) for r in rows)
        assert run.warnings == {n: c for n in NAMES if (c := sum(n in r.warnings for r in rows))}
    warned = sum(bool(w) for w in by_clip.values())
    assert len(query(cat, kind="derived", where="len(warnings) > 0")) == warned
    assert len(query(cat, kind="derived", where="warnings = []")) == len(derived) - warned
    # A run whose B' pass a threshold counts it by name: the same outcomes, one made suspect.
    summary = RunSummary.planned(prepare(cat, _recipes()[1]), "counted")
    base = second.rows[0]
    o = Outcome(Job(base.target, "", (), "k"), "computed", diagnostics={"fit_residual": 1.5, "length_ratio": 1.0})
    summary.add(o, base.b_prime)
    summary.add(
        Outcome(
            Job("t2", "", (), "k2"), "computed", diagnostics={"cleanup_max_joint_change": 95.0, "fit_residual": 2.0}
        ),
        "c2",
    )
    summary.add(Outcome(Job("t3", "", (), "k3"), "failed", diagnostics={"fit_residual": 9.0}, error="x"), None)
    assert (summary.with_warnings, summary.warnings) == (2, {"fit_residual": 2, "cleanup_max_joint_change": 1})
    text = "2 with warnings: fit_residual 2, cleanup_max_joint_change 1"
    assert warnings_text([summary]) == text
    assert warnings_text([summary, summary]) == text.replace("2", "4").replace("1", "2")
    print_recipe_line(summary)
    line = capsys.readouterr().out.splitlines()[0]
    assert line == f"recipe elderly-all: 2 computed, 0 from cache, {WIDE} already derived, 1 failed, {text}"
    assert warnings_text([second]).startswith(f"{second.with_warnings} with warnings")
    counts = summary.warnings
    assert RunSummary.from_dict(json.loads(summary.to_json())).warnings == counts
