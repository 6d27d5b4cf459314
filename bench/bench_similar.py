"""How well and how fast `mana similar` finds neighbours (catalog/similar.py, engine/descriptor.py).

    .venv/bin/python bench/bench_similar.py            # quality on dataset-2 + speed on 100,000 clips
    .venv/bin/python bench/bench_similar.py --no-write # print only

Quality: every clip of the Bandai developer set (``../shared/data_samples_src/bandai_namco_dataset2``)
asks for its 5 nearest (itself left out) among the clips of its half; precision@5 is the share
of them with the query's content (``--by content``) or style (``--by style``). Halves are
bench/quality.py's (by take: even takes held out; of the single-take contents, wave-left-hand
and raise-up-left-hand held out). The descriptor's blocks and weights were chosen on "tune";
"held" is reported. Style is centred by the clips' content labels (their ``content:`` tags).

Speed: a synthetic index of N clips (random descriptors, N/20 content groups), ``Space.of``
once (the preparation a browser keeps), then queries by content and by style; then the whole
`mana similar` command on a catalog of that index, with its search space cached and without.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from quality import DATA, half_of  # noqa: E402

from catalog.schema import INDEX_SCHEMA  # noqa: E402
from catalog.similar import Space  # noqa: E402
from engine.bvh import read_bvh  # noqa: E402
from engine.descriptor import DESCRIPTOR_VERSION, LENGTH, describe, nearest, part_points  # noqa: E402


def labelled() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Descriptors (n, LENGTH) of dataset-2 and each clip's content, style and half."""
    paths = sorted(DATA.glob("dataset-2_*.bvh"))
    names = [p.stem[len("dataset-2_") :].rsplit("_", 2) for p in paths]
    takes: dict[str, set[int]] = {}
    for c, _, u in names:
        takes.setdefault(c, set()).add(int(u))
    x = np.stack([describe(read_bvh(p)) for p in paths])
    content = np.array([c for c, _, _ in names])
    style = np.array([s for _, s, _ in names])
    half = np.array([half_of(c, int(u), len(takes[c])) for c, _, u in names])
    return x, content, style, half


def precision_at(points: np.ndarray, labels: np.ndarray, k: int = 5) -> float:
    """Mean share of each point's k nearest others (itself left out) with its label."""
    hits = []
    for i in range(len(points)):
        order = nearest(points, points[i], k + 1)
        order = order[order != i][:k]
        hits.append(np.mean(labels[order] == labels[i]))
    return float(np.mean(hits))


def quality() -> list[tuple[str, str, int, float]]:
    x, content, style, half = labelled()
    rows = []
    for h in ("tune", "held"):
        m = half == h
        rows.append((h, "content", int(m.sum()), precision_at(part_points(x[m], "content"), content[m])))
        rows.append((h, "style", int(m.sum()), precision_at(part_points(x[m], "style", content[m]), style[m])))
        rows.append((h, "style, no labels", int(m.sum()), precision_at(part_points(x[m], "style"), style[m])))
    return rows


def synthetic(n: int, seed: int = 0) -> pa.Table:
    """A clips table of n rows with random descriptors (one skeleton, n/20 content tags)."""
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, LENGTH)).astype(np.float32)
    ids = [f"c{i:016x}" for i in range(n)]
    groups = rng.integers(0, max(1, n // 20), n)
    tags = pa.array([[f"content:g{g}", "kind:captured"] for g in groups], type=pa.list_(pa.string()))
    cols = {f.name: pa.nulls(n, f.type) for f in INDEX_SCHEMA}
    cols.update(
        clip_id=pa.array(ids), name=pa.array(ids), skeleton_id=pa.array(["s0"] * n), tags=tags,
        descriptor=pa.FixedSizeListArray.from_arrays(pa.array(x.ravel()), LENGTH),
        descriptor_version=pa.array([DESCRIPTOR_VERSION] * n),
        digest=pa.array([f"{i:064x}" for i in range(n)]), kind=pa.array(["captured"] * n),
        shard=pa.array(["shard-synthetic.h5"] * n), batch=pa.array(["synthetic"] * n),
        joints=pa.array([22] * n, pa.int32()), channels=pa.array([132] * n, pa.int32()),
        frames=pa.array([300] * n, pa.int32()), fps=pa.array([30.0] * n), duration=pa.array([10.0] * n),
        ingested_at=pa.array([0] * n, pa.timestamp("us", tz="UTC")),
    )
    return pa.table({name: cols[name] for name in INDEX_SCHEMA.names}).cast(INDEX_SCHEMA)


def synthetic_catalog(root: Path, n: int, parts: int = 10) -> list[str]:
    """A catalog at root whose index is ``synthetic(n)`` in ``parts`` parts (no shards: `mana
    similar` reads only the index), as a catalog from before commit records reads; its clip ids."""
    from catalog import Catalog

    cat = Catalog.create(root)
    table = synthetic(n)
    step = -(-n // parts)
    for k in range(parts):
        pq.write_table(table.slice(k * step, step), cat.index_dir / f"part-20260101T{k:06d}-synthetic.parquet")
    return table.column("clip_id").to_pylist()


def speed(n: int, queries: int) -> dict[str, float]:
    table = synthetic(n)
    t0 = time.perf_counter()
    space = Space.of(table, "s0")
    out = {"prepare_s": time.perf_counter() - t0}
    rng = np.random.default_rng(1)
    ids = table.column("clip_id").to_pylist()
    for by in ("content", "style"):
        times = []
        for i in rng.integers(0, n, queries):
            t = time.perf_counter()
            space.query(ids[i], 10, by)
            times.append(time.perf_counter() - t)
        out[f"{by}_ms_median"] = float(np.median(times) * 1e3)
        out[f"{by}_ms_max"] = float(np.max(times) * 1e3)
    return out


def command_wall(n: int, runs: int) -> dict[str, float]:
    """Seconds of the whole `mana similar CLIP -k 10` command (a new process) on a catalog of
    ``synthetic_catalog(n)``: medians with its search space cached ("hit") and without (the space
    removed before each run, so the command prepares and keeps it: "miss", what every query
    paid before the cache), the first run (it also writes the index snapshot), the floor
    (`python -c "import catalog.similar"`), and in one process the parts of a hit."""
    from catalog import Catalog

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "cat"
        ids = synthetic_catalog(root, n)
        clip = ids[n // 2]
        env = {**os.environ, "PYTHONPATH": str(ROOT)}

        def wall(*args: str) -> float:
            t = time.perf_counter()
            r = subprocess.run([sys.executable, *args], capture_output=True, text=True, env=env, timeout=900)
            if r.returncode:
                raise SystemExit(f"mana similar failed: {r.stderr.strip()}")
            return time.perf_counter() - t

        cmd = ("-m", "mana.cli", "similar", clip, "-c", str(root), "-k", "10", "--format", "ids")
        out = {"first_s": wall(*cmd)}
        out["hit_s"] = float(np.median([wall(*cmd) for _ in range(runs)]))
        misses = []
        for _ in range(runs):
            for p in (root / "cache").glob("space-*.arrow"):
                p.unlink()
            misses.append(wall(*cmd))
        out["miss_s"] = float(np.median(misses))
        out["import_s"] = float(np.median([wall("-c", "import catalog.similar") for _ in range(runs)]))
        t = time.perf_counter()
        cat = Catalog(root)
        cat.clips()
        out["clips_s"] = time.perf_counter() - t
        t = time.perf_counter()
        space = Space.cached(cat, "s0", "content")
        out["cached_s"] = time.perf_counter() - t
        t = time.perf_counter()
        space.query(clip, 10, "content")
        out["query_s"] = time.perf_counter() - t
        out["space_mib"] = sum(p.stat().st_size for p in (root / "cache").glob("space-*.arrow")) / 2**20
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--clips", type=int, default=100_000, help="synthetic index size for the speed test")
    p.add_argument("--queries", type=int, default=20)
    p.add_argument("--runs", type=int, default=3, help="whole `mana similar` commands timed per case")
    p.add_argument("--no-write", action="store_true")
    args = p.parse_args(argv)
    from machine import cpu_model, publish

    lines = []
    if DATA.is_dir():
        lines += ["| half | by | clips | precision@5 |", "|---|---|---|---|"]
        lines += [f"| {h} | {by} | {n} | {v:.3f} |" for h, by, n, v in quality()]
    else:
        lines.append(f"(no dataset-2 at {DATA}: quality not measured)")
    s = speed(args.clips, args.queries)
    lines += [
        "",
        f"Speed, {args.clips:,} synthetic clips of {LENGTH} float32 values: `Space.of` {s['prepare_s']:.2f} s once; "
        f"a query of 10 by content {s['content_ms_median']:.1f} ms median ({s['content_ms_max']:.1f} max), "
        f"by style {s['style_ms_median']:.1f} ms median ({s['style_ms_max']:.1f} max), {args.queries} queries each.",
    ]
    w = command_wall(args.clips, args.runs)
    lines += [
        "",
        f"The whole command, `mana similar CLIP -c CAT -k 10 --format ids` (a new process), on a catalog of those "
        f"{args.clips:,} clips (10 index parts, no shards: the command reads only the index), median of "
        f"{args.runs}: {w['hit_s']:.2f} s with its search space cached in `CAT/cache/` "
        f"({w['space_mib']:.0f} MiB, catalog/spacecache.py); {w['miss_s']:.2f} s without it (removed before each "
        f"run: the command prepares the space and keeps it, as every query prepared it before the cache); the "
        f"first run {w['first_s']:.2f} s (it writes the index snapshot too). Of a cached query, in one process: "
        f"`Catalog.clips()` {w['clips_s']:.2f} s (the index snapshot, checked), `Space.cached` "
        f"{w['cached_s']:.2f} s (the space read, its SHA-256 checked), the query {w['query_s'] * 1e3:.0f} ms; "
        f"starting Python with the modules it needs (`python -c \"import catalog.similar\"`) alone takes "
        f"{w['import_s']:.2f} s. Target ≤ 0.1 s a command: "
        + ("met." if w["hit_s"] <= 0.1 else "missed — the floor is the interpreter, its imports and the index, "
           "not the search: only a process that stays up (a browser's `Space`) answers in milliseconds."),
    ]
    head = (
        f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {cpu_model()}, {os.cpu_count()} cores (shared). "
        f"Command: `.venv/bin/python bench/bench_similar.py {' '.join(argv or sys.argv[1:])}`. Descriptor version "
        f"{DESCRIPTOR_VERSION}; precision@5 leave-self-out within each half (targets: content ≥ 0.9, style ≥ 0.7)."
    )
    publish("## Similar clips (bench/bench_similar.py, generated)", head + "\n\n" + "\n".join(lines), not args.no_write)
    return 0


if __name__ == "__main__":
    sys.exit(main())
