"""`mana tag` (tag-edit records) and `mana suggest-tags` (suggestion records) on real clips,
through the real CLI: the clip view, show, lineage, fsck, bad input, the vote."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from cli_json import json_rows, versioned
from subprocs import child_env

from catalog.fsck import fsck
from catalog.store import Catalog
from catalog.suggest import vote
from catalog.tagedits import commit_edits, make_edits
from tests.catalogs import sample_catalog

LABELS = ["walk_normal_001", "walk_normal_002", "walk_elderly_001", "walk_active_001", "run_normal_001",
          "run_elderly_001", "run_active_001", "wave-right-hand_normal_001"]  # fmt: skip


def mana(*args: str, stdin: str | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mana.cli", *args], capture_output=True, text=True,
                          env=child_env(USER="tester"), input=stdin, timeout=300)  # fmt: skip


@pytest.fixture(scope="module")
def base(tmp_path_factory) -> Path:
    return sample_catalog(tmp_path_factory.mktemp("tags"), LABELS).root


@pytest.fixture
def cat(base, tmp_path) -> Catalog:
    """A fresh copy of the module's catalog for each test (edits are never undone)."""
    return Catalog(shutil.copytree(base, tmp_path / "cat"))


def _id(cat: Catalog, label: str) -> str:
    rows = cat.clips().select(["name", "clip_id"]).to_pylist()
    return next(r["clip_id"] for r in rows if r["name"] == f"dataset-2_{label}")


def _tags(cat: Catalog, cid: str) -> list[str]:
    return Catalog(cat.root).clip_row(cid)["tags"]


def test_tag_edits_change_the_clip_view_not_the_clip(cat):
    cid = _id(cat, "walk_active_001")
    before = Catalog(cat.root).row(cid)
    r = mana("tag", "-c", str(cat.root), cid[:8], "--remove", "content:walk", "--add", "content:stroll",
             "--add", "reviewed:yes", "--note", "a slow one")  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == f"{cid}: +content:stroll +reviewed:yes -content:walk"
    found = mana("query", "-c", str(cat.root), "--tag", "content:stroll", "--format", "ids")
    assert found.stdout.split() == [cid]
    walks = mana("query", "-c", str(cat.root), "--tag", "content:walk", "--format", "ids").stdout.split()
    assert cid not in walks and len(walks) == 3
    assert _tags(cat, cid) == ["kind:captured", "style:active", "take:001", "content:stroll", "reviewed:yes"]
    after = Catalog(cat.root).row(cid)  # the row itself is never rewritten
    assert after["tags"] == before["tags"] and after["digest"] == before["digest"]
    # A later edit applies after the first: the added tag removed again.
    assert mana("tag", "-c", str(cat.root), cid, "--remove", "reviewed:yes").returncode == 0
    assert "reviewed:yes" not in _tags(cat, cid)
    shown = versioned(mana("show", "-c", str(cat.root), cid, "--format", "json").stdout)
    history = shown["tag_history"]
    assert [(e["added"], e["removed"], e["user"], e["via"], e["note"]) for e in history] == [
        (["content:stroll", "reviewed:yes"], ["content:walk"], "tester", "mana tag", "a slow one"),
        ([], ["reviewed:yes"], "tester", "mana tag", None),
    ]
    table = mana("show", "-c", str(cat.root), cid).stdout
    assert "+content:stroll +reviewed:yes -content:walk by tester (mana tag)" in table and "tag edit 2" in table
    tree = versioned(mana("lineage", "-c", str(cat.root), cid, "--format", "json").stdout)
    assert [e["removed"] for e in tree["tag_history"]] == [["content:walk"], ["reviewed:yes"]]
    assert "tags edited: -reviewed:yes by tester" in mana("lineage", "-c", str(cat.root), cid).stdout
    report = fsck(Catalog(cat.root))
    assert report.clean, report.problems


def test_tag_a_selection_and_ids_on_stdin(cat):
    runs = {_id(cat, f"run_{s}_001") for s in ("normal", "elderly", "active")}
    r = mana("tag", "-c", str(cat.root), "--tag", "content:run", "--add", "gait:fast", "--format", "json")
    assert r.returncode == 0, r.stderr
    assert {e["clip_id"] for e in versioned(r.stdout)["edited"]} == runs
    rows = json_rows(mana("query", "-c", str(cat.root), "--tag", "gait:fast", "--format", "json").stdout)
    assert {row["clip_id"] for row in rows} == runs
    wave = _id(cat, "wave-right-hand_normal_001")
    r = mana("tag", "-c", str(cat.root), "-", "--add", "hand:right", stdin=f"{wave}\n\n")
    assert r.returncode == 0, r.stderr
    assert "hand:right" in _tags(cat, wave)
    both = mana("tag", "-c", str(cat.root), wave, "--tag", "content:run", "--add", "x:y")
    assert both.returncode == 1 and "not both" in both.stderr


@pytest.mark.parametrize(
    ("args", "said"),
    [
        (["--add", 'say:"hi there"'], "is not KEY:VALUE"),
        (["--add", "x" * 10_000], "is not KEY:VALUE"),
        (["--remove", "novalue:"], "is not KEY:VALUE"),
        (["--add", "a:b", "--remove", "a:b"], "both added and removed"),
        (["--note", "two\nlines", "--add", "a:b"], "one line"),
        ([], "nothing to do"),
    ],
)
def test_bad_input_is_one_line_and_writes_nothing(cat, args, said):
    cid = _id(cat, "walk_normal_001")
    r = mana("tag", "-c", str(cat.root), cid, *args)
    assert r.returncode == 1 and said in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert len(r.stderr) < 300
    assert not (cat.root / "tag_edits").exists()


def test_unknown_clip_is_one_line(cat):
    r = mana("tag", "-c", str(cat.root), "cdeadbeef", "--add", "a:b")
    assert r.returncode == 1 and r.stderr.strip() == f"mana tag: error: cdeadbeef: no such clip in {cat.root}"
    assert not (cat.root / "tag_edits").exists()


def test_fsck_names_a_changed_record_file_and_readers_leave_it_out(cat):
    cid = _id(cat, "walk_normal_002")
    commit_edits(cat, make_edits(cat, [cid], add=["seen:yes"]))
    assert "seen:yes" in _tags(cat, cid)
    (path,) = (cat.root / "tag_edits").glob("tag_edits-*.parquet")
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    report = fsck(Catalog(cat.root))
    assert any(p.startswith(f"tag_edits/{path.name}:") for p in report.problems), report.problems
    assert "seen:yes" not in _tags(cat, cid)  # the record is left out


def test_fsck_names_a_record_of_another_digest(cat):
    cid = _id(cat, "walk_normal_002")
    records = make_edits(cat, [cid], add=["seen:yes"])
    records[0]["digest"] = "0" * 64
    commit_edits(cat, records)
    assert "seen:yes" not in _tags(cat, cid)
    problems = fsck(Catalog(cat.root)).problems
    assert len(problems) == 1 and f"names clip {cid} with digest 000000000000, not the index's" in problems[0]


def test_vote_weights_by_distance():
    points = np.array([[0.0], [1.0], [2.0], [4.0], [10.0]])
    labels = np.array(["", "walk", "run", "run", "walk"], dtype=object)
    v = vote(points, labels, 0, k=3)
    w = np.array([1.0, (1 / 2) ** 4, (1 / 4) ** 4])  # walk at 1, run at 2 and 4
    assert v.value == "walk" and v.voters.tolist() == [1, 2, 3]
    assert v.confidence == pytest.approx(w[0] / w.sum())
    copies = vote(np.array([[0.0], [0.0], [0.0], [1.0]]), np.array(["", "a", "b", "b"], dtype=object), 0, k=3)
    assert copies.value == "a" and copies.confidence == pytest.approx(0.5)  # only the copies vote
    assert vote(points, np.full(5, "", dtype=object), 0) is None


def test_suggest_then_accept(cat):
    cid = _id(cat, "walk_normal_001")
    run = _id(cat, "walk_active_001")  # another: named later, by --accept of every clip
    root = str(cat.root)
    assert mana("tag", "-c", root, cid, "--remove", "content:walk", "--remove", "style:normal").returncode == 0
    assert mana("tag", "-c", root, run, "--remove", "content:walk").returncode == 0
    r = mana("suggest-tags", "-c", root, "--key", "content", "--format", "json")
    assert r.returncode == 0, r.stderr
    got = {(s["clip_id"], s["tag"]): s["confidence"] for s in versioned(r.stdout)["suggestions"]}
    assert {c for c, _ in got} == {cid, run} and (cid, "content:walk") in got
    other = next(t for c, t in got if c == run)  # on 8 clips, an active walk may look like a run
    assert all(0.5 < c <= 1.0 for c in got.values())
    assert mana("suggest-tags", "-c", root, "--key", "style").returncode == 0
    row = Catalog(cat.root).clip_row(cid)
    assert [s["tag"] for s in row["suggested_tags"]] == ["content:walk", "style:normal"]
    assert "content:walk" not in row["tags"]  # a suggestion is not a tag
    table = mana("suggest-tags", "-c", root, "--key", "content", "--min-confidence", "1.01")
    assert table.returncode == 2 and "outside [0, 1]" in table.stderr
    accepted = mana("tag", "-c", root, "--accept", cid, "--min-confidence", "0.5", "--format", "json")
    assert accepted.returncode == 0, accepted.stderr
    edits = versioned(accepted.stdout)["edited"]
    assert {(e["clip_id"], e["added"][0]) for e in edits} == {(cid, "content:walk"), (cid, "style:normal")}
    after = Catalog(cat.root).clip_row(cid)
    assert {"content:walk", "style:normal"} <= set(after["tags"]) and after["suggested_tags"] == []
    assert {e["via"] for e in after["tag_history"][1:]} == {"mana tag --accept"}
    assert other not in _tags(cat, run)  # not named: not accepted
    everyone = mana("tag", "-c", root, "--accept", "--min-confidence", "0", "--format", "json")
    assert [e["clip_id"] for e in versioned(everyone.stdout)["edited"]] == [run]
    assert other in _tags(cat, run)
    assert fsck(Catalog(cat.root)).clean
