"""The prepared search spaces `mana similar` keeps in the catalog's cache (catalog/spacecache.py):
served only for the state of the catalog they were made from, a damaged one never, and fsck
lists them. Real catalogs of sample clips; the size threshold is lowered to 1 clip."""

from __future__ import annotations

import numpy as np
import pytest

from catalog.fsck import fsck
from catalog.identity import StagedClip
from catalog.ingest import stage
from catalog.similar import Space, neighbours
from catalog.spacecache import Prepared, SpaceFiles, state_key
from catalog.store import Catalog
from engine.bvh import read_bvh
from tests.catalogs import BANDAI, sample_catalog

LABELS = ["walk_normal_001", "walk_normal_002", "run_normal_001", "wave-right-hand_normal_001",
          "wave-right-hand_exhausted_001", "raise-up-right-hand_normal_001"]  # fmt: skip


def small(root) -> Catalog:
    """The catalog at root, keeping spaces (and snapshots) from one clip on."""
    cat = Catalog(root)
    cat.snapshot_rows = 1
    return cat


@pytest.fixture
def cat(tmp_path) -> Catalog:
    return sample_catalog(tmp_path, LABELS)


def _id(cat: Catalog, label: str) -> str:
    rows = cat.clips().select(["name", "clip_id"]).to_pylist()
    return next(r["clip_id"] for r in rows if r["name"] == f"dataset-2_{label}")


def _spaces(cat: Catalog) -> list:
    return SpaceFiles(cat.cache_dir).paths()


def test_a_query_keeps_the_space_and_the_next_process_is_served_from_it(cat):
    wave = _id(cat, "wave-right-hand_normal_001")
    fresh = Space.of(cat.clips(), None, ("content",)).query(wave, 3, "content")
    assert [n.name for n in fresh][:1] == ["dataset-2_wave-right-hand_exhausted_001"]
    first = neighbours(small(cat.root), wave, 3)
    assert [(n.clip_id, n.distance) for n in first] == [(n.clip_id, n.distance) for n in fresh]
    assert len(_spaces(cat)) == 1
    # Served from the file: a space written under today's key with other points is what comes back.
    reader = small(cat.root)
    clips = reader.clips()
    sid = clips.column("skeleton_id")[0].as_py()
    key = state_key(reader, sid, "content")
    ids = clips.column("clip_id").combine_chunks()
    pts = np.zeros((len(ids), 2))
    pts[:, 0] = np.arange(len(ids))
    SpaceFiles(cat.cache_dir).write(key, sid, "content", Prepared(ids, pts, (pts**2).sum(axis=1)))
    assert len(_spaces(cat)) == 1  # the older one of this skeleton and part replaced
    at = ids.to_pylist().index(wave)
    got = neighbours(small(cat.root), wave, 1)
    assert got[0].distance == 1.0 and got[0].clip_id == ids[at - 1 if at else 1].as_py()  # ties: lower index
    # Another state of the catalog (a commit) has another key: the forged space is not served.
    path = BANDAI / "dataset-2_raise-up-right-hand_elderly_001.bvh"
    s = stage(path, read_bvh(path), ["content:raise-up-right-hand"], {})
    cat.commit([StagedClip(s.row, s.motion)])
    after = neighbours(small(cat.root), wave, 3)
    want = Space.of(Catalog(cat.root).clips(), sid, ("content",)).query(wave, 3, "content")
    assert [(n.clip_id, n.distance) for n in after] == [(n.clip_id, n.distance) for n in want]
    assert len(_spaces(cat)) == 1
    # By style: a space of its own, beside the content one.
    neighbours(small(cat.root), wave, 1, "style")
    assert len(_spaces(cat)) == 2


def test_a_damaged_space_is_never_served_and_fsck_names_it(cat):
    wave = _id(cat, "wave-right-hand_normal_001")
    want = [(n.clip_id, n.distance) for n in neighbours(small(cat.root), wave, 3)]
    (path,) = _spaces(cat)
    notes = [n for n in fsck(small(cat.root)).notes if path.name in n]
    assert len(notes) == 1 and "search space by content" in notes[0] and "the current index's" in notes[0]
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    report = fsck(small(cat.root))
    assert [p for p in report.problems if path.name in p and "cannot be used" in p]
    got = neighbours(small(cat.root), wave, 3)
    assert [(n.clip_id, n.distance) for n in got] == want
    # The next query rebuilt it: one sound space again, and fsck is clean.
    (again,) = _spaces(cat)
    assert again.read_bytes() != bytes(data) and fsck(small(cat.root)).clean


def test_a_small_catalog_keeps_no_space(cat):
    neighbours(Catalog(cat.root), _id(cat, "walk_normal_001"), 2)
    assert _spaces(cat) == []


def test_a_space_with_non_finite_points_is_never_served(cat):
    # Bound to today's state and named by its own SHA-256, yet holding a NaN: refused as damaged.
    wave = _id(cat, "wave-right-hand_normal_001")
    want = [(n.clip_id, n.distance) for n in neighbours(Catalog(cat.root), wave, 3)]
    reader = small(cat.root)
    clips = reader.clips()
    sid = clips.column("skeleton_id")[0].as_py()
    ids = clips.column("clip_id").combine_chunks()
    pts = np.ones((len(ids), 2))
    pts[0, 1] = np.nan
    key = state_key(reader, sid, "content")
    SpaceFiles(cat.cache_dir).write(key, sid, "content", Prepared(ids, pts, (pts**2).sum(axis=1)))
    (path,) = _spaces(cat)
    assert any(path.name in p and "non-finite" in p for p in fsck(small(cat.root)).problems)
    got = neighbours(small(cat.root), wave, 3)
    assert [(n.clip_id, n.distance) for n in got] == want
