"""No cache can change a result, nothing outside the catalog is written through it: each forgery
made on a real catalog (real BVH, HDF5, Parquet, a real enrich), then seen through the real
code and the real CLI."""

from __future__ import annotations

import json
import logging
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
from catalogs import sample_catalog

from catalog import Catalog
from catalog.cache import ResultCache, Target, _binding, _digest
from catalog.enrich import commit_outcomes, compute_batch, prepare
from catalog.fsck import fsck
from catalog.identity import StagedClip, motion_digest
from catalog.recipe_parse import parse_recipe
from engine.motion import Motion

ROOT = Path(__file__).resolve().parents[1]
LABELS = ("walk_normal_001", "walk_elderly_001", "run_normal_001", "wave-right-hand_normal_001")
RECIPE = parse_recipe(
    {
        "name": "elderly",
        "examples": {"a": ["content:walk", "style:normal"], "a_prime": ["content:walk", "style:elderly"]},
        "targets": {"tags": ["style:normal"], "exclude": ["content:walk"]},
        "output": {"set_tags": ["style:elderly"]},
    },
    "test",
)


def _mana(*args, cwd: Path = ROOT, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "mana.cli", *map(str, args)], capture_output=True, text=True, timeout=timeout, cwd=cwd
    )


@pytest.fixture()
def cat(tmp_path) -> Catalog:
    return sample_catalog(tmp_path, LABELS)


def _computed(cat: Catalog):
    plan = prepare(cat, RECIPE)
    assert len(plan.todo) == 2
    outcomes = compute_batch(cat.root, RECIPE, plan.pair_ids(), plan.todo)
    assert [o.status for o in outcomes] == ["computed"] * 2
    return plan, outcomes


def _entry(cache: ResultCache, key: str) -> dict:
    with np.load(cache._path(key)) as z:
        return {k: z[k] for k in z.files}


def _forge(cache: ResultCache, key: str, channels: np.ndarray, frame_time: float, target: str) -> None:
    """An entry for ``key`` made as mana makes one, digest and binding included: only the
    checks of B' against its target can refuse it."""
    diag, binding = json.dumps({}), _binding(key, target)
    np.savez(
        cache._path(key),
        channels=channels,
        frame_time=np.float64(frame_time),
        diagnostics=np.str_(diag),
        binding=np.str_(binding),
        sha256=np.str_(_digest(channels, frame_time, diag, binding)),
    )


def test_cache_entries_swapped_between_keys_are_misses_and_fsck_names_them(cat, caplog):
    plan, outcomes = _computed(cat)
    cache = cat.results()
    k0, k1 = (o.job.key for o in outcomes)
    p0, p1 = cache._path(k0), cache._path(k1)
    b0, b1 = p0.read_bytes(), p1.read_bytes()
    p0.write_bytes(b1)
    p1.write_bytes(b0)
    with caplog.at_level(logging.WARNING, logger="mana.cache"):
        assert cache.get(k0) is None and cache.get(k1) is None
    assert any("made for another derivation key" in r.message for r in caplog.records)
    report = fsck(Catalog(cat.root))
    assert sorted(p for p in report.problems if "cache/results" in p) == sorted(
        f"{f.relative_to(cat.root)}: a result that is not this key's, or damaged (never used); "
        "delete it (the target is recomputed)"
        for f in (p0, p1)
    )
    # The commit refuses both (never the wave's B' under the run's key), the rerun recomputes them.
    assert commit_outcomes(cat, plan, outcomes) == {}
    assert all(o.status == "failed" and "left the cache" in o.error for o in outcomes)
    again = prepare(Catalog(cat.root), RECIPE)
    redo = compute_batch(cat.root, RECIPE, again.pair_ids(), again.todo)
    ids = commit_outcomes(Catalog(cat.root), again, redo)
    fresh = Catalog(cat.root)
    for o in redo:
        b = fresh.read_motion(o.job.target)
        assert fresh.read_motion(ids[o.job.target]).n_frames != 0 and b.name in fresh.row(ids[o.job.target])["name"]
    assert fsck(fresh).clean


@pytest.mark.parametrize(
    "forgery, why",
    [
        ("five frames", "5 frames for a"),
        ("all zeros", "does not move at all"),
        ("frame time", "is not the target's"),
    ],
)
def test_a_forged_entry_with_a_recomputed_digest_is_never_committed(cat, forgery, why, caplog):
    plan, outcomes = _computed(cat)
    cache = cat.results()
    job = outcomes[0].job
    good = cache.get(job.key)
    ch, ft = good.channels, good.frame_time
    if forgery == "five frames":
        ch = ch[:5]
    elif forgery == "all zeros":
        ch = np.zeros_like(ch)
    else:
        ft = 0.5
    _forge(cache, job.key, ch, ft, job.digest)
    with caplog.at_level(logging.WARNING, logger="mana.cache"):
        ids = commit_outcomes(cat, plan, outcomes)
    assert list(ids) == [outcomes[1].job.target] and outcomes[0].status == "failed"
    assert any(why in r.message and str(cache._path(job.key)) in r.message for r in caplog.records)
    # a worker finds it a miss too, and computes the true B' again
    width = cat.skeleton(job.skeleton_id).n_channels
    assert cache.get(job.key, Target(job.digest, width, job.frames, job.frame_time)) is None
    assert compute_batch(cat.root, RECIPE, plan.pair_ids(), [job])[0].status == "computed"
    np.testing.assert_array_equal(cache.get(job.key).channels, good.channels)


def test_a_forged_failure_record_and_a_folder_in_an_entrys_place_change_nothing(cat, caplog):
    plan = prepare(cat, RECIPE)
    run, wave = plan.todo
    cache = cat.results()
    # a failure record copied from another key, and one that is plain text (not mana's)
    cache.put_failure(wave.key, "alignment impossible", wave.digest)
    forged = cache._failure_path(run.key)
    forged.parent.mkdir(parents=True, exist_ok=True)
    forged.write_bytes(cache._failure_path(wave.key).read_bytes())
    with caplog.at_level(logging.WARNING, logger="mana.cache"):
        again = prepare(Catalog(cat.root), RECIPE)
    assert list(again.known_failures) == [wave.target] and [j.target for j in again.todo] == [run.target]
    assert any("failure record ignored, it was made for another derivation key" in r.message for r in caplog.records)
    forged.write_text("failed before, believe me")
    assert cache.failure(run.key) is None
    # a folder where the run's result and failure go: the run goes on and commits its B'
    forged.unlink()
    cache._path(run.key).mkdir(parents=True)
    forged.mkdir()
    outcomes = compute_batch(cat.root, RECIPE, again.pair_ids(), again.todo)
    assert [o.status for o in outcomes] == ["computed"]
    ids = commit_outcomes(Catalog(cat.root), again, outcomes)
    assert list(ids) == [run.target] and cache._path(run.key).is_dir()
    assert Catalog(cat.root).read_motion(ids[run.target]).n_frames > 0


def test_a_forged_index_snapshot_is_not_served_and_fsck_names_it(cat, caplog):
    writer = Catalog(cat.root)
    writer.snapshot_rows = 1
    truth = writer.table()
    (snap,) = cat.cache_dir.glob("index-*.arrow")
    # names changed, then written back whole with the digest of its new bytes in its name
    table = pa.ipc.open_file(pa.BufferReader(snap.read_bytes())).read_all()
    names = pa.array([f"forged-{i}" for i in range(table.num_rows)])
    forged = table.set_column(table.schema.get_field_index("name"), "name", names)
    with pa.OSFile(str(snap), "wb") as sink, pa.ipc.new_file(sink, forged.schema) as w:
        w.write_table(forged)
    from catalog.atomic import file_sha256

    renamed = snap.with_name(snap.name[: -len(".arrow") - 32] + file_sha256(snap)[:32] + ".arrow")
    snap.rename(renamed)
    reader = Catalog(cat.root)
    reader.snapshot_rows = 10**9  # read it, never rewrite it
    with caplog.at_level(logging.WARNING, logger="mana.catalog"):
        got = reader.table()
    assert got.column("name").to_pylist() == truth.column("name").to_pylist()
    assert any("index snapshot ignored" in r.message for r in caplog.records)
    for cmd in (("query", "--format", "json"), ("sql", "SELECT name FROM clips", "--format", "json")):
        out = _mana(*cmd, "--catalog", cat.root)
        assert out.returncode == 0 and "forged-" not in out.stdout, out.stderr
    assert [p for p in fsck(Catalog(cat.root)).problems if "index snapshot" in p] == [
        f"cache/{renamed.name}: an index snapshot that does not hold the index parts' rows (forged?); "
        "never served while the newest part disagrees; delete it"
    ]


def test_a_snapshot_from_other_commit_records_is_a_miss(cat):
    writer = Catalog(cat.root)
    writer.snapshot_rows = 1
    truth = writer.table()
    (snap,) = cat.cache_dir.glob("index-*.arrow")
    assert writer.snapshots.read(tuple(p.name for p in writer.records.parts()), [["part-x.parquet", "0" * 64]]) is None
    assert writer.snapshots.read(
        tuple(p.name for p in writer.records.parts()), writer._records_of(writer.records.parts())
    ).equals(truth)
    assert snap.exists()


def test_a_symlink_at_the_lock_is_refused_and_its_target_untouched(cat, tmp_path):
    victim = tmp_path / "precious.txt"
    victim.write_text("keep me\n")
    (cat.root / "lock").unlink(missing_ok=True)
    (cat.root / "lock").symlink_to(victim)
    src = tmp_path / "more"
    src.mkdir()
    (src / "dataset-2_run_active_001.bvh").write_bytes(
        (ROOT / "data_samples/bandai/dataset-2_run_active_001.bvh").read_bytes()
    )
    p = _mana("ingest", src, "--catalog", cat.root)
    assert p.returncode != 0 and victim.read_text() == "keep me\n"
    assert p.stderr.strip().count("\n") == 0 and "lock: not a regular file" in p.stderr, p.stderr


def test_a_skeleton_file_that_is_not_utf8_is_one_line_in_fsck(cat):
    (sk,) = cat.skeleton_dir.glob("*.json")
    sk.write_bytes(b"\xff\xfe{" + sk.read_bytes())
    p = _mana("fsck", "--catalog", cat.root)
    assert p.returncode == 1 and "Traceback" not in p.stderr
    assert f"problem: skeletons/{sk.name}: damaged skeleton file (not UTF-8 text at byte 0)" in p.stdout


def test_files_mana_does_not_write_in_its_folders_are_named_by_fsck(cat):
    (cat.index_dir / "walk.bvh").write_text("HIERARCHY\n")
    (cat.shards / "notes.txt").write_text("x")
    notes = fsck(Catalog(cat.root)).notes
    assert sorted(p for p in notes if "not a file mana writes" in p) == [
        "index/walk.bvh: not a file mana writes here (left as it is); move it out",
        "shards/notes.txt: not a file mana writes here (left as it is); move it out",
    ]
    assert (cat.index_dir / "walk.bvh").exists()


def test_fsck_recompute_finds_a_forged_derived_clip(cat):
    plan, outcomes = _computed(cat)
    ids = commit_outcomes(cat, plan, outcomes)
    fresh = Catalog(cat.root)
    p = _mana("fsck", "--catalog", cat.root, "--recompute", "--format", "json")
    report = json.loads(p.stdout)
    assert p.returncode == 0 and report["recomputed"] == 2 and report["problems"] == [], p.stdout
    assert any("2 the same" in n and "s per clip" in n for n in report["notes"])
    # a forgery committed with a lineage it was not made from: its data and digest agree
    real = fresh.row(ids[outcomes[0].job.target])
    m = fresh.read_motion(real["clip_id"])
    ch = m.channels.copy()
    ch[:, 5] += 3.0
    fake = Motion(m.skeleton, ch, m.frame_time, m.name)
    digest = motion_digest(fake)
    row = {k: v for k, v in real.items() if k not in ("shard", "batch")} | {
        "digest": digest,
        "clip_id": "c" + digest[:16],
        "derivation_key": None,  # one key per clip: fsck would name a second clip under the real one
    }
    fresh.commit([StagedClip(row=row, motion=fake)])
    assert fsck(Catalog(cat.root)).clean  # every digest matches its data
    p = _mana("fsck", "--catalog", cat.root, "--recompute", "--sample", "3", "--format", "json")
    report = json.loads(p.stdout)
    assert p.returncode == 1 and report["recomputed"] == 3
    assert report["problems"] == [
        f"{row['clip_id']}: recomputed from its lineage, its content differs (forged, or not reproducible)"
    ]
    usage = _mana("fsck", "--catalog", cat.root, "--sample", "3")
    assert usage.returncode == 1 and usage.stderr == "mana fsck: error: --sample goes with --recompute\n"


def test_a_clip_with_a_control_character_in_a_joint_name_is_refused_at_commit(cat):
    from catalog.errors import CatalogError
    from catalog.identity import check_motion

    m = cat.read_motion(cat.table().column("clip_id")[0].as_py())
    names = list(m.skeleton.names)
    names[1] = names[1] + "\x00x"
    bad = Motion(replace(m.skeleton, names=tuple(names)), m.channels, m.frame_time)
    with pytest.raises(CatalogError, match=r"joint name '.*\\x00x' has a control character"):
        check_motion(bad, "cX")


def test_a_recipe_never_takes_its_own_b_prime_as_an_example(tmp_path):
    """Walks onto walks: the walk B' carries content:walk and style:elderly, the A' query's tags."""
    cat = sample_catalog(tmp_path, ("walk_normal_001", "walk_elderly_001", "walk_normal_002"))
    recipe = parse_recipe(
        {
            "name": "walks-elderly",
            "examples": {
                "a": ["content:walk", "style:normal"],
                "a_prime": ["content:walk", "style:elderly"],
            },
            "targets": {"tags": ["content:walk", "style:normal", "take:002"]},
            "output": {"set_tags": ["style:elderly"]},
        },
        "test",
    )
    first = prepare(cat, recipe)
    assert len(first.todo) == 1
    ids = commit_outcomes(cat, first, compute_batch(cat.root, recipe, first.pair_ids(), first.todo))
    (b_prime,) = ids.values()
    again = prepare(Catalog(cat.root), recipe)
    assert again.todo == [] and list(again.done.values()) == [b_prime]
    assert b_prime not in {c for pair in again.pair_ids() for c in pair}
