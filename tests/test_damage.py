"""Damage is found, named and survived: each kind made on a real catalog (real BVH, HDF5,
Parquet, a real enrich where it matters), then seen through the real CLI in a subprocess."""

from __future__ import annotations

import json
import logging
import os
import re
import shutil
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import h5py
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from cli_json import json_rows

from catalog import Catalog, CatalogError
from catalog.cache import ResultCache, _digest
from catalog.enrich import commit_outcomes, compute_batch, prepare
from catalog.fsck import fsck
from catalog.ingest import ingest, stage
from catalog.query import query
from catalog.recipes import parse_recipe
from catalog.runs import process_started
from catalog.schema import INDEX_SCHEMA
from engine.motion import Motion, Skeleton

ROOT = Path(__file__).resolve().parents[1]
BANDAI = ROOT / "data_samples" / "bandai"
EXAMPLES = ("walk_normal_001", "walk_elderly_001")
TARGETS = ("run_normal_001", "run_active_001")
RECIPE_DICT = {
    "name": "elderly",
    "examples": {"a": ["content:walk", "style:normal"], "a_prime": ["content:walk", "style:elderly"]},
    "targets": {"tags": ["content:run"], "exclude": ["style:elderly"]},
    "output": {"set_tags": ["style:elderly"]},
}
RECIPE = parse_recipe(RECIPE_DICT, "test")


def _mana(*args, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "mana.cli", *map(str, args)], capture_output=True, text=True, timeout=timeout, cwd=ROOT
    )


@pytest.fixture(scope="module")
def pristine(tmp_path_factory) -> Path:
    """A captured catalog of four clips in two commits (two index parts, two shards)."""
    base = tmp_path_factory.mktemp("pristine")
    cat = Catalog.create(base / "cat")
    for i, labels in enumerate((EXAMPLES, TARGETS)):
        src = base / f"src{i}"
        src.mkdir()
        for label in labels:
            shutil.copy(BANDAI / f"dataset-2_{label}.bvh", src / f"dataset-2_{label}.bvh")
        assert ingest(cat, [src], workers=1).ok
    return cat.root


@pytest.fixture()
def cat(pristine, tmp_path) -> Catalog:
    shutil.copytree(pristine, tmp_path / "cat")
    return Catalog(tmp_path / "cat")


def _parts(cat: Catalog) -> list[Path]:
    return sorted(cat.index_dir.glob("part-*.parquet"))


def _truth(cat: Catalog, skip: Path | None = None) -> pa.Table:
    """The rows of the parts as committed, read straight with pyarrow."""
    return pa.concat_tables([pq.read_table(p, schema=INDEX_SCHEMA) for p in _parts(cat) if p != skip])


def _lines(text: str, prefix: str) -> list[str]:
    return [ln for ln in text.splitlines() if ln.startswith(prefix)]


# -- index parts ----------------------------------------------------------------------------


def test_a_truncated_part_is_named_by_fsck_and_skipped_by_queries(cat):
    part = _parts(cat)[1]
    kept = _truth(cat, skip=part)
    part.write_bytes(part.read_bytes()[: part.stat().st_size // 2])
    p = _mana("fsck", "--catalog", cat.root)
    assert p.returncode == 1, p.stderr
    assert p.stderr == ""  # no traceback
    problems = _lines(p.stdout, "problem: ")
    assert len(problems) == 1 and problems[0].startswith(f"problem: index/{part.name}: unreadable Parquet (")
    repair = _mana("fsck", "--catalog", cat.root, "--repair")
    assert repair.returncode == 1 and part.exists()  # a damaged committed part is never deleted
    assert _lines(repair.stdout, "cannot repair: ") == [
        f"cannot repair: index/{part.name}: damaged committed data; restore it from a backup or re-ingest its clips"
    ]
    for args in (
        ("query", "--catalog", cat.root, "--format", "json"),
        ("sql", "--catalog", cat.root, "SELECT * FROM clips", "--format", "json"),
    ):
        q = _mana(*args)
        assert q.returncode == 0, q.stderr
        assert sorted(r["clip_id"] for r in json_rows(q.stdout)) == sorted(kept.column("clip_id").to_pylist())
        warning = q.stderr.strip().splitlines()
        assert len(warning) == 1 and str(part) in warning[0] and "skipped" in warning[0]
    show = _mana("show", "--catalog", cat.root, kept.column("clip_id")[0].as_py())
    assert show.returncode == 0 and len(show.stderr.strip().splitlines()) == 1
    fresh = Catalog(cat.root)
    assert fresh.table().column("clip_id").to_pylist() == kept.column("clip_id").to_pylist()
    assert list(fresh.skipped) == [part.name]


def test_a_part_the_catalog_did_not_write_is_reported_and_not_read(cat, tmp_path):
    first, second = _parts(cat)
    truth = _truth(cat)
    # An analyst's DuckDB COPY over a committed part, changing one row's tags.
    import duckdb

    victim = pq.read_table(first).column("clip_id")[0].as_py()
    forged = tmp_path / "forged.parquet"
    duckdb.sql(
        f"COPY (SELECT * REPLACE (CASE WHEN clip_id = '{victim}' THEN ['owner:mallory'] ELSE tags END AS tags) "
        f"FROM read_parquet('{first}')) TO '{forged}' (FORMAT parquet)"
    )
    shutil.copy(forged, first)
    # A copy of a committed part dropped in under a new name.
    dropped = cat.index_dir / "part-29990101T000000-deadbeef.parquet"
    shutil.copy(second, dropped)
    # pyarrow rewriting the other with the index schema (a schema fsck accepts) and a new tag.
    t = pq.read_table(second, schema=INDEX_SCHEMA)
    tags = [[*row, "owner:mallory"] for row in t.column("tags").to_pylist()]
    pq.write_table(
        t.set_column(
            t.schema.get_field_index("tags"), INDEX_SCHEMA.field("tags"), pa.array(tags, pa.list_(pa.string()))
        ),
        second,
    )
    p = _mana("fsck", "--catalog", cat.root)
    assert p.returncode == 1
    # The schema problem goes on to say which column differs: compare up to that.
    problems = sorted(re.sub(r"(\(catalog/schema\.py\)): .*", r"\1", line) for line in _lines(p.stdout, "problem: "))
    assert problems == sorted(
        [
            f"problem: index/{first.name}: its schema is not the index schema (catalog/schema.py)",
            f"problem: index/{second.name}: does not match its commit record (changed since it was committed)",
            f"problem: index/{dropped.name}: not in the commit record (the catalog did not write it)",
        ]
    )
    q = _mana("query", "--catalog", cat.root, "--tag", "owner:mallory", "--format", "json")
    assert q.returncode == 1 and json_rows(q.stdout) == []  # only refused parts had that tag
    lines = q.stderr.strip().splitlines()
    assert len(lines) == 4  # one line per refused part, and the hint that no clip has the tag
    assert lines[-1].startswith("mana query: no clip has tag 'owner:mallory'")
    assert Catalog(cat.root).table().num_rows == 0 and truth.num_rows == 4


def test_parts_from_before_commit_records_are_noted_then_adopted(cat, tmp_path):
    # A catalog written before commit records: no records file, shards without the digest.
    (cat.index_dir / "_records.sha256").unlink()
    for shard in cat.shards.glob("shard-*.h5"):
        with h5py.File(shard, "r+") as f:
            del f.attrs["index_part_sha256"]
    old = Catalog(cat.root)
    assert old.table().num_rows == 4 and old.skipped == {}
    r = fsck(old)
    assert r.problems == [] and len(r.notes) == 2 and all("no commit record" in n for n in r.notes)
    # The next commit adopts them: from then on they are checked like any other.
    src = tmp_path / "more"
    src.mkdir()
    shutil.copy(BANDAI / "dataset-2_run_elderly_001.bvh", src)
    assert ingest(old, [src], workers=1).ok
    r = fsck(Catalog(cat.root))
    assert r.problems == [] and r.notes == [] and r.rows == 5
    part = _parts(cat)[0]
    part.write_bytes(part.read_bytes().replace(b"style:normal", b"style:normaX"))
    assert [p.split(": ")[0] for p in fsck(Catalog(cat.root)).problems] == [f"index/{part.name}"]


# -- shards and skeletons -------------------------------------------------------------------


def test_an_overwritten_hdf5_object_header_is_named(cat, tmp_path):
    row = cat.table().to_pylist()[0]
    path = cat.shards / row["shard"]
    with h5py.File(path, "r") as f:
        addr = h5py.h5o.get_info(f["clips"][row["clip_id"]]["channels"].id).addr
    with open(path, "r+b") as f:
        f.seek(addr)
        f.write(b"\xff" * 64)
    p = _mana("fsck", "--catalog", cat.root)
    assert p.returncode == 1 and p.stderr == ""
    problems = _lines(p.stdout, "problem: ")
    assert len(problems) == 1 and problems[0].startswith(
        f"problem: {row['clip_id']}: damaged in shard {row['shard']} ("
    )
    e = _mana("export", "--catalog", cat.root, row["clip_id"], "-o", tmp_path / "out")
    err = e.stderr.strip().splitlines()
    assert e.returncode == 1 and len(err) == 1 and row["clip_id"] in err[0] and row["shard"] in err[0]
    with pytest.raises(CatalogError, match=f"{row['clip_id']}: cannot read from shard {row['shard']}"):
        Catalog(cat.root).read_motion(row["clip_id"])
    repair = _mana("fsck", "--catalog", cat.root, "--repair")
    assert path.exists() and f"cannot repair: shards/{row['shard']}: damaged committed data" in repair.stdout


def test_a_truncated_shard_and_garbage_skeleton_json_are_named(cat, tmp_path):
    rows = cat.table().to_pylist()
    skeleton = cat.skeleton_dir / f"{rows[0]['skeleton_id']}.json"
    skeleton.write_text("{garbage")
    p = _mana("fsck", "--catalog", cat.root)
    assert p.returncode == 1 and p.stderr == ""
    assert _lines(p.stdout, "problem: ") == [
        f"problem: skeletons/{skeleton.name}: damaged skeleton file "
        "(Expecting property name enclosed in double quotes: line 1 column 2 (char 1)); its clips cannot be read"
    ]
    e = _mana("export", "--catalog", cat.root, rows[0]["clip_id"], "-o", tmp_path / "out")
    assert e.returncode == 1 and e.stderr.count("\n") == 1 and f"{skeleton}: damaged skeleton file" in e.stderr
    skeleton.write_text("[1, 2]")  # JSON, but not a skeleton
    with pytest.raises(CatalogError, match="damaged skeleton file"):
        Catalog(cat.root).read_motion(rows[0]["clip_id"])
    shard = cat.shards / rows[0]["shard"]
    shard.write_bytes(shard.read_bytes()[:1000])
    r = fsck(Catalog(cat.root), repair=True)
    part = f"index/part-{shard.name[len('shard-') : -len('.h5')]}.parquet"
    assert r.problems[0].startswith(f"{part}: its commit record is in shards/{shard.name}, which is unreadable (")
    assert r.cannot_repair[:2] == [
        f"{part}: damaged committed data; restore it from a backup or re-ingest its clips",
        f"shards/{shard.name}: damaged committed data; restore it from a backup or re-ingest its clips",
    ]
    assert shard.exists()


# -- caches ---------------------------------------------------------------------------------


def _forge(cache: ResultCache, key: str, channels: np.ndarray, frame_time: float) -> None:
    """A well-formed entry, with a digest that matches what it holds: only the checks of
    its content can refuse it."""
    diag = json.dumps({})
    path = cache._path(key)
    np.savez(
        path.with_suffix(".tmp.npz"),
        channels=channels,
        frame_time=np.float64(frame_time),
        diagnostics=np.str_(diag),
        sha256=np.str_(_digest(channels, frame_time, diag)),
    )
    os.replace(path.with_suffix(".tmp.npz"), path)


@pytest.mark.parametrize("damage", ["shape", "nan"])
def test_a_bad_cache_entry_is_a_logged_miss_and_never_committed(cat, damage, caplog):
    the_plan = prepare(cat, RECIPE)
    assert len(the_plan.todo) == 2
    first = compute_batch(cat.root, RECIPE, the_plan.pair_ids(), the_plan.todo)
    assert [o.status for o in first] == ["computed"] * 2
    cache = ResultCache(cat.cache_dir / "results")
    good = cache.get(first[0].job.key)
    bad = good.channels.copy()
    if damage == "shape":
        bad = bad[:, :-1]
    else:
        bad[3, 5] = np.nan
    # Between compute and commit: that target fails with the reason, the other is committed.
    _forge(cache, first[0].job.key, bad, good.frame_time)
    with caplog.at_level(logging.WARNING, logger="mana.cache"):
        ids = commit_outcomes(cat, the_plan, first)
    assert first[0].status == "failed" and "left the cache (or was damaged)" in first[0].error
    assert list(ids) == [first[1].job.target]
    assert any(str(cache._path(first[0].job.key)) in r.message for r in caplog.records)
    # The next batch recomputes it (the entry is a miss) and commits a finite B'.
    again = prepare(Catalog(cat.root), RECIPE)
    assert [j.target for j in again.todo] == [first[0].job.target]
    redo = compute_batch(cat.root, RECIPE, again.pair_ids(), again.todo)
    assert redo[0].status == "computed"
    ids = commit_outcomes(Catalog(cat.root), again, redo)
    fresh = Catalog(cat.root)
    m = fresh.read_motion(ids[first[0].job.target])
    np.testing.assert_array_equal(m.channels, good.channels)
    assert fsck(fresh).clean
    # A bad entry found by a worker: a miss there too, and the target is computed again.
    _forge(cache, first[1].job.key, bad if damage == "nan" else bad[:0], good.frame_time)
    assert cache.get(first[1].job.key) is None
    assert compute_batch(cat.root, RECIPE, the_plan.pair_ids(), [first[1].job])[0].status == "computed"
    assert np.isfinite(cache.get(first[1].job.key).channels).all()


def test_a_cache_entry_whose_payload_changed_is_a_miss(cat):
    the_plan = prepare(cat, RECIPE)
    job = the_plan.todo[0]
    compute_batch(cat.root, RECIPE, the_plan.pair_ids(), [job])
    cache = ResultCache(cat.cache_dir / "results")
    path = cache._path(job.key)
    with np.load(path) as z:
        fields = {k: z[k] for k in z.files}
    fields["channels"] = fields["channels"] + 1.0  # plausible values, a stale digest
    np.savez(path, **fields)
    assert cache.get(job.key) is None
    assert compute_batch(cat.root, RECIPE, the_plan.pair_ids(), [job])[0].status == "computed"
    assert cache.get(job.key) is not None


def test_a_byte_flipped_index_snapshot_is_not_believed(cat, caplog):
    writer = Catalog(cat.root)
    writer.snapshot_rows = 1
    truth = writer.table()
    (snap,) = cat.cache_dir.glob("index-*.arrow")
    data = snap.read_bytes()
    assert b"style:normal" in data
    snap.write_bytes(data.replace(b"style:normal", b"style:evil!!", 1))  # same size, other tags
    reader = Catalog(cat.root)
    reader.snapshot_rows = 1
    with caplog.at_level(logging.WARNING, logger="mana.catalog"):
        got = reader.table()
    assert got.to_pylist() == truth.to_pylist() == _truth(cat).to_pylist()
    assert query(reader, tags_all=["style:evil!!"]).empty
    assert any("damaged index snapshot" in r.message and snap.name in r.message for r in caplog.records)
    (rewritten,) = cat.cache_dir.glob("index-*.arrow")  # rebuilt from the parts
    later = Catalog(cat.root)
    later.snapshot_rows = 1
    assert later.table().to_pylist() == truth.to_pylist() and rewritten.read_bytes() == data  # the true bytes


# -- commits --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "spoil",
    [
        (
            "channels",
            lambda m: Motion(
                m.skeleton,
                np.where(np.arange(m.channels.size).reshape(m.channels.shape) == 7, np.inf, m.channels),
                m.frame_time,
            ),
        ),
        ("offsets", lambda m: Motion(_skeleton_with(m.skeleton, np.nan), m.channels, m.frame_time)),
        ("frame time", lambda m: Motion(m.skeleton, m.channels, 1e300)),
        ("frame time", lambda m: Motion(m.skeleton, m.channels, float("nan"))),
    ],
)
def test_a_commit_refuses_non_finite_clips_and_writes_nothing(cat, clip, spoil):
    what, make = spoil
    bad = make(clip("run_feminine_001"))
    good = clip("run_youthful_001")
    before = sorted(p.relative_to(cat.root) for p in cat.root.rglob("*") if p.is_file() and p.name != "lock")
    staged = [stage(Path("/x/good.bvh"), good, [], {}), stage(Path("/x/bad.bvh"), bad, [], {})]
    with pytest.raises(CatalogError, match=f"^{staged[1].row['clip_id']}: {what}"):
        cat.commit(staged)
    after = sorted(p.relative_to(cat.root) for p in cat.root.rglob("*") if p.is_file() and p.name != "lock")
    assert after == before and Catalog(cat.root).table().num_rows == 4


def _skeleton_with(sk: Skeleton, value: float) -> Skeleton:
    offsets = sk.offsets.copy()
    offsets[1, 0] = value
    return Skeleton(sk.names, sk.parents, offsets, sk.channels, sk.end_parents, sk.end_offsets)


# -- runs and temporary files ----------------------------------------------------------------

KILLED_RUN = textwrap.dedent(
    """
    import json, os, signal, sys
    from pathlib import Path
    from flows.prefect_env import prefect_environment
    cat = Path(sys.argv[1])
    prefect_environment(cat)
    from flows import enrich as flows
    from flows.scheduler import add_progress_listener

    def die(done, total, recipe):
        if total and done == total:  # the last batch is committed and on record: a kill now
            os.killpg(os.getpgid(0), signal.SIGKILL)

    add_progress_listener(die)
    flows.enrich(str(cat), json.loads(sys.argv[2]), batch_size=1, workers=1)
    """
)


def test_a_run_killed_after_its_last_commit_keeps_its_record(cat, warm_prefect, tmp_path):
    script = tmp_path / "killed.py"
    script.write_text(KILLED_RUN)
    warm_prefect(cat.root)  # a first run's Prefect start is not what is tested here
    recipe = {**RECIPE_DICT, "targets": {"tags": ["content:run", "style:active"]}}  # one target: cheap
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.Popen(
        [sys.executable, str(script), str(cat.root), json.dumps(recipe)], cwd=ROOT, env=env, start_new_session=True
    )
    try:
        assert p.wait(timeout=300) == -signal.SIGKILL
    finally:
        try:
            os.killpg(p.pid, signal.SIGKILL)  # the run's own process group (its Prefect server)
        except ProcessLookupError:
            pass
    (record,) = (cat.root / "runs").glob("*.json")
    run = json.loads(record.read_text())
    assert run["status"] == "running" and run["computed"] == 1 and len(run["clips"]) == 1
    assert Catalog(cat.root).table().num_rows == 5  # its B' committed
    assert prepare(Catalog(cat.root), parse_recipe(recipe, "t")).todo == []  # the next run finds it done
    f = _mana("fsck", "--catalog", cat.root)
    notes = _lines(f.stdout, "note: ")
    assert len(notes) == 1 and notes[0].startswith(f"note: runs/{record.name}: run of elderly started ")
    assert "never finished" in notes[0] and _lines(f.stdout, "problem: ") == []
    leftovers = _lines(f.stdout, "orphan: ")
    assert leftovers and all(ln.startswith("orphan: reports/.elderly-") and ln.endswith(".tmp") for ln in leftovers)
    r = _mana("report", "--catalog", cat.root, "--run", run["run_id"][:8], "-o", tmp_path / "r")
    assert r.returncode == 0, r.stderr
    assert all(c in (tmp_path / "r" / "index.html").read_text() for c in run["clips"])
    assert not list((cat.root / "reports").glob("elderly-*"))  # no report of the killed run looks whole
    fixed = _mana("fsck", "--catalog", cat.root, "--repair")
    assert sorted(_lines(fixed.stdout, "removed: ")) == sorted(ln.replace("orphan: ", "removed: ") for ln in leftovers)
    again = _mana("fsck", "--catalog", cat.root)
    assert again.returncode == 0 and len(_lines(again.stdout, "note: ")) == 1


def test_fsck_lists_and_repair_removes_every_temp_file_and_nothing_else(cat):
    hexid = "0123456789abcdef0123456789abcdef"
    key = "ab" + "0" * 62
    (cat.cache_dir / "results" / "ab").mkdir(parents=True)
    for d in ("runs", "reports"):
        (cat.root / d).mkdir()
    temps = [
        f".tmp-{hexid}-catalog.json",
        f"shards/.tmp-{hexid}-shard-20260101T000000-00000000.h5",
        f"index/.tmp-{hexid}-part-20260101T000000-00000000.parquet",
        f"index/.tmp-{hexid}-records.sha256",
        f"skeletons/.tmp-{hexid}-s0123456789abcde.json",
        f"cache/.tmp-{hexid}-index-0123456789abcdef0123-.arrow",
        f"cache/results/ab/.tmp-{hexid}.npz",
        f"cache/results/ab/.tmp-{hexid}.failed",
        f"runs/.tmp-{hexid}-{hexid}.json",
        "reports/.elderly-01234567.html.tmp",
        "reports/.elderly-01234567.html.blocks.tmp",
        "reports/.elderly-01234567.1a2b3c4d.report.tmp",  # a report's folder being written (a file here)
        # the names this mana writes (the ones above without ".tmp" are a mana's from before)
        f".tmp-{hexid}-catalog.json.tmp",
        f"shards/.tmp-{hexid}-shard-20260101T000000-00000001.h5.tmp",
        f"index/.tmp-{hexid}-part-20260101T000000-00000001.parquet.tmp",
        f"index/.tmp-{hexid}-_records.sha256.tmp",
        f"skeletons/.tmp-{hexid}-s0123456789abcde.json.tmp",
        f"cache/.tmp-{hexid}-index-0123456789abcdef0123-.arrow.tmp",
        f"cache/results/ab/.tmp-{hexid}.npz.tmp",
        f"cache/results/ab/.tmp-{hexid}.failed.tmp",
        f"runs/.tmp-{hexid}-{hexid}.json.tmp",
    ]
    foreign = [
        "notes.txt",
        ".tmp-mine",
        "shards/readme.h5.txt",
        "index/.tmp-x",
        "cache/results/ab/.tmp-keep.npz",
        "cache/results/ab/.tmp-keep.npz.tmp",
        f"cache/results/ab/{key}.npz.bak",
        "reports/mine.html.tmp",
        f".prefect/.tmp-{hexid}-x.json",
        "runs/.tmp-notmine",
    ]
    for name in [*temps, *foreign]:
        path = cat.root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(b"x")
    p = _mana("fsck", "--catalog", cat.root)
    assert p.returncode == 1
    assert sorted(_lines(p.stdout, "orphan: ")) == sorted(f"orphan: {t}" for t in temps)
    r = _mana("fsck", "--catalog", cat.root, "--repair")
    assert sorted(_lines(r.stdout, "removed: ")) == sorted(f"removed: {t}" for t in temps)
    assert not any((cat.root / t).exists() for t in temps)
    assert all((cat.root / f).read_bytes() == b"x" for f in foreign)
    assert _mana("fsck", "--catalog", cat.root).returncode == 0


def test_ingest_fails_a_file_the_commit_would_refuse_and_commits_the_rest(tmp_path, clip):
    from engine.bvh import write_bvh

    src = tmp_path / "src"
    src.mkdir()
    m = clip("run_normal_001")
    # The writer refuses such a clip too: write a good one, then make its Frame Time 0.02 fps.
    write_bvh(m, src / "slow.bvh")
    text = (src / "slow.bvh").read_text()
    head, sep, rest = text.partition("Frame Time:")
    (src / "slow.bvh").write_text(head + sep + " 50.0\n" + rest.split("\n", 1)[1])
    shutil.copy(BANDAI / "dataset-2_run_active_001.bvh", src)
    cat = Catalog.create(tmp_path / "cat")
    report = ingest(cat, [src], workers=1)
    [(path, reason)] = report.failed
    assert path == str(src / "slow.bvh") and "Frame Time" in reason and "50" in reason
    assert len(report.added) == 1 and Catalog(cat.root).table().num_rows == 1


def test_repair_keeps_the_temp_files_of_a_run_still_going(cat):
    import socket

    (cat.root / "runs").mkdir()
    (cat.root / "reports").mkdir()
    live = {"recipe": "elderly", "run_id": "r" * 32, "status": "running", "pid": os.getpid()}
    live["pid_started"] = process_started(os.getpid())
    (cat.root / "runs" / f"{'r' * 32}.json").write_text(json.dumps({**live, "host": socket.gethostname()}))
    streaming = cat.root / "reports" / ".elderly-rrrrrrrr.html.blocks.tmp"
    stale = cat.shards / f".tmp-{'0' * 32}-shard-x.h5"  # commits' temp files are under the lock repair holds
    streaming.write_text("x")
    stale.write_text("x")
    r = fsck(Catalog(cat.root), repair=True)
    assert r.removed == [str(stale.relative_to(cat.root))] and streaming.exists()
    assert r.kept == [f"reports/{streaming.name} (run {'r' * 32} is still running)"]
    assert r.notes == [f"runs/{'r' * 32}.json: run of elderly is still running (pid {os.getpid()})"]


@pytest.mark.parametrize("forged", [{"pid": 1}, {"pid": 1, "pid_started": 12345.0}, {"pid": "1"}])
def test_a_forged_running_record_does_not_keep_temp_files_from_repair(cat, forged):
    import socket

    (cat.root / "runs").mkdir()
    (cat.root / "reports").mkdir()
    record = {"recipe": "elderly", "run_id": "f" * 32, "status": "running", "host": socket.gethostname(), **forged}
    (cat.root / "runs" / f"{'f' * 32}.json").write_text(json.dumps(record))
    streaming = cat.root / "reports" / ".elderly-ffffffff.html.blocks.tmp"
    streaming.write_text("x")
    r = fsck(Catalog(cat.root), repair=True)
    assert r.removed == [str(streaming.relative_to(cat.root))] and not streaming.exists() and r.kept == []
    assert "never finished" in r.notes[0]
