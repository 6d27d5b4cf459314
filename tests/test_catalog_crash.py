"""Crash safety of the catalog: SIGKILL a real writer process at chosen points, race two
writers, and hold the lock from another process.

Every scenario runs real subprocesses on real files in ``tmp_path``: a folder of perturbed
copies of the sample BVH files (each copy a distinct clip), ingested with
``catalog.ingest.ingest(workers=1)``. After each kill the catalog must hold exactly the rows of
its committed index parts, all readable and digest-checked; ``fsck`` must name exactly the
leftover files and ``fsck(repair=True)`` remove only those; re-running the ingest must end with
the same clips as a clean ingest in another catalog.
"""

from __future__ import annotations

import fnmatch
import json
import os
import random
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import duckdb
import h5py
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from catalog.errors import CatalogLocked
from catalog.fsck import fsck
from catalog.identity import motion_digest
from catalog.ingest import ingest, stage
from catalog.schema import INDEX_SCHEMA
from catalog.store import Catalog
from engine.bvh import read_bvh
from engine.bvh_write import write_bvh
from engine.motion import Motion

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "data_samples" / "bandai"
COPIES = 8  # 8 x 22 sample files = 176 distinct clips
BATCH = 64  # the ingest default: 3 commits (64, 64, 48)
TIMEOUT_S = 60.0  # no wait in this file is longer
REQUIRED = [f.name for f in INDEX_SCHEMA if not f.nullable]

WRITER = r"""
import json, sys, time
from pathlib import Path
from catalog.ingest import ingest
from catalog.store import Catalog
a = json.loads(sys.argv[1])
cat = Catalog(a["catalog"])
if a.get("go"):
    Path(a["ready"]).touch()
    deadline = time.monotonic() + 60
    while not Path(a["go"]).exists():
        if time.monotonic() > deadline:
            sys.exit(3)
        time.sleep(0.002)
def lockstep(done, total):
    # After each batch this writer committed (file done - 1 ended it), wait for the other
    # writer's batch of the same number, so that their commits interleave however the machine
    # schedules the two processes (or until the other has finished).
    n, end = divmod(done - 1, a["batch"])
    if end or not n:
        return
    Path(f"{a['me']}.{n}").touch()
    deadline = time.monotonic() + 30
    while not (Path(f"{a['other']}.{n}").exists() or Path(f"{a['other']}.done").exists()):
        if time.monotonic() > deadline:
            return
        time.sleep(0.002)
step = lockstep if a.get("me") else None
r = ingest(cat, a["folders"], tags=a.get("tags", []), workers=1, batch=a["batch"], progress=step)
if a.get("me"):
    Path(f"{a['me']}.done").touch()
Path(a["out"]).write_text(json.dumps({"added": r.added, "already_present": r.already_present, "failed": r.failed}))
"""

HOLDER = r"""
import sys, time
from pathlib import Path
from catalog.store import Catalog
with Catalog(sys.argv[1]).writer(timeout=5):
    Path(sys.argv[2]).touch()
    time.sleep(120)
"""


# -- fixtures -------------------------------------------------------------------------------


@pytest.fixture
def procs():
    """Popen objects started by a test; any still running at teardown are killed (by pid)."""
    started: list[subprocess.Popen] = []
    yield started
    for p in started:
        if p.poll() is None:
            p.kill()
        p.wait(timeout=TIMEOUT_S)


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    """The source folder (COPIES subfolders k00.. of perturbed sample clips), the writer script,
    and the reference: a clean ingest of the whole folder by the same script in a subprocess."""
    base = tmp_path_factory.mktemp("crash")
    src = base / "src"
    originals = sorted(SAMPLES.glob("*.bvh"))
    assert len(originals) == 22
    motions = [read_bvh(f) for f in originals]
    for k in range(COPIES):
        sub = src / f"k{k:02d}"
        sub.mkdir(parents=True)
        for f, m in zip(originals, motions, strict=True):
            ch = m.channels.copy()
            ch[0, 0] += (k + 1) * 1e-3  # root X position of frame 0: a distinct digest per copy
            write_bvh(Motion(m.skeleton, ch, m.frame_time, m.name), sub / f.name)
    script = base / "writer.py"
    script.write_text(WRITER)
    ref_path = base / "reference"
    Catalog.create(ref_path)
    t0 = time.monotonic()
    p = _start(script, ref_path, [src], base / "ref.json")
    try:
        assert p.wait(timeout=TIMEOUT_S) == 0
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    seconds = time.monotonic() - t0
    ref = Catalog(ref_path).table()
    digests = dict(zip(ref.column("clip_id").to_pylist(), ref.column("digest").to_pylist(), strict=True))
    assert len(digests) == COPIES * len(originals)  # every copy is a distinct clip
    assert json.loads((base / "ref.json").read_text())["failed"] == []
    return {"base": base, "src": src, "script": script, "ref": digests, "ref_seconds": seconds}


# -- helpers --------------------------------------------------------------------------------


def _start(
    script: Path, cat: Path, folders, out: Path, batch: int = BATCH, tags=(), go=None, ready=None, me=None, other=None
):
    args = {"catalog": str(cat), "folders": [str(f) for f in folders], "batch": batch, "tags": list(tags)}
    args |= {"out": str(out), "go": go and str(go), "ready": ready and str(ready)}
    args |= {"me": me and str(me), "other": other and str(other)}
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen([sys.executable, str(script), json.dumps(args)], cwd=ROOT, env=env)


def _parts(cat: Path) -> list[Path]:
    return sorted((cat / "index").glob("part-*.parquet"))


def _raw_index(cat: Path) -> pa.Table:
    """Every committed row, straight from the part files (no dedupe)."""
    parts = _parts(cat)
    if not parts:
        return INDEX_SCHEMA.empty_table()
    return pa.concat_tables([pq.read_table(p, schema=INDEX_SCHEMA) for p in parts])


def _files(cat: Path) -> set[str]:
    return {str(p.relative_to(cat)) for p in cat.rglob("*") if p.is_file() and p.name != "lock"}


def _expected_leftovers(cat: Path) -> list[str]:
    """Computed independently of catalog/: shards no committed part names, and temp files."""
    used = set(_raw_index(cat).column("shard").to_pylist())
    shards = [p for p in (cat / "shards").iterdir() if p.name.startswith("shard-") and p.name not in used]
    temps = [p for d in ("shards", "index", "skeletons") for p in (cat / d).iterdir() if p.name.startswith(".tmp-")]
    return sorted(str(p.relative_to(cat)) for p in [*shards, *temps])


def _kill_when(proc: subprocess.Popen, condition) -> bool:
    """Poll ``condition()`` in a tight loop; SIGKILL the process the moment it holds.

    False if the process ended first (or TIMEOUT_S passed, then it is killed anyway)."""
    deadline = time.monotonic() + TIMEOUT_S
    hit = False
    while time.monotonic() < deadline:
        if condition():
            hit = True
            break
        if proc.poll() is not None:
            return False
    proc.send_signal(signal.SIGKILL)
    rc = proc.wait(timeout=TIMEOUT_S)
    return hit and rc == -signal.SIGKILL


def _listing(cat: Path) -> tuple[list[str], list[str]]:
    return os.listdir(cat / "shards"), os.listdir(cat / "index")


def _during_shard_write(cat: Path):
    """A shard temp file exists while at least one batch is already committed."""

    def cond() -> bool:
        shards, index = _listing(cat)
        return any(n.startswith("part-") for n in index) and any(n.startswith(".tmp-") for n in shards)

    return cond


def _before_index_commit(cat: Path):
    """A renamed shard (or an index temp file) whose index part is not yet there, after a
    first committed batch: the kill lands between the shard's rename and the commit."""

    def cond() -> bool:
        shards, index = _listing(cat)
        parts = {n[len("part-") : -len(".parquet")] for n in index if n.startswith("part-")}
        if not parts:
            return False
        if any(n.startswith(".tmp-") for n in index):
            return True
        return any(n.startswith("shard-") and n[len("shard-") : -len(".h5")] not in parts for n in shards)

    return cond


def check_committed(cat_path: Path, ref: dict[str, str]) -> set[str]:
    """The catalog holds exactly its committed parts' rows, each readable and digest-checked."""
    raw = _raw_index(cat_path)
    for name in REQUIRED:
        assert raw.column(name).null_count == 0, f"partial rows: nulls in {name}"
    ids = raw.column("clip_id").to_pylist()
    assert len(ids) == len(set(ids)), "a clip committed twice"
    cat = Catalog(cat_path)
    table = cat.table()
    assert table.to_pylist() == raw.to_pylist()
    for part in _parts(cat_path):  # each part is one whole batch: one shard, one batch id
        t = pq.read_table(part, schema=INDEX_SCHEMA)
        batch = part.name[len("part-") : -len(".parquet")]
        assert set(t.column("batch").to_pylist()) == {batch}
        assert set(t.column("shard").to_pylist()) == {f"shard-{batch}.h5"}
    for row in table.to_pylist():
        assert ref[row["clip_id"]] == row["digest"]
        m = cat.read_motion(row["clip_id"])
        assert m.channels.shape == (row["frames"], row["channels"])
        assert motion_digest(m) == row["digest"]
    return set(ids)


def check_analyst_globs(cat_path: Path) -> list[str]:
    """What someone without mana sees of a killed writer's catalog: DuckDB's glob over the
    index counts exactly the committed rows (no temporary part read twice or half), and every
    file a ``*.parquet``, ``*.h5`` or ``*.json`` glob of the catalog matches is whole. Returns
    the temporary files there (relative paths), each of which ends in ``.tmp``."""
    raw = _raw_index(cat_path)
    glob = f"'{cat_path}/index/*.parquet'"  # DuckDB's glob matches hidden files too
    con = duckdb.connect()
    try:
        if raw.num_rows == 0:  # killed before its first commit: the glob matches no file at all
            with pytest.raises(duckdb.IOException, match="No files found"):
                con.execute(f"SELECT count(*) FROM {glob}")
        else:
            n, distinct = con.execute(f"SELECT count(*), count(DISTINCT clip_id) FROM {glob}").fetchone()
            ids = [r[0] for r in con.execute(f"SELECT clip_id FROM {glob} ORDER BY 1").fetchall()]
            assert n == distinct == raw.num_rows
            assert ids == sorted(raw.column("clip_id").to_pylist())
    finally:
        con.close()
    temps = []
    for p in sorted(cat_path.rglob("*")):
        if not p.is_file() or ".prefect" in p.parts:
            continue
        if p.name.startswith(".tmp-"):
            assert p.name.endswith(".tmp"), p
            temps.append(str(p.relative_to(cat_path)))
        elif fnmatch.fnmatch(p.name, "*.parquet"):
            pq.read_metadata(p)
        elif fnmatch.fnmatch(p.name, "*.h5"):
            h5py.File(p, "r").close()
        elif fnmatch.fnmatch(p.name, "*.json"):
            json.loads(p.read_text())
    return temps


def check_fsck_and_repair(cat_path: Path, ref: dict[str, str]) -> list[str]:
    """fsck names exactly the leftovers; repair removes only them; a second fsck is clean."""
    check_analyst_globs(cat_path)
    committed = check_committed(cat_path, ref)
    leftovers = _expected_leftovers(cat_path)
    report = fsck(Catalog(cat_path))
    assert report.problems == []
    assert report.rows == len(committed)
    assert sorted(report.orphans) == leftovers
    assert report.clean == (not leftovers)
    before = _files(cat_path)
    repaired = fsck(Catalog(cat_path), repair=True)
    assert sorted(repaired.removed) == leftovers
    assert repaired.orphans == [] and repaired.problems == []
    assert _files(cat_path) == before - set(leftovers)
    assert check_committed(cat_path, ref) == committed
    again = fsck(Catalog(cat_path))
    assert again.clean and again.rows == len(committed) and again.orphans == []
    return leftovers


def finish_and_compare(cat_path: Path, work: dict, **kw) -> None:
    """Re-run the ingest in this process: it completes the rest, same clips as the reference."""
    before = check_committed(cat_path, work["ref"])
    report = ingest(Catalog(cat_path), [work["src"]], workers=1, batch=BATCH, **kw)
    assert report.failed == []
    assert set(report.added) == set(work["ref"]) - before
    assert report.already_present == len(before)
    assert check_committed(cat_path, work["ref"]) == set(work["ref"])
    assert fsck(Catalog(cat_path)).clean


def _crash_cycle(work: dict, name: str, procs, condition_of, verify_hit, attempts):
    """Kill the writer when ``condition_of(cat)`` holds; retry on a fresh catalog with bigger
    batches (larger index parts) when the process got past the point before the kill."""
    for i, (batch, n_tags) in enumerate(attempts):
        cat = work["base"] / f"{name}-{i}"
        Catalog.create(cat)
        tags = [f"bulk:t{j:04d}" for j in range(n_tags)]
        p = _start(work["script"], cat, [work["src"]], cat.parent / f"{name}-{i}.json", batch=batch, tags=tags)
        procs.append(p)
        if _kill_when(p, condition_of(cat)) and verify_hit(cat):
            print(f"\n{name}: kill point hit on attempt {i + 1} (batch {batch}, {n_tags} extra tags)")
            return cat, tags, batch
    pytest.fail(f"{name}: the kill point was never hit in {len(attempts)} attempts")


# -- SIGKILL at chosen points ---------------------------------------------------------------


def test_kill_during_shard_write(work, procs):
    def hit(cat: Path) -> bool:
        return any(p.name.startswith(".tmp-") for p in (cat / "shards").iterdir())

    cat, tags, _ = _crash_cycle(work, "shard", procs, _during_shard_write, hit, [(64, 0), (128, 0), (176, 0)])
    committed = check_committed(cat, work["ref"])
    assert 0 < len(committed) < len(work["ref"])  # killed mid-run, after a committed batch
    assert any(t.startswith("shards/.tmp-") and t.endswith(".h5.tmp") for t in check_analyst_globs(cat))
    leftovers = check_fsck_and_repair(cat, work["ref"])
    assert leftovers and all(x.startswith("shards/.tmp-") for x in leftovers)
    finish_and_compare(cat, work, tags=tags)


def test_kill_before_index_part_commit(work, procs):
    def hit(cat: Path) -> bool:  # an orphan shard: renamed, but its part was never committed
        return any(x.startswith("shards/shard-") for x in _expected_leftovers(cat))

    # more rows and bigger tag lists make the index part (the window) larger on a retry
    attempts = [(64, 0), (64, 200), (128, 400), (128, 800)]
    cat, tags, batch = _crash_cycle(work, "index", procs, _before_index_commit, hit, attempts)
    committed = check_committed(cat, work["ref"])
    # whole batches only: the one whose shard was renamed died uncommitted
    assert len(committed) % batch == 0 and 0 < len(committed) < len(work["ref"])
    leftovers = check_fsck_and_repair(cat, work["ref"])
    orphan = [x for x in leftovers if x.startswith("shards/shard-")]
    assert len(orphan) == 1
    assert all(x.startswith("index/.tmp-") for x in leftovers if x not in orphan)
    finish_and_compare(cat, work, tags=tags)


def test_kill_while_index_part_is_written(work, procs):
    """The first query an analyst types, DuckDB's ``SELECT count(*) FROM 'CAT/index/*.parquet'``,
    after a writer was killed with its index part half-written next to the committed ones."""

    def writing_part(cat: Path):
        def cond() -> bool:
            _, index = _listing(cat)
            return any(n.startswith("part-") for n in index) and any(n.startswith(".tmp-") for n in index)

        return cond

    def hit(cat: Path) -> bool:
        return any(p.name.startswith(".tmp-") for p in (cat / "index").iterdir())

    attempts = [(64, 400), (64, 800), (128, 800), (128, 1600)]
    cat, tags, _ = _crash_cycle(work, "writing", procs, writing_part, hit, attempts)
    temps = check_analyst_globs(cat)
    assert any(t.startswith("index/.tmp-") and t.endswith(".parquet.tmp") for t in temps)
    check_fsck_and_repair(cat, work["ref"])
    finish_and_compare(cat, work, tags=tags)


def test_kill_at_random_times(work, procs):
    """Three kills at seeded random times (one in each third of a clean run's time), each in a
    fresh run; alternately repaired before and
    after the re-run (orphans must not disturb a later ingest, fsck still names them)."""
    rng = random.Random(20261212)
    landed = []
    for i in range(3):
        fraction = rng.uniform(0.05 + 0.3 * i, 0.3 + 0.3 * i)  # one early, one middle, one late
        for attempt in range(4):
            cat = work["base"] / f"random-{i}-{attempt}"
            Catalog.create(cat)
            p = _start(work["script"], cat, [work["src"]], cat.parent / f"random-{i}-{attempt}.json")
            procs.append(p)
            time.sleep(fraction * work["ref_seconds"])
            p.send_signal(signal.SIGKILL)
            if p.wait(timeout=TIMEOUT_S) == -signal.SIGKILL:
                break
            fraction /= 2  # it finished first: kill earlier on a fresh catalog
        else:
            pytest.fail("the writer always finished before the random kill")
        committed = check_committed(cat, work["ref"])
        leftovers = _expected_leftovers(cat)
        landed.append((round(fraction * work["ref_seconds"], 2), len(committed), leftovers))
        if i % 2 == 0:
            check_fsck_and_repair(cat, work["ref"])
            finish_and_compare(cat, work)
        else:
            report = fsck(Catalog(cat))
            assert sorted(report.orphans) == leftovers and report.problems == []
            ingest(Catalog(cat), [work["src"]], workers=1, batch=BATCH)
            assert _expected_leftovers(cat) == leftovers  # the re-run adds none, removes none
            assert check_committed(cat, work["ref"]) == set(work["ref"])
            check_fsck_and_repair(cat, work["ref"])
    print(f"\nclean run {work['ref_seconds']:.2f} s; random kills (s, clips committed, leftovers):", landed)


# -- two writers at once --------------------------------------------------------------------


def test_concurrent_ingests_lose_and_duplicate_nothing(work, procs):
    cat = work["base"] / "concurrent"
    Catalog.create(cat)
    src = work["src"]
    # Both start with the shared folders k00-k02 (so they stage the same clips at the same
    # moment and their commits collide), then each goes on with folders of its own.
    folders = {
        "a": [src / f"k{k:02d}" for k in (0, 1, 2, 3, 4)],
        "b": [src / f"k{k:02d}" for k in (0, 1, 2, 5, 6, 7)],
    }
    go = cat.parent / "concurrent.go"
    turn = {w: cat.parent / f"concurrent-{w}.turn" for w in folders}  # batch by batch, in lockstep
    outs = {}
    for w, fs in folders.items():
        outs[w] = cat.parent / f"concurrent-{w}.json"
        ready = cat.parent / f"concurrent-{w}.ready"
        other = turn["b" if w == "a" else "a"]
        procs.append(_start(work["script"], cat, fs, outs[w], batch=16, go=go, ready=ready, me=turn[w], other=other))
    deadline = time.monotonic() + TIMEOUT_S
    while not all((cat.parent / f"concurrent-{w}.ready").exists() for w in folders):
        assert time.monotonic() < deadline and all(p.poll() is None for p in procs[-2:])
        time.sleep(0.01)
    go.touch()  # both start ingesting at the same moment
    assert [p.wait(timeout=TIMEOUT_S) for p in procs[-2:]] == [0, 0]

    reports = {w: json.loads(o.read_text()) for w, o in outs.items()}
    a, b = (set(reports[w]["added"]) for w in ("a", "b"))
    assert not a & b  # no clip added by both
    assert a | b == set(work["ref"])  # the union of both folders is the whole set
    for w, fs in folders.items():
        assert reports[w]["failed"] == []
        assert len(reports[w]["added"]) + reports[w]["already_present"] == 22 * len(fs)
    # a writer never re-reads the index while it parses: every shared clip the other had
    # committed first was skipped by commit() under the lock
    assert reports["a"]["already_present"] + reports["b"]["already_present"] == 3 * 22
    raw_ids = _raw_index(cat).column("clip_id").to_pylist()
    assert len(raw_ids) == len(set(raw_ids)) == len(work["ref"])  # nothing twice in the raw parts
    assert check_committed(cat, work["ref"]) == set(work["ref"])
    report = fsck(Catalog(cat))
    assert report.clean and report.rows == len(work["ref"])

    # They really raced: each writer's commits began before the other's ended.
    batch_of = dict(zip(raw_ids, _raw_index(cat).column("batch").to_pylist(), strict=True))
    index = cat / "index"
    span = {}
    for w, added in (("a", a), ("b", b)):
        times = [(index / f"part-{batch_of[c]}.parquet").stat().st_mtime_ns for c in added]
        span[w] = (min(times), max(times))
    assert span["a"][0] < span["b"][1] and span["b"][0] < span["a"][1]


# -- the lock -------------------------------------------------------------------------------


def test_lock_is_exclusive_and_freed_when_the_holder_is_killed(procs, tmp_path):
    cat_path = tmp_path / "locked"
    cat = Catalog.create(cat_path)
    script = tmp_path / "holder.py"
    script.write_text(HOLDER)
    held = tmp_path / "held"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    holder = subprocess.Popen([sys.executable, str(script), str(cat_path), str(held)], cwd=ROOT, env=env)
    procs.append(holder)
    deadline = time.monotonic() + TIMEOUT_S
    while not held.exists():
        assert holder.poll() is None and time.monotonic() < deadline
        time.sleep(0.01)

    t0 = time.monotonic()
    with pytest.raises(CatalogLocked) as info:
        with Catalog(cat_path).writer(timeout=0.5):
            pytest.fail("got the lock while another process holds it")
    assert 0.5 <= time.monotonic() - t0 < 5
    message = str(info.value)
    assert "\n" not in message
    assert str(cat_path) in message and f"pid {holder.pid}" in message

    path = SAMPLES / "dataset-2_walk_normal_001.bvh"
    staged = stage(path, read_bvh(path), [], {})
    files = _files(cat_path)
    with pytest.raises(CatalogLocked, match=re.escape(str(cat_path))):
        cat.commit([staged], lock_timeout=0.5)
    assert _files(cat_path) == files and cat.table().num_rows == 0  # nothing written

    holder.send_signal(signal.SIGKILL)
    assert holder.wait(timeout=TIMEOUT_S) == -signal.SIGKILL
    t0 = time.monotonic()
    with Catalog(cat_path).writer(timeout=0.5):
        pass
    assert time.monotonic() - t0 < 0.5  # free at once: the kernel dropped the dead holder's flock
    rows = Catalog(cat_path).commit([staged], lock_timeout=0.5)
    assert [r["clip_id"] for r in rows] == [staged.row["clip_id"]]
    assert np.array_equal(Catalog(cat_path).read_motion(staged.row["clip_id"]).channels, staged.motion.channels)
    assert fsck(Catalog(cat_path)).clean
