"""Speed of the motion catalog: ingest, index queries at 100,000 clips, clip reads (run by hand).

1. Ingest of the 171 developer BVH files (../shared/data_samples_src) into a fresh catalog:
   the parse alone (``engine.bvh.read_bvh`` over the files, one process), staging (digest,
   row), the commits alone (``Catalog.commit`` in batches of 64), ``ingest()`` end to end with
   the default workers (all cores) and with one worker (timed inside a fresh ``python -c``), and
   the ``mana ingest`` command as a whole process: clips/s and shares.
2. A synthetic index of 100,000 clips built from the real rows (new clip ids and digests,
   varied tags, half of them derived with a recipe), written as 10 index parts; the shards do
   not exist (queries read only the index). ``catalog.query.query`` by two tags and by kind +
   recipe, and a DuckDB aggregate through ``catalog.query.sql``: median ms, cold (a new
   ``Catalog``, so reading the Parquet parts is included) and warm (index cached).
3. ``Catalog.read_motion`` of 1,000 random clips from a catalog of ~1,000 real clips (the
   171 files staged six times with perturbed values): ms per clip.

    .venv/bin/python bench/bench_catalog.py [--repeats 11] [--write]

``--write`` replaces the "## Catalog (bench/bench_catalog.py)" section of bench/RESULTS.md
(appending it if absent) and leaves the other sections alone.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import platform
import random
import statistics
import subprocess
import sys
import tempfile
import time
from datetime import UTC, datetime, timedelta
from pathlib import Path

import h5py
import numpy as np
import pyarrow as pa
import pyarrow.feather as feather
import pyarrow.parquet as pq

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from machine import RESULTS, cpu_model, publish  # noqa: E402

from catalog.ingest import BATCH, label_regex, label_tags, scan, stage  # noqa: E402
from catalog.query import query, select, sql  # noqa: E402
from catalog.schema import COLUMNS, INDEX_SCHEMA  # noqa: E402
from catalog.store import Catalog  # noqa: E402
from engine.bvh import read_bvh  # noqa: E402
from engine.motion import Motion  # noqa: E402

DEV = ROOT.parent / "shared" / "data_samples_src"
HEADING = "## Catalog (bench/bench_catalog.py)"
N_SYNTH = 100_000
N_PARTS = 10
N_READS = 1_000
TARGET_MS = 100.0
STYLES = ("normal", "elderly", "exhausted", "feminine", "masculine", "active", "youthful", "childish", "proud")
RECIPES = ("elderly-from-walk", "exhausted-from-walk", "feminine-from-run", "proud-from-walk", "youthful-retimed")
SQL = (
    "SELECT recipe, count(*) AS n, avg(frames) AS mean_frames FROM clips "
    "WHERE list_contains(tags, 'style:elderly') GROUP BY recipe ORDER BY recipe"
)


def machine() -> tuple[str, int]:
    return cpu_model(), os.cpu_count() or 1


def timed_ms(fn, repeats: int) -> tuple[float, float, object]:
    """(median ms, min ms, last result) over ``repeats`` calls."""
    out = None
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times), min(times), out


def median_ms(fn, repeats: int) -> tuple[float, object]:
    med, _, out = timed_ms(fn, repeats)
    return med, out


# -- 1. ingest ------------------------------------------------------------------------------


def bench_ingest(tmp: Path, repeats: int) -> tuple[list[str], Path]:
    paths = scan([DEV])
    n = len(paths)
    size = sum(p.stat().st_size for p in paths) / 2**20
    rx = label_regex(None)
    parse_s, stage_s, commit_s = [], [], []
    for r in range(repeats):
        t0 = time.perf_counter()
        motions = [read_bvh(p) for p in paths]
        t1 = time.perf_counter()
        staged = [stage(p, m, label_tags(p.stem, rx), {}) for p, m in zip(paths, motions, strict=True)]
        t2 = time.perf_counter()
        cat = Catalog.create(tmp / f"commit-{r}")
        for i in range(0, n, BATCH):
            cat.commit(staged[i : i + BATCH])
        t3 = time.perf_counter()
        assert cat.table().num_rows == n
        parse_s.append(t1 - t0)
        stage_s.append(t2 - t1)
        commit_s.append(t3 - t2)
    parse, stg, commit = (statistics.median(x) for x in (parse_s, stage_s, commit_s))
    serial = parse + stg + commit

    # End to end in a fresh interpreter (`python -c`: spawned parser workers then import only what
    # they need, not this script's pandas/DuckDB), timing the ingest() call itself; and the CLI.
    e2e = {}
    for workers in (None, 1):
        walls = []
        for r in range(repeats):
            code = (
                "import sys, time; from catalog.ingest import ingest; from catalog.store import Catalog; "
                "c = Catalog.create(sys.argv[1]); t = time.perf_counter(); "
                f"rep = ingest(c, [sys.argv[2]], workers={workers}); "
                "print(time.perf_counter() - t, len(rep.added), len(rep.failed))"
            )
            out = subprocess.run(
                [sys.executable, "-c", code, str(tmp / f"ingest-{workers}-{r}"), str(DEV)],
                cwd=ROOT,
                capture_output=True,
                text=True,
                check=True,
            ).stdout.split()
            assert out[1:] == [str(n), "0"], out
            walls.append(float(out[0]))
        e2e[workers] = statistics.median(walls)
    cli = []
    for r in range(repeats):
        t0 = time.perf_counter()
        subprocess.run(
            [str(Path(sys.executable).parent / "mana"), "ingest", str(DEV), "--catalog", str(tmp / f"cli-{r}")],
            cwd=ROOT,
            capture_output=True,
            check=True,
        )
        cli.append(time.perf_counter() - t0)
    cli_s = statistics.median(cli)

    rows = [
        f"{n} files, {size:.1f} MiB of BVH text; {sum(m.n_frames for m in motions):,} frames in all. "
        f"Median of {repeats} runs, each into a fresh catalog.",
        "",
        "| step | seconds | clips/s | share of the serial sum |",
        "|---|---:|---:|---:|",
        f"| parse: `read_bvh` over the files (1 process) | {parse:.2f} | {n / parse:.0f} | {parse / serial:.0%} |",
        f"| stage: digest + index row | {stg:.2f} | {n / stg:.0f} | {stg / serial:.0%} |",
        f"| write: `Catalog.commit`, batches of {BATCH} ({-(-n // BATCH)} shards + parts) | {commit:.2f} "
        f"| {n / commit:.0f} | {commit / serial:.0%} |",
        f"| serial sum | {serial:.2f} | {n / serial:.0f} | 100% |",
        f"| `ingest()` end to end, default workers ({os.cpu_count()}) | {e2e[None]:.2f} | {n / e2e[None]:.0f} | |",
        f"| `ingest()` end to end, `workers=1` | {e2e[1]:.2f} | {n / e2e[1]:.0f} | |",
        f"| `mana ingest DIR --catalog CAT` whole process (default workers) | {cli_s:.2f} | {n / cli_s:.0f} | |",
        "",
        f"Parsing is {parse / serial:.0%} of the serial work, writing (HDF5 shard + fsyncs + Parquet part) "
        f"{commit / serial:.0%}.",
    ]
    if e2e[None] > e2e[1]:
        rows[-1] += (
            f" Here the default ({os.cpu_count()} spawned parser processes) is slower than parsing in the "
            "ingesting process: each worker's start-up (interpreter + numpy/h5py/pyarrow imports) comes "
            "before its first result, and the workers share the cores with the process that stages and "
            "commits. Suggestion: default to `cpu_count() - 1` workers and parse in-process below a few "
            "dozen files."
        )
    return rows, tmp / "commit-0"


# -- 2. queries over a synthetic 100,000-clip index ------------------------------------------


def synthetic_index(real: Catalog, root: Path) -> Catalog:
    """N_SYNTH rows cloned from the real ones: new ids and digests, varied tags, half derived."""
    base = real.table().to_pylist()
    rng = random.Random(7)
    start = datetime(2026, 1, 1, tzinfo=UTC)
    cat = Catalog.create(root)
    per_part = N_SYNTH // N_PARTS
    for part in range(N_PARTS):
        batch = f"20260101T{part:06d}-synth{part:03d}"
        rows = []
        for i in range(part * per_part, (part + 1) * per_part):
            row = {c: base[i % len(base)].get(c) for c in COLUMNS}
            digest = hashlib.sha256(f"synthetic {i}".encode()).hexdigest()
            tags = [t for t in row["tags"] if not t.startswith(("style:", "kind:"))]
            tags += [
                f"style:{rng.choice(STYLES)}",
                f"actor:a{rng.randrange(40):02d}",
                f"session:s{rng.randrange(300):03d}",
            ]
            row |= {
                "clip_id": "c" + digest[:16],
                "digest": digest,
                "shard": f"shard-{batch}.h5",
                "batch": batch,
                "ingested_at": start + timedelta(seconds=i),
            }
            if i % 2:
                recipe = rng.choice(RECIPES)
                parent = base[rng.randrange(len(base))]
                tags += ["kind:derived", f"recipe:{recipe}"]
                derived = {
                    "kind": "derived",
                    "recipe": recipe,
                    "source": None,
                    "parents": [
                        {"role": role, "pair": 0, "clip_id": parent["clip_id"], "digest": parent["digest"]}
                        for role in ("a", "a_prime", "b")
                    ],
                    "params": '{"w_a": 8, "w_b": 8, "mu": 0.1}',
                    "created_at": row["ingested_at"],
                    "derivation_key": hashlib.sha256(f"key {i}".encode()).hexdigest(),
                    "engine_version": "0.1.0",
                    "mana_version": "0.1.0",
                    "flow_run_name": f"nightly-{i // 5000:03d}",
                }
                row |= {k: v for k, v in derived.items() if k in COLUMNS}  # the schema evolves
                if "contacts" in COLUMNS:
                    row["contacts"] = rng.randrange(2, 12)
                # float quality metrics (whichever the schema has): random but plausible values
                row |= {
                    c: rng.random()
                    for c in COLUMNS
                    if INDEX_SCHEMA.field(c).type == pa.float64() and row[c] is None and c not in ("fps", "duration")
                }
            else:
                tags.append("kind:captured")
            row["tags"] = sorted(tags)
            rows.append(row)
        pq.write_table(pa.Table.from_pylist(rows, schema=INDEX_SCHEMA), cat.index_dir / f"part-{batch}.parquet")
    return Catalog(root)


def bench_queries(real: Catalog, tmp: Path, repeats: int) -> tuple[list[str], list[str]]:
    root = tmp / "synthetic"
    t0 = time.perf_counter()
    synthetic_index(real, root)
    build_s = time.perf_counter() - t0
    mib = sum(p.stat().st_size for p in (root / "index").glob("part-*.parquet")) / 2**20

    content = "content:walk"
    cases = [
        (f"`query(tags_all=['{content}', 'style:elderly'])`", lambda c: query(c, tags_all=[content, "style:elderly"])),
        (f"`query(kind='derived', recipe='{RECIPES[0]}')`", lambda c: query(c, kind="derived", recipe=RECIPES[0])),
        ("`sql(...)` aggregate (below)", lambda c: sql(c, SQL)),
    ]
    rows = [
        f"Synthetic index: {N_SYNTH:,} rows in {N_PARTS} parts ({mib:.1f} MiB of Parquet, built in {build_s:.1f} s). "
        f"Median of {repeats} runs after one warm-up. Target: < {TARGET_MS:.0f} ms each.",
        "",
        "| query | rows out | cold ms, median (min) — new `Catalog` | warm ms, median (min) — index cached |",
        "|---|---:|---:|---:|",
    ]
    misses = []

    # the cold path's own costs, for the notes
    table_ms, _ = median_ms(lambda: Catalog(root).table(), repeats)
    for name, fn in cases:
        fn(Catalog(root))  # warm-up: imports, DuckDB start-up, page cache
        cold, cold_min, out = timed_ms(lambda fn=fn: fn(Catalog(root)), repeats)
        warm_cat = Catalog(root)
        warm_cat.table()
        warm, warm_min, _ = timed_ms(lambda fn=fn, c=warm_cat: fn(c), repeats)
        rows.append(f"| {name} | {len(out):,} | {cold:.1f} ({cold_min:.1f}) | {warm:.1f} ({warm_min:.1f}) |")
        for label, ms in (("cold", cold), ("warm", warm)):
            if ms >= TARGET_MS:
                misses.append(f"{name} {label}: {ms:.0f} ms")
    sql_out = sql(Catalog(root), SQL)
    parts = sorted((root / "index").glob("part-*.parquet"))
    read_ms, _ = median_ms(lambda: pa.concat_tables([pq.read_table(p, schema=INDEX_SCHEMA) for p in parts]), repeats)
    # the proposal in the notes: one uncompressed Arrow IPC snapshot of the deduped index, mmapped
    snapshot = tmp / "index-snapshot.arrow"
    feather.write_feather(Catalog(root).table(), snapshot, compression="uncompressed")
    snap_ms, _ = median_ms(lambda: feather.read_table(snapshot, memory_map=True), repeats)
    snap_query_ms, _ = median_ms(
        lambda: select(feather.read_table(snapshot, memory_map=True), tags_all=[content, "style:elderly"]).to_pandas(),
        repeats,
    )
    notes = [
        "",
        f"SQL: `{SQL}` → {len(sql_out)} groups.",
        f"Cold path: `Catalog(path).table()` alone takes {table_ms:.1f} ms; reading and decoding the "
        f"{N_PARTS} Parquet parts (all {len(INDEX_SCHEMA)} columns) alone, {read_ms:.1f} ms. "
        f"The same table from one uncompressed Arrow IPC file, memory-mapped "
        f"({snapshot.stat().st_size / 2**20:.0f} MiB), loads in {snap_ms:.1f} ms; the two-tag query on it, "
        f"cold, takes {snap_query_ms:.1f} ms.",
    ]
    row_ms, _ = median_ms(lambda: warm_cat.row(warm_cat.table().column("clip_id")[N_SYNTH // 2].as_py()), repeats)
    notes.append(
        f"`Catalog.row(clip_id)` on this index (warm): {row_ms:.2f} ms per lookup (`read_motion` does one per call)."
    )
    if misses:
        notes.append("Missed the target: " + "; ".join(misses) + ".")
        notes.append(
            "Why: a cold query first decodes every column of every row from Parquet (the floor on this "
            "machine, whatever the read call: `read_table` per part, one multi-file `read_table`, a dataset, "
            "`pre_buffer` — all within ~10% of each other); the filters themselves are a few ms. Compacting "
            "the 10 parts into one saves only ~25% (measured apart: ~90 vs ~118 ms): the cost is per row. "
            "Suggested fix (not made): let `Catalog.table()` "
            "keep a snapshot of the deduplicated index as an Arrow IPC file in `CAT/cache/`, named by a hash "
            "of the sorted part names (parts are immutable, so the name is an exact key), memory-mapped when "
            "present, written best-effort (temp + rename) by the first reader that misses it, never by "
            "`commit()`, older snapshots deleted. Uncompressed costs ~0.7 KiB per row on disk; LZ4 would "
            "cost ~3x less disk for a ~20-30 ms load, still within the target."
        )
    else:
        notes.append(f"All under the {TARGET_MS:.0f} ms target, cold and warm.")
    return rows + notes, misses


# -- 3. reading clips -------------------------------------------------------------------------


def bench_reads(tmp: Path, repeats: int) -> list[str]:
    paths = scan([DEV])
    rx = label_regex(None)
    motions = [(p, read_bvh(p)) for p in paths]
    cat = Catalog.create(tmp / "reads")
    rng = np.random.default_rng(3)
    copies = 6
    for k in range(copies):
        staged = []
        for p, m in motions:
            ch = m.channels + rng.normal(0, 1e-3, size=m.channels.shape) if k else m.channels
            staged.append(stage(p, Motion(m.skeleton, ch, m.frame_time, m.name), label_tags(p.stem, rx), {}))
        for i in range(0, len(staged), BATCH):
            cat.commit(staged[i : i + BATCH])
    ids = sorted(cat.ids())
    shards = len(list(cat.shards.glob("shard-*.h5")))
    pick = random.Random(11)
    reader = Catalog(cat.root)
    reader.table()  # index loaded once, as a long-lived reader would
    lookup = {r["clip_id"]: r for r in reader.table().select(["clip_id", "shard", "skeleton_id"]).to_pylist()}

    def direct(cid: str) -> Motion:  # the same read without the index lookup: shard open + datasets
        r = lookup[cid]
        with h5py.File(reader.shards / r["shard"], "r") as f:
            g = f["clips"][cid]
            return reader._motion_from_group(reader.clip_skeleton(r["skeleton_id"], g), g)

    per_clip, raw = [], []
    for _ in range(repeats):  # interleaved, same picks, so both see the same machine load
        chosen = [pick.choice(ids) for _ in range(N_READS)]
        t0 = time.perf_counter()
        via_index = [reader.read_motion(cid).n_frames for cid in chosen]
        t1 = time.perf_counter()
        direct_frames = [direct(cid).n_frames for cid in chosen]
        t2 = time.perf_counter()
        assert via_index == direct_frames
        per_clip.append((t1 - t0) * 1e3 / N_READS)
        raw.append((t2 - t1) * 1e3 / N_READS)
    raw_ms = statistics.median(raw)
    return [
        "",
        f"Reads: {len(ids):,} clips ({len(paths)} files x {copies}, perturbed) in {shards} shards; "
        f"{N_READS:,} random picks (with repetition) per run, median of {repeats} runs.",
        "",
        "| read | ms per clip |",
        "|---|---:|",
        f"| `Catalog.read_motion(clip_id)` | {statistics.median(per_clip):.2f} |",
        f"| of which HDF5 open + read + skeleton (no index lookup) | {raw_ms:.2f} |",
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=11)
    parser.add_argument("--write", action="store_true", help=f"update the section in {RESULTS}")
    args = parser.parse_args()
    if not DEV.is_dir():
        sys.exit(f"{DEV}: the developer data set is not there")
    cpu, cores = machine()
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="mana-bench-catalog-") as tmp:
        tmp = Path(tmp)
        ingest_rows, real_root = bench_ingest(tmp, max(3, args.repeats // 2))
        query_rows, _ = bench_queries(Catalog(real_root), tmp, args.repeats)
        read_rows = bench_reads(tmp, max(3, args.repeats // 2))
    import duckdb

    text = "\n".join(
        [
            f"{datetime.now(UTC):%Y-%m-%d %H:%M} UTC, {cpu}, {cores} cores, Python {platform.python_version()}, "
            f"pyarrow {pa.__version__}, h5py {h5py.__version__}, DuckDB {duckdb.__version__}, "
            f"numpy {np.__version__}; catalog in a temporary directory on the local disk. "
            f"1-minute load average {load0:.1f} at the start, {os.getloadavg()[0]:.1f} at the end "
            "(a shared VM: other jobs ran meanwhile, so single timings vary by up to ~2x).",
            "",
            *ingest_rows,
            "",
            *query_rows,
            *read_rows,
        ]
    )
    publish(HEADING, text, args.write)


if __name__ == "__main__":
    main()
