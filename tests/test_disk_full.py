"""A full disk under the catalog: real small file systems (tmpfs), real `mana` processes.

Each fault is one line naming the file and the cause, said within seconds; nothing committed
is lost (fsck finds no problem, every committed clip reads back); a nightly run goes on to
its other recipes. Mounting needs root: where it is not permitted, these tests are skipped.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from catalogs import BANDAI, RECIPE, copy_catalog
from subprocs import MANA, child_env

from catalog.fsck import fsck
from catalog.identity import motion_digest
from catalog.store import Catalog


@pytest.fixture
def small_disk(tmp_path):
    """A folder on a tmpfs of its own; its size in MiB is the ``mount(size)`` of the test
    (``@pytest.mark.parametrize("small_disk", [N], indirect=True)``, 4 by default)."""

    def mount(size_mb: int) -> Path:
        where = tmp_path / "disk"
        where.mkdir()
        try:
            out = subprocess.run(
                ["mount", "-t", "tmpfs", "-o", f"size={size_mb}m", "tmpfs", str(where)],
                capture_output=True,
                text=True,
                timeout=30,
            )
        except OSError as e:
            pytest.skip(f"cannot mount a small file system here: {e}")
        if out.returncode != 0:
            pytest.skip(f"cannot mount a small file system here: {out.stderr.strip() or out.returncode}")
        mounted.append(where)
        return where

    mounted: list[Path] = []
    yield mount
    for where in mounted:
        subprocess.run(["umount", "-l", str(where)], capture_output=True, timeout=30)


def fill(disk: Path, leave: int) -> None:
    """Fill ``disk`` with a file of zeros, to leave ``leave`` bytes free."""
    free = shutil.disk_usage(disk).free
    with open(disk / "filler", "ab") as f:
        f.write(b"\0" * max(0, free - leave))


def _readable(cat: Path) -> int:
    """Every committed clip reads back with its digest; fsck finds no problem. How many."""
    c = Catalog(cat)
    assert fsck(c).problems == []
    rows = c.table().to_pylist()
    for r in rows:
        assert motion_digest(c.read_motion(r["clip_id"])) == r["digest"]
    return len(rows)


def test_ingest_onto_a_full_disk_says_so_in_one_line(small_disk, tmp_path):
    disk = small_disk(4)
    cat = disk / "cat"
    first = subprocess.run(
        [MANA, "ingest", "--catalog", cat, BANDAI / "dataset-2_walk_normal_001.bvh"],
        env=child_env(), capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert first.returncode == 0, first.stderr
    for leave in (0, 200_000, 1_500_000):  # no room, and some (HDF5 once broke mid-shard there)
        fill(disk, leave)
        t0 = time.monotonic()
        out = subprocess.run(
            [MANA, "ingest", "--catalog", cat, BANDAI], env=child_env(), capture_output=True, text=True, timeout=120
        )
        assert out.returncode == 1, out.stderr
        lines = out.stderr.strip().splitlines()
        assert len(lines) == 1, out.stderr
        assert lines[0].startswith(f"mana ingest: error: disk full while writing {cat}/shards/"), lines
        assert time.monotonic() - t0 < 60
        assert _readable(cat) == 1


@pytest.mark.alone  # its time limit is for this command alone on the machine
def test_enrich_on_a_full_disk_says_so_at_once(small_disk):
    disk = small_disk(16)
    cat = disk / "cat"
    made = subprocess.run([MANA, "ingest", "--catalog", cat, BANDAI], env=child_env(), capture_output=True, text=True)
    assert made.returncode == 0, made.stderr
    fill(disk, 0)
    t0 = time.monotonic()
    out = subprocess.run(
        [MANA, "enrich", "--catalog", cat, "--recipe", RECIPE, "--runner", "processes"],
        env=child_env(), capture_output=True, text=True, timeout=180,
    )  # fmt: skip
    took = time.monotonic() - t0
    assert out.returncode == 1, out.stderr
    assert out.stderr.strip().splitlines() == [
        f"mana enrich: error: disk full while writing {cat}/.prefect/prefect.db "
        "(0.0 MB free, needs 8.0 MB and 8.0 MB to spare)"
    ]
    assert took < 20, f"said after {took:.1f} s"
    assert not (cat / "runs").exists() or not list((cat / "runs").glob("*.json"))  # no run started
    assert _readable(cat) == 22


def test_a_disk_that_fills_mid_run_stops_each_recipe_of_a_nightly_in_one_line(small_disk, crowded, tmp_path):
    """A nightly whose disk fills during its first recipe: that run commits what it can and
    stops with one line; the nightly goes on to the next recipe, which stops too (nothing
    fits), and ends with status 1, no traceback; what was committed stays."""
    disk = small_disk(40)
    cat = copy_catalog(crowded, disk / "cat")
    before = _readable(cat)
    recipes = tmp_path / "recipes"
    recipes.mkdir()
    shutil.copy(RECIPE, recipes / "a.toml")
    (recipes / "b.toml").write_text(RECIPE.read_text().replace('name = "style-elderly"', 'name = "elderly-again"'))
    # Room for Prefect's new database and its reserve (16 MB), and for a few batches.
    fill(disk, 19 * 2**20)
    out = subprocess.run(
        [MANA, "nightly", "--catalog", cat, "--recipes", recipes, "--runner", "processes", "--workers", "2"],
        env=child_env(), capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert out.returncode == 1, out.stderr[-3000:]
    assert "Traceback" not in out.stderr and "Crash" not in out.stderr, out.stderr[-3000:]
    stopped = [line for line in out.stdout.splitlines() if line.startswith("stopped recipe")]
    assert [s.split(":")[0] for s in stopped] == [f"stopped recipe {recipes / r}" for r in ("a.toml", "b.toml")]
    assert all("disk full while writing " + str(cat) in s for s in stopped), stopped
    assert out.stdout.strip().splitlines()[-1].endswith("0 broken recipe(s), 2 stopped recipe(s)"), out.stdout
    after = _readable(cat)
    assert after > before  # the first recipe committed batches before the disk filled


@pytest.mark.parametrize("leave", [0, 65_536, 400_000, 1_000_000])
def test_a_commit_that_meets_a_full_disk_fails_cleanly_and_keeps_the_catalog(small_disk, leave):
    """No room check first: the commit itself meets the full disk (another process filled it
    meanwhile). The shard is made in memory, so the write is an OSError naming the file, the
    process ends normally, and nothing committed before is touched."""
    disk = small_disk(4)
    walk = BANDAI / "dataset-2_walk_normal_001.bvh"
    others = sorted(str(p) for p in BANDAI.glob("*.bvh") if p != walk)  # a batch of ~2 MB
    script = textwrap.dedent(f"""
        import errno, shutil, sys
        from catalog.ingest import ingest, stage
        from catalog.store import Catalog
        from engine.bvh import read_bvh
        cat = Catalog.create({str(disk / "cat")!r})
        assert ingest(cat, [{str(walk)!r}], workers=1).ok
        staged = [stage(p, read_bvh(p), [], {{}}) for p in {others!r}]
        with open({str(disk / "filler")!r}, "ab") as f:
            f.write(bytes(max(0, shutil.disk_usage({str(disk)!r}).free - {leave})))
        try:
            cat.commit(staged)
        except OSError as e:
            print("ENOSPC" if e.errno == errno.ENOSPC else repr(e))
            sys.exit(3)
        print("committed")
    """)
    p = subprocess.run([sys.executable, "-c", script], env=child_env(), capture_output=True, text=True, timeout=120)
    assert p.returncode in (0, 3), (p.returncode, p.stderr[-2000:])  # never a crash (-11, 139)
    assert "Traceback" not in p.stderr and "Exception ignored" not in p.stderr, p.stderr[-2000:]
    assert p.stdout.strip() in ("committed", "ENOSPC"), p.stdout
    (disk / "filler").unlink()
    assert _readable(disk / "cat") == (1 + len(others) if p.stdout.strip() == "committed" else 1)
    assert not list((disk / "cat" / "shards").glob(".tmp-*")), "the temporary shard is removed"
