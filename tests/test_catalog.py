"""The catalog on real files: ingest, identity, queries, provenance, lineage, export, fsck."""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from cli_json import json_rows

from catalog import Catalog, CatalogError, UnknownClip
from catalog.derived import DerivedClip, Parent, add_derived, derived_tags
from catalog.export import export
from catalog.fsck import fsck
from catalog.ingest import ingest, label_regex, label_tags
from catalog.query import lineage, query, sql
from engine import kinematics as K
from engine.analogy import AnalogyConfig, analogize
from engine.bvh import read_bvh, write_bvh
from engine.motion import Motion

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "data_samples"
SHARED = ROOT.parent / "shared" / "data_samples_src"


def _mana(*args) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "mana.cli", *map(str, args)], capture_output=True, text=True, timeout=300
    )


@pytest.fixture(scope="module")
def sample_catalog(tmp_path_factory):
    cat = Catalog.create(tmp_path_factory.mktemp("cat") / "cat")
    report = ingest(cat, [SAMPLES], workers=1)
    assert report.ok and len(report.added) == 23
    return cat


def _id_of(cat: Catalog, label: str) -> str:
    df = cat.frame()
    hit = df[df["source"].str.endswith(f"dataset-2_{label}.bvh")]
    assert len(hit) == 1
    return hit["clip_id"].iloc[0]


def _tree_digest(folder: Path) -> dict[str, str]:
    return {str(p): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.mark.skipif(not SHARED.is_dir(), reason="../shared/data_samples_src not present")
def test_ingest_the_whole_developer_set(tmp_path):
    cat = Catalog.create(tmp_path / "cat")
    before = _tree_digest(SHARED)
    report = ingest(cat, [SHARED])
    assert report.failed == [] and len(report.added) == 171
    df = cat.frame()
    assert len(df) == 171 and df["clip_id"].is_unique
    assert sorted(df.groupby("skeleton_id").size().tolist()) == [3, 168]
    assert len(query(cat, tags_all=["content:walk"])) == 28
    assert len(query(cat, tags_all=["content:run", "style:elderly"])) == 6
    assert len(query(cat, tags_all=["take:003"])) == 3 * 7  # walk, run and raise-up-right-hand have a take 3
    cmu = df[df["skeleton_id"] == df.groupby("skeleton_id").size().idxmin()]
    assert set(cmu["joints"]) == {31} and set(cmu["fps"].round(3)) == {120.0}
    walk = df[df["source"].str.endswith("dataset-2_walk_elderly_001.bvh")].iloc[0]
    assert walk["frames"] == 414 and abs(walk["duration"] - 414 / 30) < 1e-3
    assert set(walk["tags"]) == {"content:walk", "style:elderly", "take:001", "kind:captured"}
    # idempotent
    again = ingest(cat, [SHARED])
    assert again.added == [] and again.already_present == 171 and len(cat.frame()) == 171
    assert _tree_digest(SHARED) == before  # originals untouched
    assert fsck(cat).clean


def test_changed_file_is_a_new_clip_that_replaces_the_old(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    f = src / "dataset-2_run_normal_001.bvh"
    shutil.copy(SAMPLES / "bandai" / f.name, f)
    cat = Catalog.create(tmp_path / "cat")
    first = ingest(cat, [src], workers=1).added
    m = read_bvh(f)
    values = m.channels.copy()
    values[10, 7] += 0.5
    write_bvh(Motion(m.skeleton, values, m.frame_time), f)
    second = ingest(cat, [src], workers=1).added
    assert len(first) == len(second) == 1 and first != second
    df = cat.frame().set_index("clip_id")
    assert df.loc[second[0], "replaces"] == first[0]
    assert cat.row(first[0])["replaces"] is None
    assert np.allclose(cat.read_motion(first[0]).channels, read_bvh(SAMPLES / "bandai" / f.name).channels)


def test_bad_files_are_reported_and_the_rest_go_in(tmp_path):
    src = tmp_path / "src"
    (src / "sub").mkdir(parents=True)
    good = SAMPLES / "bandai" / "dataset-2_run_normal_001.bvh"
    shutil.copy(good, src / "sub" / good.name)
    text = good.read_text()
    (src / "truncated.bvh").write_text(text[: len(text) // 2])
    (src / "notes.bvh").write_text("these are my notes, not motion\n")
    rows = text.splitlines()
    rows[-5] = " ".join(["nan"] + rows[-5].split()[1:])
    (src / "nan.bvh").write_text("\n".join(rows) + "\n")
    (src / "gone.bvh").symlink_to(tmp_path / "does-not-exist.bvh")
    cat = Catalog.create(tmp_path / "cat")
    report = ingest(cat, [src], workers=2)
    assert len(report.added) == 1
    reasons = dict((Path(p).name, r) for p, r in report.failed)
    assert set(reasons) == {"truncated.bvh", "notes.bvh", "nan.bvh", "gone.bvh"}
    assert "line" in reasons["nan.bvh"] and "unreadable" in reasons["gone.bvh"]
    p = _mana("ingest", src, "--catalog", tmp_path / "cat2", "--format", "json")
    assert p.returncode == 1
    out = json.loads(p.stdout)
    assert out["added"] == 1 and out["failed"] == 4


def test_label_patterns():
    assert label_tags("dataset-2_walk-turn-left_elderly_002", label_regex(None)) == [
        "content:walk-turn-left",
        "style:elderly",
        "take:002",
    ]
    assert label_tags("131_03", label_regex("{subject}_{trial}")) == ["subject:131", "trial:03"]
    assert label_tags("131_03", label_regex(r"(?P<subject>\d+)_(?P<trial>\d+)")) == ["subject:131", "trial:03"]
    assert label_tags("something-else", label_regex(None)) == []
    with pytest.raises(CatalogError, match="no {name} fields"):
        label_regex("plain")


def test_queries_all_any_kind_recipe_and_sql(sample_catalog):
    cat = sample_catalog
    runs = query(cat, tags_all=["content:run"])
    assert len(runs) == 6
    elderly_or_masc = query(cat, tags_all=["content:run"], tags_any=["style:elderly", "style:masculine"])
    assert sorted(t for tags in elderly_or_masc["tags"] for t in tags if t.startswith("style:")) == [
        "style:elderly",
        "style:masculine",
    ]
    assert len(query(cat, kind="captured")) == 23 and len(query(cat, kind="derived")) == 0
    assert len(query(cat, tags_all=["content:run", "style:nobody"])) == 0
    got = sql(cat, "SELECT count(*) AS n, sum(frames) AS f FROM clips WHERE list_contains(tags, 'content:walk')")
    walks = query(cat, tags_all=["content:walk"])
    assert got["n"][0] == len(walks) == 8 and got["f"][0] == walks["frames"].sum()
    with pytest.raises(CatalogError, match="SQL error"):
        sql(cat, "SELECT nope FROM clips")


def test_own_contact_sliding_not_measured_is_null_in_the_catalog(tmp_path):
    """A raw walk->run B' without §3.6 has no contact of its own: its own-contact sliding is
    stored as null (not measured), never 0, and found by IS NULL."""
    from catalog.schema import QUALITY

    src = tmp_path / "src"
    src.mkdir()
    labels = ("walk_normal_001", "walk_elderly_001", "run_normal_001")
    for lbl in labels:
        shutil.copy(SAMPLES / "bandai" / f"dataset-2_{lbl}.bvh", src)
    cat = Catalog.create(tmp_path / "cat")
    assert ingest(cat, [src], workers=1).ok
    ids = {lbl: _id_of(cat, lbl) for lbl in labels}
    a, ap, b = (cat.read_motion(ids[x]) for x in labels)
    # The walk's path carried onto the run in full, half-way to the offset, on B's timeline
    # (the defaults trust a walk little on a run and keep the run's own path).
    outruns = AnalogyConfig(cleanup=False, retime=False, root="transfer", relevance="equal", shrink=0.5)
    r = analogize(a, ap, b, outruns)
    d = r.diagnostics.to_dict()
    assert d["foot_slide_own_after"] is None and d["contacts_own"] == 0
    roles = zip(("a", "a_prime", "b"), labels, strict=True)
    parents = [Parent(role, ids[x], cat.row(ids[x])["digest"]) for role, x in roles]
    item = DerivedClip(motion=r.motion, parents=parents, recipe="raw", params={}, b_tags=[], set_tags=[],
                       metrics={k: d.get(k) for k in QUALITY}, run={})
    (row,) = add_derived(cat, [item])
    got = cat.row(row["clip_id"])
    assert got["foot_slide_own_after"] is None and got["foot_slide_own_before"] is None
    assert got["foot_slide_after"] == pytest.approx(d["foot_slide_after"]) and got["foot_slide_after"] > 0
    assert list(query(cat, kind="derived", where="foot_slide_own_after IS NULL")["clip_id"]) == [row["clip_id"]]
    assert len(query(cat, kind="derived", where="foot_slide_own_after = 0")) == 0


def test_derived_clips_provenance_and_two_layer_lineage(tmp_path):
    cat = Catalog.create(tmp_path / "cat")
    ingest(cat, [SAMPLES / "bandai"], workers=1)
    ids = {lbl: _id_of(cat, lbl) for lbl in ("walk_normal_001", "walk_elderly_001", "run_normal_001")}
    a, ap, b = (cat.read_motion(ids[x]) for x in ("walk_normal_001", "walk_elderly_001", "run_normal_001"))
    digest = {k: cat.row(v)["digest"] for k, v in ids.items()}

    def make(target_id: str, target, recipe: str):
        # Retimed in full (every pair trusted, the paper's pipeline): length_ratio is queried.
        r = analogize(a, ap, target, AnalogyConfig(retime=True, relevance="equal"))
        parents = [
            Parent("a", ids["walk_normal_001"], digest["walk_normal_001"]),
            Parent("a_prime", ids["walk_elderly_001"], digest["walk_elderly_001"]),
            Parent("b", target_id, cat.row(target_id)["digest"]),
        ]
        item = DerivedClip(
            motion=r.motion,
            parents=parents,
            recipe=recipe,
            params={"w_a": 8.0},
            b_tags=list(cat.row(target_id)["tags"]),
            set_tags=["style:elderly"],
            metrics={"fit_residual": r.diagnostics.fit_residual, "length_ratio": r.diagnostics.length_ratio},
            run={"flow_run_id": "run-123", "flow_run_name": "brave-otter", "deployment_name": None}
            | {"mana_version": "0.1.0", "git_commit": None},
        )
        rows = add_derived(cat, [item])
        assert len(rows) == 1
        return rows[0]["clip_id"], r

    one, r1 = make(ids["run_normal_001"], b, "elderly")
    two, _ = make(one, cat.read_motion(one), "elderly-twice")
    row = cat.row(one)
    assert row["kind"] == "derived" and row["recipe"] == "elderly"
    assert set(row["tags"]) == {"content:run", "style:elderly", "take:001", "kind:derived", "recipe:elderly"}
    assert row["fit_residual"] == pytest.approx(r1.diagnostics.fit_residual)
    assert row["length_ratio"] == pytest.approx(r1.motion.n_frames / b.n_frames)
    assert row["flow_run_name"] == "brave-otter" and row["mana_version"] == "0.1.0" and row["engine_version"]
    assert [p["role"] for p in row["parents"]] == ["a", "a_prime", "b"]
    prov = cat.provenance(one)
    assert prov["parents"] == row["parents"] and prov["params"] == {"w_a": 8.0} and prov["recipe"] == "elderly"
    assert np.allclose(cat.read_motion(one).channels, r1.motion.channels)

    tree = lineage(cat, two)
    b_node = [p for p in tree["parents"] if p["role"] == "b"][0]
    assert b_node["clip_id"] == one and b_node["recipe"] == "elderly"
    assert [p["clip_id"] for p in b_node["parents"] if p["role"] == "b"] == [ids["run_normal_001"]]
    assert len(query(cat, kind="derived", recipe="elderly")) == 1
    assert list(query(cat, kind="derived", where="length_ratio > 1.3 AND frames < 120")["clip_id"]) == [one]
    assert len(query(cat, kind="derived", where="length_ratio > 100")) == 0
    assert len(query(cat, tags_all=["style:elderly", "content:run"], kind="derived")) == 2
    assert derived_tags(["style:normal", "take:1", "kind:captured"], ["style:elderly"], "r") == [
        "kind:derived",
        "recipe:r",
        "style:elderly",
        "take:1",
    ]
    p = _mana("lineage", "--catalog", cat.root, two[:8], "--format", "json")
    assert p.returncode == 0 and json.loads(p.stdout)["clip_id"] == two
    p = _mana("query", "--catalog", cat.root, "--kind", "derived", "--format", "json")
    records = json_rows(p.stdout)
    assert {r["clip_id"] for r in records} == {one, two}
    assert all({"clip_id", "kind", "tags", "frames", "fps", "source", "recipe", "parents"} <= set(r) for r in records)
    assert all(isinstance(r["tags"], list) for r in records)


def test_export_round_trip_matches_the_source_files(sample_catalog, tmp_path):
    cat = sample_catalog
    df = cat.frame()
    written = export(cat, list(df["clip_id"]), tmp_path / "out")
    assert len(written) == 23
    for path, (_, row) in zip(written, df.iterrows(), strict=True):
        assert path.name == f"{Path(row['source']).stem}__{row['clip_id']}.bvh"
        src = read_bvh(row["source"])
        back = read_bvh(path)
        assert np.abs(K.positions(back) - K.positions(src)).max() < 1e-4 * K.body_height(src)


def test_cli_show_export_fsck_and_errors(sample_catalog, tmp_path):
    cat = sample_catalog
    cid = _id_of(cat, "run_normal_001")
    p = _mana("show", "--catalog", cat.root, cid[:10], "--format", "json")
    assert p.returncode == 0 and json.loads(p.stdout)["frames"] == 68
    p = _mana("export", "--catalog", cat.root, cid, "-o", tmp_path / "x")
    assert p.returncode == 0 and (tmp_path / "x" / f"dataset-2_run_normal_001__{cid}.bvh").is_file()
    p = _mana("query", "--catalog", cat.root, "--tag", "content:run", "--format", "csv")
    assert p.returncode == 0 and len(p.stdout.strip().splitlines()) == 7
    p = _mana("fsck", "--catalog", cat.root)
    assert p.returncode == 0 and "0 problem(s), 0 orphan file(s)" in p.stdout
    for args, msg in [
        (("show", "--catalog", cat.root, "cdeadbeef"), "cdeadbeef: no such clip"),
        (("query", "--catalog", tmp_path / "nothing"), "not a mana catalog"),
        (("sql", "--catalog", cat.root, "SELEC 1"), "SQL error"),
    ]:
        p = _mana(*args)
        assert p.returncode == 1 and msg in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
    with pytest.raises(UnknownClip):
        cat.resolve("c")  # ambiguous prefix


def test_fsck_finds_mismatches_and_repairs_only_orphans(tmp_path):
    cat = Catalog.create(tmp_path / "cat")
    ingest(cat, [SAMPLES / "cmu"], workers=1)
    (cat.shards / "shard-orphan.h5").write_bytes(b"left by a killed writer")
    (cat.index_dir / ".tmp-123-part-x.parquet").write_bytes(b"half")
    report = fsck(cat)
    assert sorted(report.orphans) == ["index/.tmp-123-part-x.parquet", "shards/shard-orphan.h5"]
    assert report.problems == []
    repaired = fsck(cat, repair=True)
    assert sorted(repaired.removed) == sorted(report.orphans) and fsck(cat).clean
    # corrupt the committed data: fsck must name the clip
    import h5py

    row = cat.frame().iloc[0]
    with h5py.File(cat.shards / row["shard"], "r+") as f:
        f["clips"][row["clip_id"]]["channels"][0, 0] += 1.0
    bad = fsck(cat, repair=True)
    assert bad.problems == [f"{row['clip_id']}: digest mismatch (data in {row['shard']} changed)"]
    assert (cat.shards / row["shard"]).exists()  # repair never removes what a row uses


def test_index_snapshot_matches_the_parts_and_follows_commits(tmp_path):
    cat = Catalog.create(tmp_path / "cat")
    ingest(cat, [SAMPLES / "bandai"], workers=1, batch=8)
    fresh = Catalog(cat.root)
    fresh.snapshot_rows = 1
    from_parts = fresh.table()
    snapshots = list(cat.cache_dir.glob("index-*.arrow"))
    assert len(snapshots) == 1
    reread = Catalog(cat.root)  # a new reader: loads the snapshot
    assert reread.table().equals(from_parts)
    ingest(cat, [SAMPLES / "cmu"], workers=1)  # a commit: the snapshot's name no longer matches
    later = Catalog(cat.root)
    later.snapshot_rows = 1
    assert later.table().num_rows == 23
    assert [p.name for p in cat.cache_dir.glob("index-*.arrow")] != [p.name for p in snapshots]
    assert len(list(cat.cache_dir.glob("index-*.arrow"))) == 1


def test_a_long_lived_reader_reads_only_new_parts_and_sees_what_others_commit(tmp_path):
    cat = Catalog.create(tmp_path / "cat")
    ingest(cat, [SAMPLES / "bandai"], workers=1, batch=8)  # three parts
    reader = Catalog(cat.root)
    first = reader.table()
    assert first.num_rows == 22 and len(reader._part_tables) == 3
    kept = dict(reader._part_tables)
    ingest(Catalog(cat.root), [SAMPLES / "cmu"], workers=1)  # another writer's commit
    after = reader.table()
    assert after.num_rows == 23 and after.equals(Catalog(cat.root).table())
    # the three parts it had were not decoded again: the same table objects
    assert all(reader._part_tables[name] is t for name, t in kept.items()) and len(reader._part_tables) == 4
    # a commit through the reader knows the clips already there, including the other writer's
    assert ingest(reader, [SAMPLES], workers=1).added == [] and reader.table().num_rows == 23
