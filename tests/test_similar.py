"""The motion descriptor (engine/descriptor.py), its column and records in the catalog, fsck's
checks of it, and `mana similar` on real clips, through the real CLI."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
from cli_json import versioned
from subprocs import child_env

from catalog import descriptors
from catalog.fsck import fsck
from catalog.identity import StagedClip
from catalog.ingest import stage
from catalog.similar import neighbours
from catalog.store import Catalog
from engine.bvh import read_bvh
from engine.descriptor import (
    CONTENT_LENGTH,
    DESCRIPTOR_VERSION,
    LENGTH,
    PARTS,
    ROOT_FEATURES,
    describe,
    nearest,
    part_points,
    velocity_shares,
)
from engine.motion import Motion
from tests.catalogs import BANDAI, sample_catalog

DATASET2 = BANDAI.parents[2] / "shared" / "data_samples_src" / "bandai_namco_dataset2"
LABELS = ["walk_normal_001", "walk_normal_002", "walk_elderly_001", "run_normal_001", "run_elderly_001",
          "wave-right-hand_normal_001", "raise-up-right-hand_normal_001", "walk-turn-left_normal_001"]  # fmt: skip


def mana(*args: str, stdin: str | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mana.cli", *args], capture_output=True, text=True,
                          env=child_env(), input=stdin, timeout=300)  # fmt: skip


def moved(m: Motion, yaw_deg: float, dx: float) -> Motion:
    """The clip turned about the vertical and moved on the ground (by the still joint_Root)."""
    ch = m.channels.copy()
    ch[:, 0] += dx  # joint_Root Xposition
    ch[:, 5] += yaw_deg  # joint_Root Yrotation
    return Motion(m.skeleton, ch, m.frame_time, m.name)


def scaled(m: Motion, s: float) -> Motion:
    """The same motion by a body s times the size: OFFSETs and position channels scaled."""
    sk = dataclasses.replace(m.skeleton, offsets=m.skeleton.offsets * s, end_offsets=m.skeleton.end_offsets * s)
    ch = m.channels.copy()
    for cols in sk.position_columns:
        ch[:, cols] *= s
    return Motion(sk, ch, m.frame_time, m.name)


def test_descriptor_ignores_heading_position_and_size():
    m = read_bvh(BANDAI / "dataset-2_walk_normal_001.bvh")
    d = describe(m)
    assert d.shape == (LENGTH,) and d.dtype == np.float32 and np.isfinite(d).all()
    turned = describe(moved(m, 90.0, 250.0))
    np.testing.assert_allclose(turned, d, rtol=1e-4, atol=1e-4)
    big = describe(scaled(m, 2.0))
    np.testing.assert_allclose(big[PARTS["content"]], d[PARTS["content"]], rtol=1e-4, atol=1e-4)
    other = describe(read_bvh(BANDAI / "dataset-2_run_normal_001.bvh"))
    assert np.abs(other[:CONTENT_LENGTH] - d[:CONTENT_LENGTH]).max() > 0.05  # a run is not a walk


def test_velocity_shares_say_which_point_moves_which_way_not_how_fast():
    t = np.arange(300) / 30.0
    x = np.zeros((300, 3, 3))
    x[:, 0, 0] = 0.1 * t  # point 0: sideways at 0.1 /s
    x[:, 1, 1] = 0.2 * t  # point 1: up at 0.2 /s; point 2 still
    want = np.array([[1.0, 0, 0], [0, 2.0, 0], [0, 0, 0]]) / np.sqrt(5.0)
    np.testing.assert_allclose(velocity_shares(x, 1 / 30.0), want, atol=1e-9)
    np.testing.assert_allclose(velocity_shares(3.0 * x, 1 / 30.0), want, atol=1e-9)  # vigour does not count
    np.testing.assert_allclose(velocity_shares(x[::4], 4 / 30.0), want, atol=1e-9)  # nor the frame rate
    assert not velocity_shares(np.ones((5, 2, 3)), 0.1).any() and velocity_shares(x[:1], 0.1).shape == (3, 3)


def test_heading_change_is_how_far_a_clip_turns():
    turn = CONTENT_LENGTH - ROOT_FEATURES + 3
    left = describe(read_bvh(BANDAI / "dataset-2_walk-turn-left_normal_001.bvh"))[turn]
    straight = describe(read_bvh(BANDAI / "dataset-2_walk_normal_001.bvh"))[turn]
    assert 1.3 < left < 2.2 and abs(straight) < 0.3  # rad: a left turn of ~100°, a straight walk


@pytest.fixture(scope="module")
def cat(tmp_path_factory) -> Catalog:
    return sample_catalog(tmp_path_factory.mktemp("similar"), LABELS)


def _ids(cat: Catalog) -> dict[str, str]:
    rows = cat.clips().select(["name", "clip_id"]).to_pylist()
    return {r["name"].removeprefix("dataset-2_"): r["clip_id"] for r in rows}


def test_ingest_stores_the_descriptor(cat):
    clips = cat.clips()
    x, sound = descriptors.matrix(clips)
    assert sound.all() and clips.schema.field("descriptor").type == pa.list_(pa.float32(), LENGTH)
    row = clips.filter(pa.compute.equal(clips.column("name"), "dataset-2_run_normal_001")).to_pylist()[0]
    want = describe(read_bvh(BANDAI / "dataset-2_run_normal_001.bvh"))
    np.testing.assert_array_equal(np.array(row["descriptor"], dtype=np.float32), want)
    assert row["descriptor_version"] == DESCRIPTOR_VERSION == "2"


def test_neighbours_by_content_and_style(cat):
    ids = _ids(cat)
    by_content = neighbours(cat, ids["walk_normal_001"], 2, "content")
    assert [n.clip_id for n in by_content][:1] == [ids["walk_normal_002"]]
    assert by_content[0].distance <= by_content[1].distance and by_content[0].distance > 0
    by_style = neighbours(cat, ids["run_elderly_001"], 1, "style")
    assert "style:elderly" in by_style[0].tags  # the other elderly clip, a walk
    assert ids["run_elderly_001"] not in [n.clip_id for n in neighbours(cat, ids["run_elderly_001"], 100)]
    only = neighbours(cat, ids["walk_normal_001"], 5, "content", ("content:run",))
    assert {n.clip_id for n in only} == {ids["run_normal_001"], ids["run_elderly_001"]}


def test_similar_cli_formats_and_pipe_to_export(cat, tmp_path):
    ids = _ids(cat)
    c = str(cat.root)
    out = mana("similar", ids["walk_normal_001"][:8], "-c", c, "-k", "3", "--format", "json")
    assert out.returncode == 0, out.stderr
    got = versioned(out.stdout)
    assert got["neighbours"][0]["clip_id"] == ids["walk_normal_002"] and len(got["neighbours"]) == 3
    table = mana("similar", ids["walk_normal_001"], "-c", c, "-k", "2")
    assert ids["walk_normal_002"] in table.stdout and "distance" in table.stdout
    listed = mana("similar", ids["walk_normal_001"], "-c", c, "-k", "2", "--format", "ids")
    assert listed.stdout.split() == [n["clip_id"] for n in got["neighbours"][:2]]
    exported = mana("export", "-", "-c", c, "-o", str(tmp_path / "out"), stdin=listed.stdout)
    assert exported.returncode == 0, exported.stderr
    assert len(list((tmp_path / "out").glob("*.bvh"))) == 2


@pytest.mark.parametrize(
    "args, says",
    [
        (["-k", "0"], "outside [1,"),
        (["-k", str(10**9)], "outside [1,"),
        (["--tag", "a\"b'c"], "is not KEY:VALUE"),
        (["--tag", "k:" + "x" * 10_000], "has every --tag"),
        (["--by", "mood"], "invalid choice"),
    ],
)
def test_similar_bad_input_is_one_line(cat, args, says):
    out = mana("similar", _ids(cat)["walk_normal_001"], "-c", str(cat.root), *args)
    assert out.returncode != 0 and says in out.stderr
    assert "Traceback" not in out.stderr and len(out.stderr.strip().splitlines()) == 1
    assert len(out.stderr) < 400


def test_similar_unknown_clip(cat):
    out = mana("similar", "cdoesnotexist", "-c", str(cat.root))
    assert out.returncode != 0 and "cdoesnotexist: no such clip" in out.stderr and "Traceback" not in out.stderr


def test_fsck_repairs_a_missing_descriptor_with_a_record_and_names_a_damaged_one(tmp_path):
    cat = Catalog.create(tmp_path / "cat")
    path = BANDAI / "dataset-2_walk_normal_001.bvh"
    walk = stage(path, read_bvh(path), ["content:walk"], {})
    path2 = BANDAI / "dataset-2_run_normal_001.bvh"
    run = stage(path2, read_bvh(path2), ["content:run"], {})
    bad = [1.0] * LENGTH
    bad[7] = float("nan")
    cat.commit([StagedClip({**walk.row, "descriptor": None, "descriptor_version": None}, walk.motion),
                StagedClip({**run.row, "descriptor": bad}, run.motion)])  # fmt: skip
    parts = {p.name: p.read_bytes() for p in cat.index_dir.glob("part-*.parquet")}
    report = fsck(Catalog(cat.root))
    wid, rid = walk.row["clip_id"], run.row["clip_id"]
    assert [p for p in report.problems if rid in p and "descriptor holds non-finite values" in p]
    assert not [p for p in report.problems if wid in p]  # missing is not damage: repair computes it
    with pytest.raises(Exception, match="has no descriptor"):
        neighbours(Catalog(cat.root), wid, 1)
    repaired = fsck(Catalog(cat.root), repair=True)
    assert sorted(r.split(":")[0] for r in repaired.repaired) == sorted([wid, rid])
    # Rows are never rewritten: the parts are as they were, and the records are new files.
    assert {p.name: p.read_bytes() for p in cat.index_dir.glob("part-*.parquet") if p.name in parts} == parts
    assert len(list((cat.root / "descriptors").glob("descriptors-*.parquet"))) == 1
    fresh = Catalog(cat.root)
    x, sound = descriptors.matrix(fresh.clips())
    assert sound.all()
    ids = fresh.clips().column("clip_id").to_pylist()
    np.testing.assert_array_equal(x[ids.index(wid)], describe(walk.motion))
    assert neighbours(fresh, wid, 1)[0].clip_id == rid
    assert fsck(Catalog(cat.root), repair=True).repaired == []  # nothing left to compute
    # A record file changed after its commit is named, and left out.
    rec = next((cat.root / "descriptors").glob("descriptors-*.parquet"))
    rec.write_bytes(rec.read_bytes()[:-9] + b"damaged!!")
    assert [p for p in fsck(Catalog(cat.root)).problems if rec.name in p]
    _, sound = descriptors.matrix(Catalog(cat.root).clips())
    assert sound.tolist().count(False) == 2


def test_fsck_replaces_a_descriptor_of_an_older_version_with_a_record(tmp_path):
    """A row from before a change of definition is not damage: readers leave it out, fsck names
    no problem, and --repair computes the current one as a record (the row stays as it was)."""
    cat = Catalog.create(tmp_path / "cat")
    staged = []
    for name in ("walk_normal_001", "wave-right-hand_normal_001"):
        path = BANDAI / f"dataset-2_{name}.bvh"
        s = stage(path, read_bvh(path), [f"content:{name.rsplit('_', 2)[0]}"], {})
        staged.append(s)
    old = StagedClip({**staged[0].row, "descriptor_version": "1"}, staged[0].motion)
    cat.commit([old, StagedClip(staged[1].row, staged[1].motion)])
    oid = staged[0].row["clip_id"]
    _, sound = descriptors.matrix(Catalog(cat.root).clips())
    assert sound.tolist() == [c != oid for c in Catalog(cat.root).clips().column("clip_id").to_pylist()]
    assert descriptors.missing(Catalog(cat.root)) == [oid]
    assert not [p for p in fsck(Catalog(cat.root)).problems if oid in p]
    with pytest.raises(Exception, match="has no descriptor"):
        neighbours(Catalog(cat.root), oid, 1)
    repaired = fsck(Catalog(cat.root), repair=True)
    assert [r.split(":")[0] for r in repaired.repaired] == [oid]
    fresh = Catalog(cat.root)
    clips = fresh.clips()
    row = clips.filter(pa.compute.equal(clips.column("clip_id"), oid)).to_pylist()[0]
    assert row["descriptor_version"] == DESCRIPTOR_VERSION
    np.testing.assert_array_equal(np.array(row["descriptor"], dtype=np.float32), describe(staged[0].motion))
    assert neighbours(fresh, oid, 1)[0].clip_id == staged[1].row["clip_id"]
    assert fsck(fresh, repair=True).repaired == []


def _content_precision(points: np.ndarray, labels: np.ndarray, which: str, k: int = 5) -> float:
    """Mean share of the k nearest others of the clips labelled ``which`` that share its label."""
    hits = []
    for i in np.flatnonzero(labels == which):
        order = nearest(points, points[i], k + 1)
        hits.append(np.mean(labels[order[order != i][:k]] == which))
    return float(np.mean(hits))


@pytest.mark.skipif(not DATASET2.is_dir(), reason="the developer set is not here")
def test_one_hand_waves_and_raises_find_their_own_content():
    """On the held-out half (none of it tuned on): a left-hand wave's nearest are left-hand
    waves, not left-hand raises, and the other way round (version 1 of the descriptor: 0.77 and
    0.51, bench/RESULTS.md)."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
    from bench_similar import labelled

    x, content, _, half = labelled()
    held = half == "held"
    points, labels = part_points(x[held], "content"), content[held]
    assert _content_precision(points, labels, "wave-left-hand") >= 0.9
    assert _content_precision(points, labels, "raise-up-left-hand") >= 0.85
    assert _content_precision(points, labels, "wave-right-hand") >= 0.85


@pytest.mark.skipif(not DATASET2.is_dir(), reason="the developer set is not here")
def test_precision_on_the_held_out_half_of_dataset2():
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
    from bench_similar import labelled, precision_at

    x, content, style, half = labelled()
    held = half == "held"
    assert precision_at(part_points(x[held], "content"), content[held]) >= 0.9
    assert precision_at(part_points(x[held], "style", content[held]), style[held]) >= 0.75
