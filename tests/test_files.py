"""The catalog's files read by the tools people already use, without mana: plain h5py on the
shards, plain json on the skeleton files, DuckDB and pyarrow on the index; readable names in
rows, exports and tables; an fps a person would write; typo hints from `mana query`.

(DuckDB's glob over the index after a real SIGKILL of a writer is in test_catalog_crash.py.)
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import duckdb
import h5py
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from cli_json import json_rows

from catalog.atomic import file_sha256
from catalog.derived import DerivedClip, Parent, add_derived
from catalog.describe import nominal_fps
from catalog.export import export, safe_stem
from catalog.fsck import fsck
from catalog.ingest import stage
from catalog.integrity import PART_DIGEST_ATTR
from catalog.schema import INDEX_SCHEMA
from catalog.store import Catalog
from engine.motion import Motion, Skeleton

ROOT = Path(__file__).resolve().parents[1]
BANDAI = ROOT / "data_samples" / "bandai"
HOSTILE = "-rf ..;$(touch x) [b]ünï|name"  # a file stem a shell, a path, a flag parser or rich would choke on
WIDE = {**os.environ, "COLUMNS": "400"}  # rich tables at full width: names not cut


def _mana(*args, env=None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "mana.cli", *map(str, args)], capture_output=True, text=True, timeout=300, env=env
    )


def _bvh_header(path: Path) -> tuple[list[str], list[str], float, list[float]]:
    """Read a BVH file's joints, its columns as `<joint>.<channel>`, its frame time and first
    frame row, independently of mana (a few lines of text parsing)."""
    lines = path.read_text().splitlines()
    joints, columns = [], []
    for i, line in enumerate(lines):
        w = line.split()
        if w and w[0] in ("ROOT", "JOINT"):
            joints.append(" ".join(w[1:]))
        elif w and w[0] == "CHANNELS":
            columns += [f"{joints[-1]}.{c}" for c in w[2:]]
        elif w[:2] == ["Frame", "Time:"]:
            return joints, columns, float(w[2]), [float(x) for x in lines[i + 1].split()]
    raise AssertionError(f"{path}: no Frame Time")


@pytest.fixture(scope="module")
def cat(tmp_path_factory) -> Catalog:
    """The 22 Bandai samples and a copy under a hostile name, ingested by the CLI; a derived
    clip of run_normal_001 (recipe style-test) and a layered one on it (rhythm-test)."""
    base = tmp_path_factory.mktemp("files")
    src = base / "src"
    src.mkdir()
    for f in BANDAI.glob("*.bvh"):
        shutil.copy(f, src / f.name)
    hostile = (src / "dataset-2_run_normal_001.bvh").read_text().replace("0.0333333", "0.0333334", 1)
    (src / f"{HOSTILE}.bvh").write_text(hostile)  # another frame time: another clip
    p = _mana("ingest", src, "--catalog", base / "cat")
    assert p.returncode == 0, p.stderr
    c = Catalog(base / "cat")
    rows = {r["name"]: r for r in c.table().to_pylist()}
    b, a, ap = (rows[f"dataset-2_{x}_001"] for x in ("run_normal", "walk_normal", "walk_elderly"))
    parents = [Parent("a", a["clip_id"], a["digest"]), Parent("a_prime", ap["clip_id"], ap["digest"])]
    m = c.read_motion(b["clip_id"])
    first = add_derived(
        c,
        [
            DerivedClip(
                motion=Motion(m.skeleton, m.channels * 0.5, m.frame_time, m.name),
                parents=[*parents, Parent("b", b["clip_id"], b["digest"])],
                recipe="style-test",
                params={},
                b_tags=b["tags"],
                set_tags=["style:test"],
                b_name=b["name"],
            )
        ],
    )[0]
    m2 = c.read_motion(first["clip_id"])
    add_derived(
        c,
        [
            DerivedClip(
                motion=Motion(m2.skeleton, m2.channels[::2], m2.frame_time, m2.name),
                parents=[*parents, Parent("b", first["clip_id"], first["digest"])],
                recipe="rhythm-test",
                params={},
                b_tags=first["tags"],
                b_name=first["name"],
            )
        ],
    )
    return c


def _index(cat: Catalog) -> list[dict]:
    """Every index row, read with pyarrow alone."""
    return pa.concat_tables([pq.read_table(p) for p in sorted((cat.root / "index").glob("part-*.parquet"))]).to_pylist()


# -- shards and skeleton files with h5py and json alone ----------------------------------------


def test_a_clip_can_be_interpreted_with_plain_h5py(cat):
    rows = {r["name"]: r for r in _index(cat)}
    checked = 0
    for name, row in rows.items():
        with h5py.File(cat.root / "shards" / row["shard"], "r") as f:
            g = f["clips"][row["clip_id"]]
            d = g["channels"]
            a = dict(d.attrs)
            keys = ("channel_names", "units", "joint_names", "rotation_order")
            names, units, joints, orders = (list(a[k]) for k in keys)
            assert len(names) == len(units) == d.shape[1] == row["channels"]
            assert len(joints) == len(orders) == g["offsets"].shape[0] == row["joints"]
            assert d.shape[0] == row["frames"]
            assert abs(a["fps"] * a["frame_time"] - 1) < 1e-4 and a["fps"] == row["fps"]
            assert a["frame_time"] == g.attrs["frame_time"] == row["frame_time"]
            assert a["up_axis"] == "Y" and g.attrs["name"] == name
            for column, unit in zip(names, units, strict=True):
                assert unit == ("deg" if column.endswith("rotation") else "file")
            for joint, order in zip(joints, orders, strict=True):  # "ZXY": the joint's rotation columns, in order
                mine = [c.split(".")[-1] for c in names if c.rsplit(".", 1)[0] == joint]
                assert order == "".join(c[0] for c in mine if c.endswith("rotation"))
            parents = g["offsets"].attrs["parents"]
            assert list(g["offsets"].attrs["joint_names"]) == joints and parents[0] == -1
            assert all(0 <= p < j for j, p in enumerate(parents) if j)
            ends = g["end_offsets"].attrs["parents"]
            assert len(ends) == g["end_offsets"].shape[0] and all(0 <= p < len(joints) for p in ends)
            if row["kind"] == "captured":  # the columns are the file's, named as the file names them
                file_joints, columns, frame_time, first = _bvh_header(Path(row["source"]))
                assert joints == file_joints and names == columns and a["frame_time"] == frame_time
                assert np.array_equal(d[0], first)
                checked += 1
        skeleton = json.loads((cat.root / "skeletons" / f"{row['skeleton_id']}.json").read_text())
        assert set(skeleton) == {"names", "parents", "channels", "end_parents"}
        assert skeleton["names"] == joints and skeleton["parents"] == list(parents)
        assert [f"{j}.{c}" for j, cs in zip(skeleton["names"], skeleton["channels"], strict=True) for c in cs] == names
        assert skeleton["end_parents"] == list(ends)
    assert checked == 23 and len(rows) == 25


def test_derived_shard_name_is_the_derived_name(cat):
    rows = [r for r in _index(cat) if r["kind"] == "derived"]
    assert sorted(r["name"] for r in rows) == [
        "dataset-2_run_normal_001 -> style-test",
        "dataset-2_run_normal_001 -> style-test -> rhythm-test",
    ]
    for r in rows:
        with h5py.File(cat.root / "shards" / r["shard"], "r") as f:
            assert f["clips"][r["clip_id"]].attrs["name"] == r["name"]


def test_a_skeleton_of_the_largest_size_gets_its_attributes(tmp_path):
    """1000 joints of 6 channels (the reader's limit): 6000 channel names, beyond what an HDF5
    attribute of the earliest file format holds."""
    n = 1000
    sk = Skeleton(
        names=tuple(f"joint_{j:04d}" for j in range(n)),
        parents=np.arange(-1, n - 1),
        offsets=np.ones((n, 3)),
        channels=((*[f"{x}position" for x in "XYZ"], *[f"{x}rotation" for x in "ZXY"]),) * n,
    )
    m = Motion(sk, np.zeros((2, 6 * n)), 1 / 60, "big")
    c = Catalog.create(tmp_path / "cat")
    [row] = c.commit([stage(tmp_path / "big.bvh", m, [], {})])
    with h5py.File(c.shards / row["shard"], "r") as f:
        a = f["clips"][row["clip_id"]]["channels"].attrs
        assert len(a["channel_names"]) == 6000 and a["channel_names"][-1] == "joint_0999.Yrotation"
        assert set(a["rotation_order"]) == {"ZXY"} and a["fps"] == 60


# -- fps and frame time ---------------------------------------------------------------------


def test_fps_is_what_a_person_writes_and_frame_time_is_exact(cat):
    statement = "SELECT name, fps, frame_time FROM clips WHERE fps = 30"
    p = _mana("sql", "--catalog", cat.root, statement, "--format", "json")
    assert p.returncode == 0, p.stderr
    found = json_rows(p.stdout)
    names = {r["name"] for r in found}
    assert {f.stem for f in BANDAI.glob("*.bvh")} <= names and len(found) == 25  # and the hostile copy, and B's
    assert {r["frame_time"] for r in found} == {0.0333333, 0.0333334}
    assert nominal_fps(0.0083333) == 120 and nominal_fps(1 / 29.97) == 29.97 and nominal_fps(0.04) == 25
    assert nominal_fps(1001 / 24000) == 23.976 and nominal_fps(0.0123) == 81.301  # no rate near: 3 decimals


# -- names ------------------------------------------------------------------------------------


def test_exports_are_named_by_clip_name_and_safe(cat, tmp_path):
    rows = {r["name"]: r for r in _index(cat)}
    picks = [rows[HOSTILE], rows["dataset-2_run_normal_001 -> style-test"], rows["dataset-2_walk_normal_001"]]
    p = _mana("export", "--catalog", cat.root, *[r["clip_id"] for r in picks], "-o", tmp_path / "out")
    assert p.returncode == 0, p.stderr
    got = sorted(os.listdir(tmp_path / "out"))
    assert got == sorted(
        [
            f"rf_.._touch_x_b_n_name__{picks[0]['clip_id']}.bvh",
            f"dataset-2_run_normal_001--style-test__{picks[1]['clip_id']}.bvh",
            f"dataset-2_walk_normal_001__{picks[2]['clip_id']}.bvh",
        ]
    )
    assert all(re.fullmatch(r"[A-Za-z0-9_][A-Za-z0-9._-]*__c[0-9a-f]{16}\.bvh", n) for n in got)
    for name in ["../../etc/passwd", "..", "-", "日本", "x" * 400, "a\nb\x00c"]:
        stem = safe_stem(name)
        assert re.fullmatch(r"[A-Za-z0-9_][A-Za-z0-9._-]*", stem) and len(stem) <= 120 and stem not in (".", "..")
    # in-process export writes the same names
    again = export(cat, [picks[1]["clip_id"]], tmp_path / "again")
    assert [w.name for w in again] == [f"dataset-2_run_normal_001--style-test__{picks[1]['clip_id']}.bvh"]


def test_tables_show_names_first(cat):
    rows = {r["name"]: r for r in _index(cat)}
    layered = rows["dataset-2_run_normal_001 -> style-test -> rhythm-test"]
    p = _mana("query", "--catalog", cat.root, "--tag", "content:run", "--tag", "style:normal", env=WIDE)
    assert p.returncode == 0, p.stderr
    header = next(ln for ln in p.stdout.splitlines() if "clip_id" in ln)
    assert re.match(r"\W*name\W+clip_id\W", header)
    assert "dataset-2_run_normal_001 " in p.stdout and rows["dataset-2_run_normal_001"]["clip_id"] in p.stdout
    p = _mana("show", "--catalog", cat.root, layered["clip_id"], env=WIDE)
    assert p.returncode == 0, p.stderr
    # Off a terminal the table is plain: the title, the headings, then a line per field.
    fields = [ln.split()[0] for ln in p.stdout.splitlines()[2:]]
    assert fields[0] == "name" and layered["name"] in p.stdout
    p = _mana("show", "--catalog", cat.root, rows[HOSTILE]["clip_id"], env=WIDE)
    assert p.returncode == 0 and p.stdout.splitlines()[0].strip() == f"{HOSTILE}  {rows[HOSTILE]['clip_id']}"
    assert re.search(r"^name +" + re.escape(HOSTILE) + "$", p.stdout, re.M)
    p = _mana("lineage", "--catalog", cat.root, layered["clip_id"], env=WIDE)
    assert p.returncode == 0, p.stderr
    assert p.stdout.splitlines()[0].startswith(layered["name"] + "  " + layered["clip_id"])
    assert re.search(r"\[b\] dataset-2_run_normal_001 -> style-test  c[0-9a-f]{16}  recipe style-test", p.stdout)
    assert re.search(r"\[b\] dataset-2_run_normal_001  c[0-9a-f]{16}  /", p.stdout)
    tree = json.loads(_mana("lineage", "--catalog", cat.root, layered["clip_id"], "--format", "json").stdout)
    assert tree["name"] == layered["name"]


def test_parts_from_before_names_still_read(cat, tmp_path):
    """A catalog a mana from before names wrote: its part lacks `name` and `frame_time`, its
    commit record is that part's digest. It reads with nulls, fsck finds nothing wrong, export
    falls back to the source's stem, and DuckDB reads old and new parts by name."""
    old = tmp_path / "old"
    shutil.copytree(cat.root, old, ignore=shutil.ignore_patterns("cache"))
    parts = sorted((old / "index").glob("part-*.parquet"))
    part = next(p for p in parts if pq.read_table(p).column("kind")[0].as_py() == "captured")
    t = pq.read_table(part).drop_columns(["name", "frame_time"])
    pq.write_table(t.replace_schema_metadata(INDEX_SCHEMA.metadata), part)
    batch = part.name[len("part-") : -len(".parquet")]
    with h5py.File(old / "shards" / f"shard-{batch}.h5", "r+") as f:  # what that mana recorded
        f.attrs[PART_DIGEST_ATTR] = file_sha256(part)
    c = Catalog(old)
    table = c.table()
    assert not c.skipped and table.num_rows == 25 and table.schema.equals(INDEX_SCHEMA)
    assert table.column("name").null_count == t.num_rows
    report = fsck(Catalog(old))
    assert report.clean, report.problems
    row = next(r for r in table.to_pylist() if r["name"] is None and r["source"].endswith("_run_normal_001.bvh"))
    written = export(c, [row["clip_id"]], tmp_path / "x")
    assert written[0].name == f"{Path(row['source']).stem}__{row['clip_id']}.bvh"
    con = duckdb.connect()
    glob = f"read_parquet('{old}/index/*.parquet', union_by_name = true)"
    n, named = con.execute(f"SELECT count(*), count(name) FROM {glob}").fetchone()
    con.close()
    assert (n, named) == (25, 25 - t.num_rows)
    p = _mana("query", "--catalog", old, "--kind", "captured", "--format", "json")
    assert p.returncode == 0 and len(json_rows(p.stdout)) == 23


def test_the_index_folder_reads_as_a_dataset_and_legacy_records_still_count(cat, tmp_path):
    """`pd.read_parquet("CAT/index")` reads the parts alone (the commit records file starts with
    "_", which dataset readers skip); a catalog whose records a mana from before wrote as
    `index/records.sha256` is still checked against them."""
    import pandas as pd

    df = pd.read_parquet(cat.root / "index")
    assert sorted(df["clip_id"]) == sorted(r["clip_id"] for r in _index(cat))
    old = tmp_path / "legacy"
    shutil.copytree(cat.root, old, ignore=shutil.ignore_patterns("cache"))
    (old / "index" / "_records.sha256").unlink()  # from before records: none anywhere
    for shard in (old / "shards").glob("shard-*.h5"):
        with h5py.File(shard, "r+") as f:
            del f.attrs[PART_DIGEST_ATTR]
    c = Catalog(old)
    row = c.row(next(r["clip_id"] for r in _index(cat) if r["name"] == "dataset-2_walk_normal_001"))
    m = c.read_motion(row["clip_id"])
    b = Parent("b", row["clip_id"], row["digest"])
    item = DerivedClip(Motion(m.skeleton, m.channels * 0.25, m.frame_time), [b], "style-more", {}, row["tags"])
    add_derived(c, [item])  # this commit adopts the 3 parts there: their digests in the records file
    records = (old / "index" / "_records.sha256").read_text().splitlines()
    assert len(records) == 3
    (old / "index" / "_records.sha256").rename(old / "index" / "records.sha256")  # as a mana from before named it
    again = Catalog(old)
    assert again.table().num_rows == 26 and again.skipped == {}
    assert fsck(Catalog(old)).clean
    part = sorted((old / "index").glob("part-*.parquet"))[0]
    pq.write_table(pq.read_table(part), part, compression="none")  # the same rows, not the recorded bytes
    changed = Catalog(old)
    assert changed.table().num_rows < 26 and "does not match its commit record" in changed.skipped[part.name]


# -- typos ------------------------------------------------------------------------------------


def test_a_tag_or_recipe_nobody_has_gets_a_hint(cat):
    p = _mana("query", "--catalog", cat.root, "--tag", "style:elderely", "--format", "json")
    assert p.returncode == 1 and json_rows(p.stdout) == []
    assert p.stderr.strip().splitlines() == [
        "mana query: no clip has tag 'style:elderely'; did you mean 'style:elderly', 'style:normal'?"
    ]
    # the ids a pipe gives `mana export -`: the same hint and status, not a quiet empty answer
    ids = _mana("query", "--catalog", cat.root, "--tag", "style:elderely", "--format", "ids")
    assert (ids.returncode, ids.stdout, ids.stderr) == (1, "", p.stderr)
    table = _mana("query", "--catalog", cat.root, "--tag", "style:elderely")
    assert table.returncode == 1 and table.stderr == p.stderr
    p = _mana("query", "--catalog", cat.root, "--recipe", "style-tset")
    assert p.returncode == 1 and "0 row(s)" in p.stdout
    assert "no clip was made by recipe 'style-tset'; did you mean 'style-test'" in p.stderr
    p = _mana("query", "--catalog", cat.root, "--tag", "zz:top", "--format", "csv")
    assert p.returncode == 1 and "no clip has tag 'zz:top'; none is close" in p.stderr
    assert p.stdout.startswith("clip_id,") and len(p.stdout.splitlines()) == 1
    # tags that exist but no clip has both: an answer, not a typo
    p = _mana("query", "--catalog", cat.root, "--tag", "content:run", "--tag", "content:walk", "--format", "json")
    assert p.returncode == 0 and json_rows(p.stdout) == [] and p.stderr == ""
    # one --any-tag misspelt, the others match: the answer stands, with the hint
    either = ["--any-tag", "style:elderly", "--any-tag", "style:nrmal"]
    p = _mana("query", "--catalog", cat.root, *either, "--format", "json")
    assert p.returncode == 0 and len(json_rows(p.stdout)) > 0
    assert "no clip has tag 'style:nrmal'; did you mean 'style:normal'" in p.stderr
    ids = _mana("query", "--catalog", cat.root, *either, "--format", "ids")
    assert ids.returncode == 0 and ids.stdout.split() == [r["clip_id"] for r in json_rows(p.stdout)]
    assert ids.stderr == p.stderr
