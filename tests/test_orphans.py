"""Nothing is left running, nothing half-created, and a catalog that cannot be written or is
locked is said so: real `mana` processes, real Prefect, real files, no mocks.

- SIGKILL `mana enrich --runner processes`, `mana ingest --workers 2` and `mana serve` once
  their children exist: every descendant (recorded with its start time before the kill, so a
  reused pid is never mistaken for a survivor) is gone within ``GONE_S``.
- A catalog on a read-only mount: writing commands say "catalog is read-only" at once.
- Two `mana ingest` creating one new catalog at the same moment, six times: both succeed.
- A lock held longer than the lock timeout: the message names the holder; the enrich run
  waits and commits once the holder lets go; a commit that gives up leaves its results in
  the cache and the rerun commits them without computing them again.

Every subprocess gets its own environment dict (PREFECT_*, DASK_*, MANA_* scrubbed from the
parent's). Every wait is bounded; every process started here is ended in a teardown.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import psutil
import pytest
from catalogs import (
    BANDAI,
    COPIES,
    N_SAMPLES,
    N_TARGETS,
    RECIPE,
    TARGET_CLIPS,
    copy_catalog,
    perturbed,
)
from subprocs import MANA, WAIT_S, Procs, child_env

from catalog.enrich import CommitAbandoned, commit_patiently, compute_batch, prepare
from catalog.fsck import fsck
from catalog.recipe_parse import load_recipe, parse_recipe
from catalog.store import Catalog
from engine.bvh import read_bvh
from engine.bvh_write import write_bvh
from engine.motion import Motion

GONE_S = 10.0  # how long a killed command's descendants may outlive it

HOLDER = r"""
import sys, time
from pathlib import Path
from catalog.store import Catalog
cat, held, release = sys.argv[1], Path(sys.argv[2]), Path(sys.argv[3])
with Catalog(cat).writer(timeout=5):
    held.touch()
    deadline = time.monotonic() + 120
    while not release.exists() and time.monotonic() < deadline:
        time.sleep(0.02)
"""

# Runs `mana ingest` through the real CLI entry point once per round, each round starting
# when the test creates its go file: the two processes reach Catalog.create together.
CREATOR = r"""
import json, sys, time
from pathlib import Path
import catalog.ingest, mana.catalog_commands  # imported before the race, not during it
from mana.cli import main
work, me, bvh, rounds = Path(sys.argv[1]), sys.argv[2], sys.argv[3], int(sys.argv[4])
codes = []
for r in range(rounds):
    (work / f"ready-{r}-{me}").touch()
    deadline = time.monotonic() + 60
    while not (work / f"go-{r}").exists():
        if time.monotonic() > deadline:
            sys.exit(3)
        time.sleep(0.0005)
    codes.append(main(["ingest", "--catalog", str(work / f"cat-{r}"), bvh, "--format", "json"]))
(work / f"codes-{me}.json").write_text(json.dumps(codes))
"""


# -- processes ------------------------------------------------------------------------------


def _cmd(p: psutil.Process) -> str:
    try:
        return " ".join(p.cmdline())
    except psutil.Error:
        return ""


def _wait_for_family(procs: Procs, p: subprocess.Popen, name: str, ready, timeout=WAIT_S) -> list[psutil.Process]:
    """Poll ``p``'s descendants until ``ready(descendants)``; them, as psutil Processes (each
    remembers its start time)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if p.poll() is not None:
            err = procs.output(name)[1][-3000:]
            pytest.fail(f"{name} ended ({p.returncode}) before its children were seen:\n{err}")
        kids = procs.descendants(p)
        if ready(kids):
            return kids
        time.sleep(0.1)
    pytest.fail(f"{name}: children not seen within {timeout:g} s: {[_cmd(c) for c in procs.descendants(p)]}")


def _alive(p: psutil.Process) -> bool:
    try:
        return p.is_running() and p.status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


def _kill_and_check_orphans(p: subprocess.Popen, family: list[psutil.Process]) -> float:
    """SIGKILL ``p``; assert all of ``family`` is gone within GONE_S. The seconds it took."""
    assert family
    os.kill(p.pid, signal.SIGKILL)
    assert p.wait(timeout=WAIT_S) == -signal.SIGKILL
    t0 = time.monotonic()
    while time.monotonic() - t0 < GONE_S:
        left = [c for c in family if _alive(c)]
        if not left:
            return time.monotonic() - t0
        time.sleep(0.1)
    pytest.fail(f"still running {GONE_S:g} s after the parent was killed: {[(c.pid, _cmd(c)) for c in left]}")


def _spawned(kids: list[psutil.Process]) -> list[psutil.Process]:
    """Pool workers (multiprocessing's spawn start method)."""
    return [c for c in kids if "spawn_main" in _cmd(c)]


def _api_keeper(kids: list[psutil.Process]) -> list[psutil.Process]:
    """The temporary API's process (flows/local_api.py: its keeper serves Prefect's app itself)."""
    return [c for c in kids if "flows.local_api" in _cmd(c)]


# -- data -----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def base_catalog(crowded) -> Path:
    """The sample clips plus perturbed copies of the five the recipe targets (conftest's
    ``crowded``: copied before anything is run on it)."""
    assert len(prepare(Catalog(crowded), load_recipe(RECIPE)).todo) == N_TARGETS
    return crowded


def _results(cat: Path) -> set[str]:
    return {p.name for p in (cat / "cache" / "results").rglob("*.npz") if not p.name.startswith(".tmp-")}


def _one_target_recipe(cat: Path) -> dict:
    """An ad-hoc recipe (walk normal -> elderly) with one target: the original run clip."""
    frame = Catalog(cat).frame()

    def clip(stem: str) -> str:
        (cid,) = frame.loc[frame["source"].str.endswith(f"/{stem}.bvh"), "clip_id"]
        return cid

    return {
        "name": "one-run",
        "examples": {"pairs": [[clip("dataset-2_walk_normal_001"), clip("dataset-2_walk_elderly_001")]]},
        "targets": {"tags": ["content:run", "style:normal", "take:001"]},
        "output": {"set_tags": ["style:elderly"]},
    }


def _adhoc_args(recipe: dict) -> list[str]:
    (a, ap) = recipe["examples"]["pairs"][0]
    args = ["--name", recipe["name"], "--a", a, "--a-prime", ap]
    for t in recipe["targets"]["tags"]:
        args += ["--target-tag", t]
    for t in recipe["output"]["set_tags"]:
        args += ["--set-tag", t]
    return args


# -- children die with their parent ---------------------------------------------------------


def test_killed_enrich_leaves_no_server_and_no_worker(base_catalog, warm_prefect, procs, tmp_path):
    cat = warm_prefect(copy_catalog(base_catalog, tmp_path / "cat"))
    args = [MANA, "enrich", "--catalog", cat, "--recipe", RECIPE, "--format", "json"]
    p = procs.start("enrich", [*args, "--runner", "processes", "--workers", "2", "--batch-size", "1"], child_env())

    # The temporary API server and both pool workers exist, and the workers are computing
    # (the first results come ~50 s after the start on 2 loaded cores).
    def ready(kids):
        return _api_keeper(kids) and len(_spawned(kids)) >= 2 and _results(cat)

    family = _wait_for_family(procs, p, "enrich", ready, timeout=2 * WAIT_S)
    family = procs.descendants(p) or family  # everything alive at the kill
    took = _kill_and_check_orphans(p, family)
    print(f"\n{len(family)} descendants of the killed enrich gone {took:.2f} s after the kill")
    results = _results(cat)
    time.sleep(1.0)
    assert _results(cat) == results  # nothing computes into the cache any more
    assert fsck(Catalog(cat)).problems == []


def test_killed_ingest_leaves_no_parser(procs, tmp_path):
    # Enough files that the committing process is still at work when both parsers exist.
    src = tmp_path / "src"
    originals = sorted(BANDAI.glob("*.bvh"))
    for k in range(12):
        sub = src / f"k{k:02d}"
        sub.mkdir(parents=True)
        for f in originals:
            m = read_bvh(f)
            ch = m.channels.copy()
            ch[0, 0] += (k + 1) * 1e-3
            write_bvh(Motion(m.skeleton, ch, m.frame_time, m.name), sub / f"{f.stem}-{k}.bvh")
    cat = tmp_path / "cat"
    p = procs.start(
        "ingest", [MANA, "ingest", "--catalog", cat, src, "--workers", "2", "--format", "json"], child_env()
    )
    family = _wait_for_family(procs, p, "ingest", lambda kids: len(_spawned(kids)) >= 2)
    took = _kill_and_check_orphans(p, procs.descendants(p) or family)
    print(f"\nparsers of the killed ingest gone {took:.2f} s after the kill")
    report = fsck(Catalog(cat))
    assert report.problems == []


def test_killed_serve_leaves_no_prefect_server(base_catalog, procs, tmp_path):
    cat = copy_catalog(base_catalog, tmp_path / "cat")
    recipes = tmp_path / "recipes"
    recipes.mkdir()
    shutil.copy(RECIPE, recipes)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    args = [MANA, "serve", "--catalog", cat, "--recipes", recipes, "--port", port, "--cron", "0 0 1 1 *"]
    p = procs.start("serve", args, child_env(PREFECT_LOGGING_LEVEL="WARNING"))

    def ready(kids):
        if not any("server start" in _cmd(c) for c in kids):
            return False
        return "serving deployment" in procs.output("serve")[0]

    family = _wait_for_family(procs, p, "serve", ready)
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/health", timeout=10) as r:
        assert r.status == 200
    took = _kill_and_check_orphans(p, procs.descendants(p) or family)
    print(f"\nprefect server of the killed serve gone {took:.2f} s after the kill")
    with socket.socket() as s:
        assert s.connect_ex(("127.0.0.1", port)) != 0  # nothing listens any more


# -- a read-only catalog --------------------------------------------------------------------


@pytest.fixture
def read_only_mount(tmp_path):
    """A tmpfs mounted on a folder of tmp_path, to be remounted read-only: a write there fails
    even for root (chmod does not stop root). Skipped where mounting is not allowed."""
    mnt = tmp_path / "ro"
    mnt.mkdir()
    if not shutil.which("mount"):
        pytest.skip("no mount command")
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64m", "tmpfs", str(mnt)], capture_output=True, timeout=30)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.decode().strip()}")

    def read_only() -> None:
        subprocess.run(["mount", "-o", "remount,ro", str(mnt)], check=True, capture_output=True, timeout=30)

    try:
        yield mnt, read_only
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True, timeout=30)


def test_read_only_catalog_is_said_at_once(base_catalog, read_only_mount, procs, tmp_path):
    mnt, read_only = read_only_mount
    cat = copy_catalog(base_catalog, mnt / "cat")
    read_only()
    with pytest.raises(OSError):
        (cat / "probe").touch()
    src = tmp_path / "new.bvh"
    write_bvh(perturbed("run_normal_001", 50), src)
    commands = {
        "enrich": [MANA, "enrich", "--catalog", cat, "--recipe", RECIPE],
        "ingest": [MANA, "ingest", "--catalog", cat, src],
        "init": [MANA, "init", "--catalog", cat],
        "nightly": [MANA, "nightly", "--catalog", cat, "--recipes", RECIPE.parent],
    }
    for name, args in commands.items():
        t0 = time.monotonic()
        p = procs.start(name, args, child_env())
        rc = p.wait(timeout=WAIT_S)
        seconds = time.monotonic() - t0
        out, err = procs.output(name)
        assert rc != 0, f"{name} exited 0 on a read-only catalog"
        assert err.strip() == f"mana {name}: error: {cat}: catalog is read-only (Read-only file system)", err
        assert seconds < 30, f"{name} took {seconds:.1f} s to say so"  # no Prefect start (~10+ s)
    # Reading still works: a dry run plans without writing.
    dry = [MANA, "enrich", "--catalog", cat, "--recipe", RECIPE, "--dry-run", "--format", "json"]
    p = procs.start("dry", dry, child_env())
    assert p.wait(timeout=WAIT_S) == 0, procs.output("dry")[1]
    assert len(json.loads(procs.output("dry")[0])["would_compute"]) == N_TARGETS


def test_unwritable_catalog_for_a_user_is_said_at_once(base_catalog, procs):
    """Without write permission: permissions stop a user other than root (as root, mana runs
    as ``nobody`` for this, where it can)."""
    top = Path(os.path.realpath("/tmp")) / f"mana-ro-{os.getpid()}"
    top.mkdir(mode=0o755)
    try:
        cat = copy_catalog(base_catalog, top / "cat")
        for d in [cat, *cat.rglob("*")]:
            d.chmod(0o555 if d.is_dir() else 0o444)
        env = child_env(HOME=str(top), NUMBA_CACHE_DIR=str(top / "numba"))
        user = None
        if os.geteuid() == 0:
            user = 65534
            try:
                probe = subprocess.run(
                    [sys.executable, "-c", "import mana.cli"], env=env, cwd=top, user=user, capture_output=True
                )
                why = probe.stderr.decode().strip()[-200:]
            except OSError as e:  # e.g. the interpreter itself is not readable by that user
                probe, why = None, str(e)
            if probe is None or probe.returncode != 0:
                pytest.skip(f"as root, and mana cannot run as uid {user} here: {why}")
        args = [MANA, "enrich", "--catalog", str(cat), "--recipe", str(RECIPE)]
        r = subprocess.run(args, env=env, cwd=top, user=user, capture_output=True, timeout=WAIT_S)
        assert r.returncode != 0
        assert r.stderr.decode().strip() == f"mana enrich: error: {cat}: catalog is read-only (Permission denied)"
    finally:
        for d in [top, *top.rglob("*")]:
            if d.is_dir():
                d.chmod(0o755)
        shutil.rmtree(top, ignore_errors=True)


# -- two creators at once -------------------------------------------------------------------


def test_two_ingests_create_one_catalog_at_once(procs, tmp_path):
    rounds = 6
    files = {}
    for me, k in (("a", 1), ("b", 2)):
        files[me] = tmp_path / f"dataset-2_run_normal_{k:03d}.bvh"
        write_bvh(perturbed("run_normal_001", 100 + k), files[me])
    script = tmp_path / "creator.py"
    script.write_text(CREATOR)
    ps = {
        me: procs.start(f"creator-{me}", [sys.executable, script, tmp_path, me, f, rounds], child_env())
        for me, f in files.items()
    }
    for r in range(rounds):
        deadline = time.monotonic() + WAIT_S
        while not all((tmp_path / f"ready-{r}-{me}").exists() for me in ps):
            assert time.monotonic() < deadline and all(p.poll() is None for p in ps.values()), [
                procs.output(f"creator-{me}")[1][-2000:] for me in ps
            ]
            time.sleep(0.005)
        (tmp_path / f"go-{r}").touch()
    for me, p in ps.items():
        assert p.wait(timeout=WAIT_S) == 0, procs.output(f"creator-{me}")[1][-3000:]
        codes = json.loads((tmp_path / f"codes-{me}.json").read_text())
        assert codes == [0] * rounds, procs.output(f"creator-{me}")[1][-3000:]
    for r in range(rounds):
        cat = Catalog(tmp_path / f"cat-{r}")
        sources = sorted(cat.table().column("source").to_pylist())
        assert sources == sorted(str(f) for f in files.values())  # both rows, once each
        assert fsck(cat).clean


# -- the lock -------------------------------------------------------------------------------


def _hold_lock(procs: Procs, cat: Path, tmp_path: Path) -> tuple[subprocess.Popen, Path]:
    script = tmp_path / "holder.py"
    script.write_text(HOLDER)
    held, release = tmp_path / "held", tmp_path / "release"
    holder = procs.start("holder", [sys.executable, script, cat, held, release], child_env())
    deadline = time.monotonic() + WAIT_S
    while not held.exists():
        assert holder.poll() is None and time.monotonic() < deadline, procs.output("holder")[1]
        time.sleep(0.02)
    return holder, release


def test_locked_catalog_names_the_holder_and_enrich_waits_for_it(base_catalog, warm_prefect, procs, tmp_path):
    cat = warm_prefect(copy_catalog(base_catalog, tmp_path / "cat"))
    holder, release = _hold_lock(procs, cat, tmp_path)
    env = child_env(MANA_LOCK_TIMEOUT_S="2")

    # An ingest gives up after the timeout, naming the process that holds the lock now.
    src = tmp_path / "new.bvh"
    write_bvh(perturbed("run_normal_001", 60), src)
    p = procs.start("ingest", [MANA, "ingest", "--catalog", cat, src], env)
    assert p.wait(timeout=WAIT_S) == 1
    err = procs.output("ingest")[1].strip()
    assert err == (
        f"mana ingest: error: {cat}: another writer (pid {holder.pid}) holds the catalog lock; gave up after 2 s"
    )

    # An enrich run keeps trying to commit while the lock is held, and commits once it is free.
    recipe = _one_target_recipe(cat)
    args = [MANA, "enrich", "--catalog", cat, *_adhoc_args(recipe), "--runner", "threads", "--format", "json"]
    p = procs.start("enrich", args, env)
    deadline = time.monotonic() + WAIT_S
    while f"pid {holder.pid}) holds the catalog lock" not in procs.output("enrich")[1]:
        assert p.poll() is None, procs.output("enrich")[1][-3000:]
        assert time.monotonic() < deadline, "the enrich run never reported the lock"
        time.sleep(0.2)
    assert "trying again" in procs.output("enrich")[1]
    release.touch()
    assert holder.wait(timeout=WAIT_S) == 0
    assert p.wait(timeout=WAIT_S) == 0, procs.output("enrich")[1][-3000:]
    summary = json.loads(procs.output("enrich")[0])
    assert summary["computed"] == 1 and summary["failed"] == 0 and len(summary["clips"]) == 1
    derived = Catalog(cat).frame()
    assert list(derived.loc[derived["kind"] == "derived", "clip_id"]) == summary["clips"]


def test_commit_that_gives_up_keeps_its_results_for_the_rerun(base_catalog, procs, tmp_path, monkeypatch):
    cat_path = copy_catalog(base_catalog, tmp_path / "cat")
    cat = Catalog(cat_path)
    recipe = parse_recipe(_one_target_recipe(cat_path), "one-run")
    the_plan = prepare(cat, recipe)
    (job,) = the_plan.todo
    outcomes = compute_batch(cat_path, recipe, the_plan.pair_ids(), the_plan.todo)
    assert [o.status for o in outcomes] == ["computed"]

    holder, release = _hold_lock(procs, cat_path, tmp_path)
    monkeypatch.setenv("MANA_LOCK_TIMEOUT_S", "0.3")
    waits: list[str] = []
    t0 = time.monotonic()
    with pytest.raises(CommitAbandoned) as info:
        commit_patiently(cat, the_plan, outcomes, patience=1.0, on_wait=waits.append)
    assert 1.0 <= time.monotonic() - t0 < 10
    message = str(info.value)
    assert f"pid {holder.pid}" in message and "rerun to commit them without recomputing" in message
    assert waits and all(f"pid {holder.pid}" in w for w in waits)
    assert cat.table().num_rows == N_SAMPLES + COPIES * len(TARGET_CLIPS)  # nothing committed

    release.touch()
    assert holder.wait(timeout=WAIT_S) == 0
    rerun = prepare(Catalog(cat_path), recipe)
    assert [j.target for j in rerun.todo] == [job.target]
    again = compute_batch(cat_path, recipe, rerun.pair_ids(), rerun.todo)
    assert [o.status for o in again] == ["cached"]  # not computed again
    ids = commit_patiently(Catalog(cat_path), rerun, again)
    assert list(ids) == [job.target]
    assert prepare(Catalog(cat_path), recipe).todo == []
