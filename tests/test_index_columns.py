"""The index's columns as files carry them: field descriptions and units in every committed
part, ``source`` resolved, and the ``warnings`` column (old parts read with nulls there)."""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys

import h5py
import pyarrow.parquet as pq

from catalog import Catalog
from catalog.fsck import fsck
from catalog.ingest import ingest
from catalog.integrity import PART_DIGEST_ATTR
from catalog.schema import INDEX_SCHEMA
from tests.catalogs import BANDAI
from tests.subprocs import child_env


def test_every_committed_column_says_what_it_holds(tmp_path):
    cat = Catalog.create(tmp_path / "cat")
    shutil.copy(BANDAI / "dataset-2_run_normal_001.bvh", tmp_path)
    assert ingest(cat, [tmp_path / "dataset-2_run_normal_001.bvh"], workers=1).ok
    (part,) = cat.records.parts()
    schema = pq.read_schema(part)
    assert schema.names == INDEX_SCHEMA.names
    for f in schema:
        meta = f.metadata or {}
        assert meta.get(b"description"), f.name
    units = {f.name: (f.metadata or {}).get(b"unit") for f in schema}
    assert units["duration"] == b"s" and units["frame_time"] == b"s" and units["fps"] == b"Hz"
    assert units["cleanup_max_joint_change"] == b"deg" and units["foot_slide_after"] == b"file/frame"
    assert units["clip_id"] is None  # a column without a unit carries none
    assert b"content id" in schema.field("clip_id").metadata[b"description"]


def test_source_has_dot_dot_resolved(tmp_path):
    cat = Catalog.create(tmp_path / "cat")
    (tmp_path / "takes" / "deep").mkdir(parents=True)
    shutil.copy(BANDAI / "dataset-2_run_normal_001.bvh", tmp_path / "takes")
    given = tmp_path / "takes" / "deep" / ".." / "dataset-2_run_normal_001.bvh"
    assert ".." in str(given)
    report = ingest(cat, [given], workers=1)
    assert report.ok and len(report.added) == 1
    (row,) = cat.table().to_pylist()
    assert row["source"] == str((tmp_path / "takes" / "dataset-2_run_normal_001.bvh").resolve())
    assert ".." not in row["source"].split(os.sep)
    # The same file through its plain path is the same source: nothing new, nothing "replaced".
    again = ingest(cat, [tmp_path / "takes"], workers=1)
    assert again.ok and again.added == [] and cat.table().num_rows == 1


def test_source_resolved_through_the_cli_from_a_relative_dot_dot(tmp_path):
    (tmp_path / "work").mkdir()
    (tmp_path / "takes").mkdir()
    shutil.copy(BANDAI / "dataset-2_walk_normal_001.bvh", tmp_path / "takes")
    env = child_env()
    run = lambda *a: subprocess.run(  # noqa: E731
        [sys.executable, "-m", "mana.cli", *a], cwd=tmp_path / "work", env=env, capture_output=True, text=True
    )
    assert run("init", "--catalog", "../cat").returncode == 0
    r = run("ingest", "../takes/dataset-2_walk_normal_001.bvh", "--catalog", "../cat")
    assert r.returncode == 0, r.stderr
    (row,) = Catalog(tmp_path / "cat").table().to_pylist()
    assert row["source"] == str((tmp_path / "takes" / "dataset-2_walk_normal_001.bvh").resolve())


def test_a_part_from_before_the_warnings_column_still_reads(tmp_path):
    cat = Catalog.create(tmp_path / "cat")
    shutil.copy(BANDAI / "dataset-2_run_normal_001.bvh", tmp_path)
    assert ingest(cat, [tmp_path / "dataset-2_run_normal_001.bvh"], workers=1).ok
    (part,) = cat.records.parts()
    # The part as a mana from before wrote it: no ``warnings`` column, its digest on its shard.
    old = pq.read_table(part).drop_columns(["warnings"])
    pq.write_table(old, part)
    batch = part.name[len("part-") : -len(".parquet")]
    with h5py.File(cat.shards / f"shard-{batch}.h5", "a") as f:
        f.attrs[PART_DIGEST_ATTR] = hashlib.sha256(part.read_bytes()).hexdigest()
    assert "warnings" not in pq.read_schema(part).names
    fresh = Catalog(cat.root)
    table = fresh.table()
    assert fresh.skipped == {} and table.num_rows == 1
    assert table.column("warnings").to_pylist() == [None] and table.schema.equals(INDEX_SCHEMA)
    assert fsck(Catalog(cat.root)).problems == []
