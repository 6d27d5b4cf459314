"""What checking the index costs a reader (run by hand): the merged snapshot of 100,000 rows
loaded with its SHA-256 check (``IndexSnapshots.read``) against the same file memory-mapped
unchecked and against decoding the rows from 10 Parquet parts; and ``Catalog.check_part`` (one
read for rows and digest, plus the shard's commit record) against a plain ``pq.read_table``.

    .venv/bin/python bench/bench_index_checks.py [--repeats 7]
"""

from __future__ import annotations

import argparse
import platform
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from catalog import Catalog
from catalog.ingest import ingest

ROOT = Path(__file__).resolve().parents[1]


def median_ms(f, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        f()
        times.append((time.perf_counter() - t0) * 1000)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp())
    try:
        cat = Catalog.create(tmp / "cat")
        ingest(cat, [ROOT / "data_samples" / "bandai"], workers=1)
        rows = cat.table()
        n = 100_000
        big = rows.take(pa.array(np.arange(n) % rows.num_rows))
        big = big.set_column(0, big.schema.field(0), pa.array([f"c{i:016x}" for i in range(n)]))
        key = ("part-synthetic.parquet",)
        cat.snapshots.write(key, big)
        (snap,) = cat.cache_dir.glob("index-*.arrow")
        assert cat.snapshots.read(key).num_rows == n

        def unchecked() -> pa.Table:
            with pa.memory_map(str(snap)) as source:
                return pa.ipc.open_file(source).read_all()

        for i in range(10):
            pq.write_table(big.slice(i * n // 10, n // 10), tmp / f"p{i}.parquet")
        checked = median_ms(lambda: cat.snapshots.read(key), args.repeats)
        raw = median_ms(unchecked, args.repeats)
        paths = [tmp / f"p{i}.parquet" for i in range(10)]
        parts = median_ms(lambda: pa.concat_tables([pq.read_table(p) for p in paths]), args.repeats)
        part = next(cat.index_dir.glob("part-*.parquet"))
        reader = Catalog(cat.root)
        check = median_ms(lambda: reader.check_part(part), 3 * args.repeats)
        plain = median_ms(lambda: pq.read_table(part), 3 * args.repeats)
        # what Catalog.table() adds before it serves a snapshot: each part's commit record
        # (the snapshot's binding) and the newest part's rows compared with the snapshot's
        bound = median_ms(lambda: reader._records_of([part]), 3 * args.repeats)
        print(f"machine: {platform.processor() or platform.machine()}, {platform.python_version()}")
        print(
            f"snapshot of {n} rows ({snap.stat().st_size / 2**20:.0f} MiB): checked load {checked:.1f} ms, "
            f"unchecked memory-mapped load {raw:.1f} ms, the same rows from 10 Parquet parts {parts:.1f} ms"
        )
        print(f"one part of {rows.num_rows} rows: check_part {check:.2f} ms, pq.read_table {plain:.2f} ms")
        print(f"a snapshot's binding: {bound:.2f} ms per part, plus one check_part of the newest part")
    finally:
        shutil.rmtree(tmp)


if __name__ == "__main__":
    main()
