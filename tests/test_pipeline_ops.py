"""The enrich pipeline in operation: real Prefect, real processes, real files, no mocks.

- SIGKILL a `mana enrich` mid-run: the catalog stays consistent, the rerun finishes exactly
  the rest (reusing the results it finds in CAT/cache/results) and ends with the same B'
  clips, bit for bit, as a clean run in another catalog.
- A real dask cluster (`dask scheduler` and two `dask worker` processes on 127.0.0.1) shares
  the catalog's path, both workers compute, every B' is committed once, and the clips are the
  process pool's.
- The nightly deployment carries its schedule and parameters; `mana serve` against a real
  `prefect server` runs it on schedule and the catalog gets the derived clips.

Every subprocess gets its own environment dict (PREFECT_* scrubbed from the parent's, then set
explicitly), so nothing set here reaches other tests. Every wait is bounded; every process
started here is ended in a teardown, by pid or by the process group it was started in.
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
import uuid
from pathlib import Path

import numpy as np
import psutil
import pytest
from catalogs import COPIES, N_SAMPLES, N_TARGETS, RECIPE, TARGET_CLIPS, copy_catalog, sample_catalog
from subprocs import BIN, MANA, WAIT_S, Procs, child_env, signal_group

from catalog.enrich import prepare
from catalog.fsck import fsck
from catalog.identity import motion_digest
from catalog.recipe_parse import load_recipe
from catalog.store import Catalog

DASK = shutil.which("dask", path=str(BIN)) or "dask"
SERVED = ("walk_normal_001", "walk_elderly_001", "wave-right-hand_normal_001", "raise-up-right-hand_normal_001")


# -- processes ------------------------------------------------------------------------------


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _enrich_args(cat: Path, *extra) -> list:
    return [MANA, "enrich", "--catalog", cat, "--recipe", RECIPE, "--format", "json", *extra]


# -- data -----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def base_catalog(crowded) -> Path:
    """The sample clips plus perturbed copies of the five the recipe targets (conftest's
    ``crowded``: copied before anything is run on it)."""
    the_plan = prepare(Catalog(crowded), load_recipe(RECIPE))
    assert len(the_plan.todo) == N_TARGETS and not the_plan.done
    return crowded


def _derived(cat: Path) -> dict[str, dict]:
    """Derived rows by clip id."""
    rows = Catalog(cat).table().to_pylist()
    return {r["clip_id"]: r for r in rows if r["kind"] == "derived"}


def _by_target(rows: dict[str, dict]) -> dict[str, tuple[str, str]]:
    """target clip id -> (B' clip id, B' digest)."""
    out = {}
    for cid, r in rows.items():
        (b,) = [p["clip_id"] for p in r["parents"] if p["role"] == "b"]
        out[b] = (cid, r["digest"])
    return out


@pytest.fixture(scope="module")
def reference(base_catalog, prefect_server, tmp_path_factory) -> tuple[Path, dict]:
    """A clean run of the recipe on a copy of the base catalog, as a user with a server runs it
    (default runner: threads at this size; default batch size), that the killed, dask and
    process-pool runs are compared with: (its catalog, its JSON summary). Read only."""
    tmp = tmp_path_factory.mktemp("reference")
    ref = copy_catalog(base_catalog, tmp / "catalog")
    env = child_env(PREFECT_API_URL=prefect_server, PREFECT_HOME=str(tmp / "prefect-home"))
    ps = Procs(tmp)
    try:
        clean = ps.json(ps.start("clean", _enrich_args(ref), env), "clean")
    finally:
        ps.close()
    assert clean["computed"] == N_TARGETS and clean["failed"] == 0 and clean["cached"] == 0
    assert clean["task_runner"] == "ThreadPoolTaskRunner"  # `--runner local` on a small job
    assert clean["prefect"]["api"] == prefect_server
    assert len(_derived(ref)) == N_TARGETS  # every B' is a distinct clip
    assert fsck(Catalog(ref)).clean
    return ref, clean


# -- the Prefect server (``prefect_server``, conftest.py) ------------------------------------


def _api(url: str, path: str, body: dict | None = None):
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(url + path, data=data, headers={"Content-Type": "application/json"})
    with urllib.request.urlopen(req, timeout=10) as r:
        return json.loads(r.read())


# -- kill a run mid-way ---------------------------------------------------------------------


def _parts(cat: Path) -> set[str]:
    return {n for n in os.listdir(cat / "index") if n.startswith("part-")}


def _cache_keys(cat: Path) -> set[str]:
    return {p.stem for p in (cat / "cache" / "results").rglob("*.npz") if not p.name.startswith(".tmp-")}


# Threads and a process pool are told of the Ctrl-C differently (the pool's workers leave it to
# the command and must be stopped mid-batch), so each is run; the pool under a load of 4 busy
# processes only: that is where its workers were once joined on their batches (16 s on 2
# cores), and an idle machine exercises the same code with a timing easier to meet.
# Alone: under pytest-xdist no other test adds its own load to the one chosen here.
@pytest.mark.alone
@pytest.mark.parametrize("runner, load", [("threads", 0), ("processes", 4)])
def test_ctrl_c_ends_an_enrich_at_once_keeping_what_it_committed(
    base_catalog, warm_prefect, procs, tmp_path, runner, load
):
    """A Ctrl-C in the terminal (SIGINT to the command's process group): the command ends with one
    line and status 130, not tracebacks of a temporary Prefect API that the same Ctrl-C stopped
    nor Prefect's "Crash detected!"; at once, even with ``load`` busy processes on the machine
    (its pool's workers, which leave Ctrl-C to the command, were joined on their batches: 16 s at a
    load of 4 on 2 cores); its record says so; nothing of its family is left; the catalog is
    whole; a rerun does the rest."""
    cat = warm_prefect(copy_catalog(base_catalog, tmp_path / runner))
    ingest_parts = _parts(cat)
    args = _enrich_args(cat, "--batch-size", "2", "--runner", runner)
    p = procs.start("interrupted", args, child_env(), ctrl_c=True)
    deadline = time.monotonic() + WAIT_S
    while not _parts(cat) - ingest_parts:  # workers are up and mid-run
        assert p.poll() is None, f"enrich ended before its first commit:\n{procs.output('interrupted')[1][-3000:]}"
        assert time.monotonic() < deadline, "no derived commit within the time limit"
        time.sleep(0.01)
    busy = [procs.start(f"busy-{i}", [sys.executable, "-c", "while True: pass"], child_env()) for i in range(load)]
    if busy:
        time.sleep(1.0)  # the workers are mid-batch, on a loaded machine
    family = procs.descendants(p)
    assert any("flows.local_api" in " ".join(c.cmdline()) for c in family)  # the API's keeper
    signal_group(p, signal.SIGINT)
    t0 = time.monotonic()
    rc, out, err = procs.wait(p, "interrupted")
    took = time.monotonic() - t0
    for b in busy:
        procs.stop(b, grace=5)
    assert rc == 130, err[-3000:]
    # A target's warning (the run's one line per target with warnings) may come before the
    # Ctrl-C: it is the run's own output, not noise of the interruption.
    lines = [line for line in err.strip().splitlines() if "| WARNING | Flow run" not in line]
    assert lines[0].startswith("prefect: temporary local API"), err[-3000:]  # said before the run
    interrupted = "mana enrich: interrupted; what was committed stays, the same command does the rest"
    assert lines[1:] == [interrupted], err[-3000:]
    assert took < 15, f"ended {took:.1f} s after the Ctrl-C"
    _, alive = psutil.wait_procs(family, timeout=WAIT_S)
    assert alive == [], [" ".join(c.cmdline()) for c in alive]
    (record,) = [r for r in (cat / "runs").glob("*.json") if not r.name.startswith(".")]
    stopped = json.loads(record.read_text())
    assert stopped["status"] == "failed" and stopped["error"] == "interrupted (Ctrl-C)"
    assert set(stopped["clips"]) <= set(_derived(cat))
    done = _derived(cat)
    assert 1 <= len(done) < N_TARGETS
    assert fsck(Catalog(cat)).problems == []
    rerun = procs.json(procs.start("rerun", _enrich_args(cat), child_env()), "rerun")
    assert rerun["already_derived"] == len(done) and rerun["failed"] == 0
    assert rerun["computed"] + rerun["cached"] == N_TARGETS - len(done)


def test_killed_enrich_resumes_and_matches_a_clean_run(base_catalog, reference, warm_prefect, procs, tmp_path):
    cat = warm_prefect(copy_catalog(base_catalog, tmp_path / "killed"))
    keys = {j.key: j.target for j in prepare(Catalog(cat), load_recipe(RECIPE)).todo}
    assert len(keys) == N_TARGETS
    ingest_parts = _parts(cat)
    # Embedded Prefect (no PREFECT_API_URL), state in CAT/.prefect: the command as a user runs it.
    args = _enrich_args(cat, "--batch-size", "2")
    p = procs.start("killed", args, child_env())
    deadline = time.monotonic() + WAIT_S
    while not _parts(cat) - ingest_parts:  # the first derived commit (not its temporary file)
        assert p.poll() is None, f"enrich ended before its first commit:\n{procs.output('killed')[1][-3000:]}"
        assert time.monotonic() < deadline, "no derived commit within the time limit"
        time.sleep(0.002)
    procs.note_family()
    signal_group(p, signal.SIGKILL)  # the flow process and its temporary Prefect server
    assert p.wait(timeout=WAIT_S) == -signal.SIGKILL
    # Its record was written first and is left "running" (it never finished), naming at most
    # what it committed.
    (record,) = [r for r in (cat / "runs").glob("*.json") if not r.name.startswith(".")]
    killed = json.loads(record.read_text())
    assert killed["status"] == "running" and set(killed["clips"]) <= set(_derived(cat))

    # The catalog opens; whole batches of derived clips are committed; fsck finds no problem.
    done = _derived(cat)
    assert 1 <= len(done) < N_TARGETS, len(done)
    sizes = [sum(1 for r in done.values() if r["batch"] == b) for b in {r["batch"] for r in done.values()}]
    assert set(sizes) <= {1, 2} and sum(sizes) == len(done)  # one commit per batch of 2 (the 35th alone)
    assert {r["derivation_key"] for r in done.values()} <= set(keys)
    report = fsck(Catalog(cat))
    assert report.problems == [] and report.rows == N_SAMPLES + COPIES * len(TARGET_CLIPS) + len(done)
    repaired = fsck(Catalog(cat), repair=True)
    assert repaired.problems == [] and sorted(repaired.removed) == sorted(report.orphans)
    assert fsck(Catalog(cat)).clean

    # What the killed run computed but never committed is in the cache: the rerun reuses it.
    committed_keys = {r["derivation_key"] for r in done.values()}
    in_cache = (_cache_keys(cat) & set(keys)) - committed_keys
    rerun = procs.json(procs.start("rerun", args, child_env()), "rerun")
    remaining = N_TARGETS - len(done)
    assert rerun["failed"] == 0 and rerun["failures"] == []
    assert rerun["already_derived"] == len(done)
    assert rerun["computed"] + rerun["cached"] == remaining == len(rerun["clips"])
    assert rerun["cached"] == len(in_cache), (rerun, len(in_cache))
    record = json.loads((cat / "runs" / f"{rerun['run_id']}.json").read_text())
    cached_targets = {r["target"] for r in record["rows"] if r["status"] == "cached"}
    assert cached_targets == {keys[k] for k in in_cache}
    assert {r["target"] for r in record["rows"] if r["status"] == "already derived"} == {
        keys[r["derivation_key"]] for r in done.values()
    }
    print(f"\nkilled after {len(done)} of {N_TARGETS} committed; rerun: {rerun['computed']} computed, "
          f"{rerun['cached']} from the cache")  # fmt: skip

    # The clean single run in a second catalog built the same way (other batch size, via a server).
    ref, _ = reference
    resumed, reference = _derived(cat), _derived(ref)
    assert {c: r["digest"] for c, r in resumed.items()} == {c: r["digest"] for c, r in reference.items()}
    assert _by_target(resumed) == _by_target(reference)
    assert set(rerun["clips"]) | set(done) == set(reference)
    assert fsck(Catalog(cat)).clean and fsck(Catalog(ref)).clean
    some = sorted(resumed)[: min(4, len(resumed))]
    for cid in some:  # readable, and the data is what the digest says
        assert motion_digest(Catalog(cat).read_motion(cid)) == resumed[cid]["digest"]
        np.testing.assert_array_equal(Catalog(cat).read_motion(cid).channels, Catalog(ref).read_motion(cid).channels)


# -- dask -----------------------------------------------------------------------------------


def _analogize_tasks_on(address: str) -> int:
    """How many analogize-batch tasks the scheduler has seen finish (its task prefix)."""
    from distributed import Client

    def count(dask_scheduler) -> int:
        tp = dask_scheduler.task_prefixes.get("analogize_batch")
        return 0 if tp is None else int(tp.state_counts.get("memory", 0))  # times a task entered "memory"

    with Client(address, timeout=30) as c:
        return c.run_on_scheduler(count)


def _temporary_servers_under(pid: int) -> list[int]:
    """Prefect temporary API servers among the descendants of ``pid``: Prefect's own (uvicorn
    serving its app) or mana's keeper (flows/local_api.py, which serves it in-process)."""
    try:
        kids = psutil.Process(pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return []
    out = []
    for c in kids:
        try:
            cmd = " ".join(c.cmdline())
            if "prefect.server.api.server:create_app" in cmd or "flows.local_api" in cmd:
                out.append(c.pid)
        except psutil.Error:
            pass
    return out


def _start_cluster(procs, tmp_path: Path, workers: int) -> tuple[str, list[subprocess.Popen]]:
    """``dask scheduler`` and ``workers`` separate ``dask worker`` processes (one thread each, with
    their nannies) on 127.0.0.1, as a user starts them; the scheduler's address and the workers,
    once all of them have joined."""
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    # The cluster knows no Prefect API: the tasks use the one their flow's settings name.
    env = child_env(PREFECT_HOME=str(tmp_path / "worker-prefect-home"))
    sched = procs.start("scheduler", [DASK, "scheduler", "--host", "127.0.0.1", "--port", port, "--no-dashboard"], env)
    started = [
        procs.start(f"worker-{i}", [DASK, "worker", address, "--host", "127.0.0.1", "--nthreads", "1",
                                    "--no-dashboard", "--local-directory", tmp_path / f"dask-worker-{i}"], env)
        for i in range(workers)
    ]  # fmt: skip
    from distributed import Client

    deadline = time.monotonic() + 90
    while True:  # the scheduler may not listen yet
        assert sched.poll() is None, procs.output("scheduler")[1][-3000:]
        try:
            with Client(address, timeout=5) as client:
                client.wait_for_workers(workers, timeout=max(1.0, deadline - time.monotonic()))
                assert len(client.scheduler_info()["workers"]) == workers
            break
        except OSError:
            assert time.monotonic() < deadline, f"the dask cluster did not have {workers} workers within 90 s"
            time.sleep(0.5)
    procs.note_family()
    assert all(w.poll() is None for w in started)
    return address, started


def _tasks_per_worker(address: str) -> dict[str, int]:
    """Tasks each worker of the cluster has run, by worker address."""
    from distributed import Client

    with Client(address, timeout=30) as c:
        return c.run(lambda dask_worker: dask_worker.state.executed_count)


def _part_rows(cat: Path) -> list[dict]:
    """Every row of every committed index part, as the files hold them (``Catalog.table``
    keeps the first of a repeated clip id: a clip committed twice would not show there)."""
    import pyarrow.parquet as pq

    return [r for p in sorted((cat / "index").glob("part-*.parquet")) for r in pq.read_table(p).to_pylist()]


def test_a_dask_cluster_of_two_worker_processes_commits_every_result_once(base_catalog, procs, tmp_path):
    """`dask scheduler` and two `dask worker` processes, started as a user starts them: `mana
    enrich --address` shares the catalog's path with them, both work, every target's B' is
    committed once, and the clips are the process pool's, bit for bit."""
    address, workers = _start_cluster(procs, tmp_path, 2)
    # The run normal clip and its copies: 7 targets, in 4 batches of 2 (two per worker at a time).
    recipe = tmp_path / "runs-elderly.toml"
    recipe.write_text(RECIPE.read_text().replace('tags = ["style:normal"]', 'tags = ["style:normal", "content:run"]'))
    cats = {r: copy_catalog(base_catalog, tmp_path / r) for r in ("processes", "dask")}
    plan = prepare(Catalog(cats["dask"]), load_recipe(recipe))
    keys = {j.key: j.target for j in plan.todo}
    assert len(keys) == COPIES + 1

    def enrich(cat: Path, *extra) -> list:
        return [MANA, "enrich", "--catalog", cat, "--recipe", recipe, "--format", "json", "--batch-size", "2", *extra]

    # Each run starts its own temporary Prefect API and workers that import Prefect: on a loaded
    # machine that alone took more than WAIT_S.
    pool = procs.start("processes", enrich(cats["processes"], "--runner", "processes"), child_env())
    local = procs.json(pool, "processes", timeout=2 * WAIT_S)
    before = _tasks_per_worker(address)
    # Embedded Prefect (no PREFECT_API_URL anywhere): the workers report to the flow's own API.
    dask_run = procs.start("dask", enrich(cats["dask"], "--runner", "dask", "--address", address), child_env())
    remote = procs.json(dask_run, "dask", timeout=2 * WAIT_S)
    after = _tasks_per_worker(address)
    for s in (local, remote):
        assert (s["computed"], s["failed"], s["cached"]) == (len(keys), 0, 0), s
    assert remote["task_runner"] == "DaskTaskRunner" and local["task_runner"] == "ProcessPoolTaskRunner"
    # Both workers ran batches, and the cluster ran the run's 4 batches, no more.
    ran = {w: after[w] - before.get(w, 0) for w in after}
    assert len(ran) == 2 and min(ran.values()) >= 1 and sum(ran.values()) == 4, ran
    # Every B' committed once: one row in all the index parts for each target, under its
    # derivation key; no derivation record (no B' was found there already); one part per batch.
    rows = _part_rows(cats["dask"])
    derived = [r for r in rows if r["kind"] == "derived"]
    assert len({r["clip_id"] for r in rows}) == len(rows)
    assert sorted(r["derivation_key"] for r in derived) == sorted(keys)
    assert {r["clip_id"] for r in derived} == set(remote["clips"]) and len(remote["clips"]) == len(keys)
    assert len({r["batch"] for r in derived}) == 4
    assert Catalog(cats["dask"]).derivations().num_rows == 0
    # The same clips as the process pool's, bit for bit (digests), each made from its own target.
    assert _by_target(_derived(cats["dask"])) == _by_target(_derived(cats["processes"]))
    assert all(_b_of(r) == keys[r["derivation_key"]] for r in derived)
    procs.note_family()
    for w in workers:  # the workers started no temporary Prefect server of their own
        assert _temporary_servers_under(w.pid) == []
    assert fsck(Catalog(cats["dask"])).clean


def _b_of(row: dict) -> str:
    (b,) = [p["clip_id"] for p in row["parents"] if p["role"] == "b"]
    return b


def test_process_pool_gives_the_same_clips_as_threads(base_catalog, reference, warm_prefect, procs, tmp_path):
    # Embedded Prefect: the spawned workers report to the flow's temporary API. The threads run
    # it is compared with is ``reference`` (`--runner local`, threads at this size).
    cat = warm_prefect(copy_catalog(base_catalog, tmp_path / "processes"))
    out = procs.json(procs.start("processes", [*_enrich_args(cat), "--runner", "processes"], child_env()), "processes")
    assert out["task_runner"] == "ProcessPoolTaskRunner" and out["prefect"]["api"] == "temporary"
    assert out["computed"] == N_TARGETS and out["failed"] == 0
    ref, threads = reference
    assert _by_target(_derived(cat)) == _by_target(_derived(ref))
    # Nothing left to do: answered from the plan, no flow run (no new run record), exit 0.
    runs = sorted((cat / "runs").glob("*.json"))
    again = subprocess.run([*map(str, _enrich_args(cat))], env=child_env(), capture_output=True, text=True)
    assert again.returncode == 0, again.stderr
    noop = json.loads(again.stdout)
    assert (noop["computed"], noop["skipped"], noop["run_id"], noop["clips"]) == (0, N_TARGETS, None, [])
    assert sorted((cat / "runs").glob("*.json")) == runs
    dry = copy_catalog(base_catalog, tmp_path / "dry")
    listed = subprocess.run(
        [*map(str, _enrich_args(dry, "--dry-run"))], env=child_env(), capture_output=True, text=True
    )
    assert listed.returncode == 0, listed.stderr
    assert len(json.loads(listed.stdout)["would_compute"]) == N_TARGETS and not _derived(dry)


def test_local_runner_picks_by_the_job_size():
    from prefect.task_runners import ProcessPoolTaskRunner, ThreadPoolTaskRunner
    from prefect_dask import DaskTaskRunner

    from flows.runners import PROCESSES_FROM, RunnerError, task_runner

    assert isinstance(task_runner("local", None, 2, todo=PROCESSES_FROM - 1), ThreadPoolTaskRunner)
    big = task_runner("local", None, 2, todo=PROCESSES_FROM)
    assert isinstance(big, ProcessPoolTaskRunner) and big._max_workers == 2
    assert isinstance(task_runner("local", None, 3), ProcessPoolTaskRunner)  # size unknown: the batch default
    assert isinstance(task_runner("dask", "tcp://127.0.0.1:1", 2), DaskTaskRunner)
    with pytest.raises(RunnerError, match="--address needs --runner dask"):
        task_runner("processes", "tcp://127.0.0.1:1", 2)
    with pytest.raises(RunnerError, match="unknown runner 'gpu'"):
        task_runner("gpu", None, 2)


@pytest.mark.parametrize("address", ["tcp://[x", "tcp://host:99999", "nohost", "tcp://a\x1b:1", "tcp://" + "h" * 5000])
def test_a_scheduler_address_that_is_not_one_is_said_in_one_line(address):
    from flows.runners import RunnerError, address_host, check_runner

    with pytest.raises(RunnerError, match="is not a scheduler address") as e:
        check_runner("dask", address)
    assert len(str(e.value)) < 200 and "\n" not in str(e.value)
    assert address_host("tcp://10.0.0.5:8786") == "10.0.0.5" and address_host("localhost:8786") == "localhost"


# -- deployment and schedule ----------------------------------------------------------------


def test_nightly_deployment_carries_schedule_and_parameters(tmp_path):
    from prefect.client.schemas.schedules import CronSchedule, IntervalSchedule
    from prefect.exceptions import ParameterTypeError

    from flows.enrich import nightly

    params = {"catalog": str(tmp_path / "cat"), "recipes": str(tmp_path / "recipes"), "batch_size": 4, "workers": 2}
    assert type(nightly.task_runner).__name__ == "ProcessPoolTaskRunner"  # what a deployment runs on
    d = nightly.to_deployment(name="ops-nightly", cron="0 2 * * *", parameters=params)
    assert (d.name, d.flow_name, d.entrypoint) == ("ops-nightly", "nightly", "flows/enrich.py:nightly")
    assert len(d.schedules) == 1
    (s,) = d.schedules
    assert isinstance(s.schedule, CronSchedule) and s.schedule.cron == "0 2 * * *" and s.active
    assert d.parameters == params
    assert nightly.validate_parameters(d.parameters) == params | {"retry_failed": False}  # valid, defaults filled
    with pytest.raises(ParameterTypeError, match="recipes"):
        nightly.validate_parameters({"catalog": params["catalog"]})

    d5 = nightly.to_deployment(name="ops-5s", interval=5, parameters=params)
    (s5,) = d5.schedules
    assert isinstance(s5.schedule, IntervalSchedule) and s5.schedule.interval.total_seconds() == 5.0


def test_serve_runs_the_nightly_deployment_on_schedule(prefect_server, procs, tmp_path):
    # The recipe's example pair and two of its targets: what is served does not depend on how
    # many targets a run has, and each scheduled run computes two, not five.
    cat = sample_catalog(tmp_path, SERVED).root
    recipes = tmp_path / "recipes"
    recipes.mkdir()
    shutil.copy(RECIPE, recipes / RECIPE.name)
    targets = len(prepare(Catalog(cat), load_recipe(RECIPE)).todo)
    assert targets == 2
    name = f"ops-{uuid.uuid4().hex[:8]}"
    env = child_env(
        PREFECT_API_URL=prefect_server,
        PREFECT_HOME=str(tmp_path / "prefect-home"),
        PREFECT_RUNNER_POLL_FREQUENCY="2",
        # One run at a time: a second one at once would only wait for the first's catalog lock
        # while taking half of the 2 cores from it (five minutes to the first completed run
        # under load, with two).
        PREFECT_RUNNER_PROCESS_LIMIT="1",
    )
    serve = procs.start(
        "serve", [MANA, "serve", "--catalog", cat, "--recipes", recipes, "--interval", "5", "--name", name], env
    )
    # Runs are scheduled every 5 s, one at a time: on a loaded 2-core machine the first one
    # to complete has taken over two minutes, so this wait is longer than the others.
    deadline = time.monotonic() + 3 * WAIT_S
    deployment = None
    completed: list[dict] = []
    while not completed:
        assert serve.poll() is None, f"mana serve exited:\n{procs.output('serve')[1][-3000:]}"
        assert time.monotonic() < deadline, (
            f"no Completed run of nightly/{name} within {3 * WAIT_S:g} s:\n{procs.output('serve')[1][-3000:]}"
        )
        time.sleep(1.0)
        procs.note_family()
        if deployment is None:
            try:
                deployment = _api(prefect_server, f"/deployments/name/nightly/{name}")
            except OSError:  # 404 until serve has registered it
                continue
        runs = _api(prefect_server, "/flow_runs/filter", {"deployments": {"id": {"any_": [deployment["id"]]}}})
        bad = [r for r in runs if r["state_type"] in ("FAILED", "CRASHED")]
        assert not bad, f"{bad[0]['name']}: {bad[0]['state_name']}: {bad[0]['state'].get('message')}"
        completed = [r for r in runs if r["state_type"] == "COMPLETED"]
    procs.stop(serve)  # no flow run writes to the catalog while it is checked
    assert serve.poll() is not None

    # The deployment as registered: the interval schedule and the absolute paths.
    assert deployment["parameters"] == {"catalog": str(cat.resolve()), "recipes": str(recipes.resolve())}
    (sched,) = deployment["schedules"]
    assert sched["active"] and sched["schedule"]["interval"] == 5.0

    # The catalog has the recipe's B' clips, attributed to the deployment's flow runs.
    derived = _derived(cat)
    assert len(derived) == targets
    assert {r["recipe"] for r in derived.values()} == {"style-elderly"}
    assert {r["deployment_name"] for r in derived.values()} == {name}
    enrich_run = _api(prefect_server, f"/flow_runs/{next(iter(derived.values()))['flow_run_id']}")
    assert enrich_run["parent_task_run_id"] is not None  # the enrich subflow of a nightly run
    records = [json.loads(p.read_text()) for p in (cat / "runs").glob("*.json") if not p.name.startswith(".tmp-")]
    assert records and all(r["recipe"] == "style-elderly" and r["failed"] == 0 for r in records)
    report = fsck(Catalog(cat))  # a run stopped mid-commit may leave an orphan, nothing worse
    assert report.problems == [] and report.rows == len(SERVED) + targets
