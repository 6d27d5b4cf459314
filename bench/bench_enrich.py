"""Benchmark the enrich pipeline: Prefect flow vs a plain engine loop on the same job.

Run by hand (several minutes on 2 cores):

    .venv/bin/python bench/bench_enrich.py                 # 1,000 targets (+ 250 for memory)
    .venv/bin/python bench/bench_enrich.py --targets 200 --small 50 --quick   # a smoke run
    .venv/bin/python bench/bench_enrich.py --pairs 4     # only loop/flow pairs, the overhead
    .venv/bin/python bench/bench_enrich.py --memory      # only the flow's memory, 250 vs 1,000

What it builds: a catalog with the Bandai examples of data_samples/ (walk normal / walk
elderly, take 001) and N targets: perturbed copies (tiny Gaussian noise on every channel) of
the Bandai clips of the shared developer set (/work/shared/data_samples_src, 168 clips), or of
data_samples/bandai when that set is absent, written as BVH and ingested with the tag
``bench:target`` that the benchmark recipe targets.

What it measures, each configuration in a fresh process on a fresh copy of the catalog:

- loop: ``engine.analogy.analogize`` over the same targets with the same example pair and
  recipe config, in a pool of 2 threads or 2 processes (B read from its shard as the plan names it, B' returned
  to the parent: what the pipeline's tasks do, minus Prefect and the commits).
- flow: ``flows.enrich.enrich`` on each runner of ``flows.runners`` (``processes``: Prefect's
  ProcessPoolTaskRunner, ``threads``: its ThreadPoolTaskRunner, ``dask``: a LocalCluster of 2
  worker processes), 2 workers, report off; then processes and threads with the HTML run report
  on (the default). Prefect's temporary API is started before the clock starts (its ~10 s
  startup is a per-process cost, reported separately with the CLI runs); the flow's wall time
  includes planning, task submission, worker start-up, commits, artifacts, the run record.
- the same at ``--small`` targets (loops and both local runners, adaptive batch, report on):
  where threads and processes cross, which sets ``flows.runners.PROCESSES_FROM``.
- warm rerun: the same flow again on the enriched catalog (nothing new to compute).
- the CLI: ``mana enrich`` cold and warm, whole process (imports, temporary server, shutdown).

CPU: user+system time of the process tree (sampled every 0.1 s with psutil, so exited
children count up to their last sample) ÷ wall ÷ 2 cores. Memory: ru_maxrss of the flow
process; the sampled peak RSS of its worker processes (the Prefect API server excluded).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from datetime import UTC, datetime
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from machine import cpu_model  # noqa: E402

BANDAI = ROOT / "data_samples" / "bandai"
SHARED = ROOT.parent / "shared" / "data_samples_src" / "bandai_namco_dataset2"
CORES = 2

RECIPE = """\
name = "bench-elderly"
description = "benchmark: the elderly style on every bench:target clip"

[examples]
a = ["content:walk", "style:normal"]
a_prime = ["content:walk", "style:elderly"]
pair_by = "take"

[targets]
tags = ["bench:target"]

[output]
set_tags = ["style:elderly"]
"""


# -- building the catalog -------------------------------------------------------------------


def pool_files() -> list[Path]:
    files = sorted(SHARED.glob("*.bvh")) if SHARED.is_dir() else []
    return files or sorted(BANDAI.glob("*.bvh"))


def build(work: Path, n: int) -> Path:
    """work/base-<n>: examples + n perturbed target clips (built once, then reused)."""
    import numpy as np

    from catalog.ingest import ingest
    from catalog.store import Catalog
    from engine.bvh import read_bvh, write_bvh
    from engine.motion import Motion

    base = work / f"base-{n}"
    if (base / "catalog.json").is_file() and (work / f"base-{n}.ok").exists():
        return base
    shutil.rmtree(base, ignore_errors=True)
    src = work / f"src-{n}"
    shutil.rmtree(src, ignore_errors=True)
    src.mkdir(parents=True)
    files = pool_files()
    motions = [read_bvh(f) for f in files]
    for i in range(n):
        m = motions[i % len(motions)]
        rng = np.random.default_rng(i)
        ch = m.channels + rng.normal(0.0, 1e-3, m.channels.shape)  # tiny: degrees / position units
        write_bvh(Motion(m.skeleton, ch, m.frame_time, m.name), src / f"t{i:04d}_{files[i % len(files)].stem}.bvh")
    cat = Catalog.create(base)
    r0 = ingest(cat, [BANDAI], workers=CORES)
    r1 = ingest(cat, [src], tags=["bench:target"], label_pattern=r"t(?P<copy>\d+)_.*", workers=CORES)
    assert not r0.failed and not r1.failed, (r0.failed, r1.failed)
    assert len(r1.added) == n, f"{len(r1.added)} distinct targets of {n}"
    (work / "bench-elderly.toml").write_text(RECIPE)
    (work / f"base-{n}.ok").touch()
    shutil.rmtree(src)
    return base


def fresh_copy(base: Path, dest: Path) -> Path:
    shutil.rmtree(dest, ignore_errors=True)
    shutil.copytree(base, dest, ignore=shutil.ignore_patterns(".prefect*", "lock", "runs"))
    return dest


# -- measuring (in the child) ---------------------------------------------------------------


class TreeSampler:
    """CPU seconds and peak RSS of this process and its descendants, sampled in a thread."""

    def __init__(self, interval: float = 0.1, extra: list[int] = ()):
        import psutil

        self.psutil = psutil
        self.me = psutil.Process()
        self.extra = [psutil.Process(pid) for pid in extra]  # not ours, sampled as workers
        self.interval = interval
        self.base: dict[int, float] = {}
        self.cpu: dict[int, float] = {}
        self.rss: dict[int, int] = {}
        self.role: dict[int, str] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _procs(self):
        out = [self.me]
        for p in [self.me, *self.extra]:
            try:
                out += ([p] if p is not self.me else []) + p.children(recursive=True)
            except self.psutil.Error:
                pass
        return out

    def _sample(self) -> None:
        for p in self._procs():
            try:
                with p.oneshot():
                    t = p.cpu_times()
                    self.cpu[p.pid] = t.user + t.system
                    self.rss[p.pid] = max(self.rss.get(p.pid, 0), p.memory_info().rss)
                    if p.pid not in self.role:
                        cmd = " ".join(p.cmdline())
                        self.role[p.pid] = (
                            "self" if p.pid == self.me.pid else "server" if "create_app" in cmd else "worker"
                        )
            except self.psutil.Error:
                pass

    def _run(self) -> None:
        while not self._stop.wait(self.interval):
            self._sample()

    def __enter__(self):
        self._sample()
        self.base = dict(self.cpu)
        self.rss = {}
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()
        self._sample()

    def cpu_seconds(self, role: str | None = None) -> float:
        return sum(v - self.base.get(pid, 0.0) for pid, v in self.cpu.items() if role in (None, self.role.get(pid)))

    def worker_rss(self) -> tuple[int, int]:
        """(largest, sum) of the worker processes' peak RSS, bytes."""
        peaks = [v for pid, v in self.rss.items() if self.role.get(pid) == "worker"]
        return (max(peaks), sum(peaks)) if peaks else (0, 0)


def _measure(fn, extra: list[int] = ()) -> tuple[object, dict]:
    with TreeSampler(extra=extra) as s:
        t0 = time.perf_counter()
        out = fn()
        wall = time.perf_counter() - t0
    big, total = s.worker_rss()
    cpu = s.cpu_seconds()
    return out, {
        "wall": wall,
        "cpu": cpu,
        "busy": cpu / wall / CORES,
        "worker_rss_max": big,
        "worker_rss_sum": total,
        "cpu_server": s.cpu_seconds("server"),  # the Prefect API server's share of ``cpu``
        "load": os.getloadavg()[0],
    }


def child_flow(a: dict) -> dict:
    from flows.prefect_env import prefect_environment

    cat = Path(a["catalog"])
    prefect_environment(cat)
    from flows.enrich import enrich
    from flows.local_api import use_local_api
    from flows.prefect_env import silence_shutdown_noise
    from flows.runners import task_runner

    silence_shutdown_noise()
    prof = _instrument()
    t0 = time.perf_counter()
    use_local_api()  # the temporary API starts before the clock of the phases starts
    api_start = time.perf_counter() - t0
    results = {"api_start": api_start}

    def run():
        runner = task_runner(a["runner"], a.get("address"), CORES)
        return enrich.with_options(task_runner=runner)(str(cat), a["recipe"], a["batch"], report=a["report"])

    if a.get("memory"):  # the memory mode: Python's heap traced in the flow's process
        import tracemalloc

        tracemalloc.start()
    for phase in ["cold", *(["warm"] if a.get("warm") else [])]:
        prof.clear()
        summary, m = _measure(run, a.get("extra_pids", []))
        counts = ("computed", "cached", "skipped", "failed")  # the flow returns its RunSummary
        m |= {k: summary[k] if isinstance(summary, dict) else getattr(summary, k) for k in counts} | dict(prof)
        results[phase] = m
    if a.get("memory"):
        results["heap_after"], results["heap_peak"] = tracemalloc.get_traced_memory()
    results["maxrss_self"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    return results


def _instrument() -> dict:
    """Time, in the flow's process, the commits, the run record and the run report, and count
    index refreshes (``Catalog.table`` after new parts appeared: it reads only those). Per call
    as well as in total (``<name>_ms``: a list, in call order), so that a cost growing with the
    run shows as the last batches' times against the first ones'."""
    import catalog.enrich as ce
    import catalog.runfolders as rf
    import catalog.runs as cr
    from catalog.store import Catalog

    prof: dict = {}

    def timed(fn, name, each: bool = True):
        def wrapper(*args, **kw):
            t = time.perf_counter()
            try:
                return fn(*args, **kw)
            finally:
                dt = time.perf_counter() - t
                prof[name + "_s"] = prof.get(name + "_s", 0.0) + dt
                prof[name + "_n"] = prof.get(name + "_n", 0) + 1
                if each:
                    prof.setdefault(name + "_ms", []).append(round(1000 * dt, 2))

        return wrapper

    commit = timed(ce.commit_outcomes, "commit_outcomes")  # what commit_patiently calls

    def sampled(*args, **kw):  # the flow process's RSS after each commit, bytes
        out = commit(*args, **kw)
        pages = int(Path("/proc/self/statm").read_text().split()[1])
        prof.setdefault("rss_after_commit", []).append(pages * os.sysconf("SC_PAGE_SIZE"))
        return out

    ce.commit_outcomes = sampled
    Catalog.commit = timed(Catalog.commit, "store_commit")
    cr.RunSummary.to_json = timed(cr.RunSummary.to_json, "record_json")
    rf.RunFolders.write_run_record = timed(rf.RunFolders.write_run_record, "record_write")
    table = Catalog.table

    def counted(self):
        key = tuple(p.name for p in self.records.parts())
        if self._index_cache is None or self._index_cache[0] != key:
            prof["index_reads"] = prof.get("index_reads", 0) + 1
            prof["index_parts_read"] = prof.get("index_parts_read", 0) + len(key)
            return timed(table, "index_refresh")(self)
        return table(self)

    Catalog.table = counted
    ce.analogize = timed(ce.analogize, "engine", each=False)  # engine calls made in this process (threads)
    import flows.enrich as fe  # the streamed report: each target as its batch commits, then the page
    from viz.report import ReportWriter

    if hasattr(fe, "add_target"):
        fe.add_target = timed(fe.add_target, "report_target", each=False)
    if hasattr(ReportWriter, "close"):
        ReportWriter.close = timed(ReportWriter.close, "report_close")
    return prof


_CAT = None  # the loop's per-process catalog and example motions (set by _loop_init)
_EX: tuple[list, list] = ([], [])


def _loop_init(catalog: str, pairs: list[tuple[str, str]]) -> None:
    from catalog.store import Catalog

    global _CAT, _EX
    _CAT = Catalog(catalog)
    _EX = ([_CAT.read_motion(x) for x, _ in pairs], [_CAT.read_motion(y) for _, y in pairs])


def _loop_one(target: tuple[str, str, str], config):
    from engine.analogy import analogize

    try:  # B read as the pipeline's workers read it: straight from the shard its plan names
        r = analogize(_EX[0], _EX[1], _CAT.read_at(*target), config)
    except (ValueError, OSError) as e:  # as compute_batch: a failed target is reported, not raised
        return str(e).splitlines()[0] if str(e) else type(e).__name__
    return r.motion.channels


def child_loop(a: dict) -> dict:
    from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
    from multiprocessing import get_context

    from catalog.enrich import prepare
    from catalog.recipes import load_recipe
    from catalog.store import Catalog

    recipe = load_recipe(a["recipe"])
    the_plan = prepare(Catalog(a["catalog"]), recipe)
    targets = [(j.target, j.shard, j.skeleton_id) for j in the_plan.todo]
    pairs = the_plan.pair_ids()
    config = recipe.config()

    def run():
        if a["pool"] == "threads":
            _loop_init(a["catalog"], pairs)  # one catalog for both threads: reads are per call
            pool = ThreadPoolExecutor(CORES)
        else:
            pool = ProcessPoolExecutor(
                CORES, mp_context=get_context("forkserver"), initializer=_loop_init, initargs=(a["catalog"], pairs)
            )
        with pool:  # B' comes back (as a task's result once did) and is dropped: memory stays flat
            return [isinstance(o, str) for o in pool.map(_loop_one, targets, [config] * len(targets), chunksize=8)]

    out, m = _measure(run)
    assert len(out) == len(targets)
    m["failed"] = sum(out)
    m["computed"] = len(out) - m["failed"]
    return {"cold": m, "maxrss_self": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024}


def child_commits(a: dict) -> dict:
    """The flow's per-batch work in its own process, without Prefect or the engine: each batch
    of the plan's targets, B read from its shard and nudged (so every "B'" is a new clip), is
    committed by ``commit_outcomes`` as the flow commits it, added to the run's summary and its
    record saved; each step timed per batch. What grows with the catalog or the run shows as
    the last batches' times against the first ones'."""
    import numpy as np

    import catalog.enrich as ce  # its commit_outcomes, as _instrument times it
    from catalog.enrich import Outcome, batches, prepare
    from catalog.recipes import load_recipe
    from catalog.runs import RunSummary, save_run
    from catalog.store import Catalog

    prof = _instrument()
    cat = Catalog(a["catalog"])
    t0 = time.perf_counter()
    the_plan = prepare(cat, load_recipe(a["recipe"]))
    plan_s = time.perf_counter() - t0
    summary = RunSummary.planned(the_plan, "bench-commits")
    summary.start(os.getpid(), "bench")
    info = {"flow_run_id": None, "flow_run_name": "bench", "mana_version": None, "git_commit": None}
    read_s, add_ms, save_ms = 0.0, [], []
    t0 = time.perf_counter()
    for jobs in batches(the_plan.todo, 50):
        t = time.perf_counter()
        outcomes = []
        for j in jobs:
            b = cat.read_at(j.target, j.shard, j.skeleton_id)
            ch = b.channels + np.float64(1e-4)  # a new clip, of B's shape and frame time
            outcomes.append(Outcome(j, "computed", ch, b.frame_time, skeleton=b.skeleton, name=b.name))
        read_s += time.perf_counter() - t
        ids = ce.commit_outcomes(cat, the_plan, outcomes, info)
        t = time.perf_counter()
        for o in outcomes:
            summary.add(o, ids.get(o.job.target), the_plan.name_of(o.job.target))
        add_ms.append(1000 * (time.perf_counter() - t))
        t = time.perf_counter()
        save_run(cat, summary)
        save_ms.append(round(1000 * (time.perf_counter() - t), 2))
    total = time.perf_counter() - t0
    assert summary.computed == len(the_plan.todo), (summary.computed, len(the_plan.todo))
    return {"targets": len(the_plan.todo), "plan_s": plan_s, "total_s": total, "read_s": read_s,
            "summary_add_ms": add_ms, "save_run_ms": save_ms, "maxrss_self": _maxrss(), **prof}  # fmt: skip


def _maxrss() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def child_index(a: dict) -> dict:
    """A cold read of the index (a new Catalog), with and without its snapshot, and the
    snapshot's writing: each once, in a process of its own."""
    from catalog.store import Catalog

    root = Path(a["catalog"])
    for old in (root / "cache").glob("index-*.arrow"):
        old.unlink()
    out = {}
    t = time.perf_counter()
    table = Catalog(root).table()  # no snapshot: every part read and checked, then the snapshot written
    out["cold_no_snapshot_s"] = time.perf_counter() - t
    out["rows"], out["parts"] = table.num_rows, len(list((root / "index").glob("part-*.parquet")))
    out["snapshot"] = bool(list((root / "cache").glob("index-*.arrow")))  # only from SNAPSHOT_ROWS rows
    t = time.perf_counter()
    Catalog(root).table()
    out["cold_from_snapshot_s"] = time.perf_counter() - t
    cat = Catalog(root)
    t = time.perf_counter()
    cat.snapshots.write(tuple(p.name for p in cat.records.parts()), table, cat._records_of(cat.records.parts()))
    out["snapshot_write_s"] = time.perf_counter() - t
    return out


def child(argv: str) -> None:
    a = json.loads(argv)
    modes = {"flow": child_flow, "loop": child_loop, "commits": child_commits, "index": child_index}
    out = modes[a["mode"]](a)
    print("BENCH-RESULT " + json.dumps(out), flush=True)


def per_batch(r: dict, k: int = 10) -> str:
    """One run's memory and its per-batch costs in the flow's process, the first ``k`` batches'
    median against the last ``k``'s: a cost that grows with the run shows as end > start."""
    parts = [f"maxrss {mib(r['maxrss_self'])} MiB, workers peak {mib(r['worker_rss_max'])} MiB"]
    if "rss_after_commit" in r:
        rss = r["rss_after_commit"]
        parts.append(f"RSS after commit 1 {mib(rss[0])} → last {mib(rss[-1])} MiB")
    names = ("commit_outcomes", "store_commit", "index_refresh", "record_json", "record_write", "summary_add",
             "save_run")
    for name in names:
        ms = r.get(name + "_ms")
        if ms:
            head, tail = statistics.median(ms[:k]), statistics.median(ms[-k:])
            parts.append(f"{name} {len(ms)}× {sum(ms) / 1000:.1f} s, {head:.1f} → {tail:.1f} ms")
    if "tasks_per_worker" in r:
        tasks = sorted(r["tasks_per_worker"].values())
        parts.append(f"tasks per worker {tasks}, cluster up in {r['cluster_start']:.1f} s")
    return "; ".join(parts)


@contextlib.contextmanager
def _nothing():
    yield None


class ExternalCluster:
    """A dask.distributed cluster started as a user starts one: ``dask scheduler`` and two
    ``dask worker`` processes (one thread each, each with its nanny), on 127.0.0.1, each in a
    session of its own; ended (SIGTERM, then SIGKILL) on leaving."""

    def __init__(self, work: Path, workers: int = CORES):
        self.work, self.workers = work, workers
        self.procs: list[subprocess.Popen] = []

    def __enter__(self) -> ExternalCluster:
        import socket

        from distributed import Client

        dask = shutil.which("dask", path=str(Path(sys.executable).parent)) or "dask"
        with socket.socket() as sock:
            sock.bind(("127.0.0.1", 0))
            port = sock.getsockname()[1]
        self.address = f"tcp://127.0.0.1:{port}"
        env = _env() | {"PREFECT_HOME": str(self.work / "dask-prefect-home")}  # the tasks use the flow's API
        t0 = time.perf_counter()
        logs = self.work / "dask-logs"
        logs.mkdir(exist_ok=True)

        def start(name: str, args: list) -> None:
            with open(logs / f"{name}.log", "w") as log:
                self.procs.append(subprocess.Popen([dask, *args], cwd=self.work, env=env, stdout=log,
                                                   stderr=subprocess.STDOUT, start_new_session=True))  # fmt: skip

        try:
            start("scheduler", ["scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"])
            for i in range(self.workers):
                start(f"worker-{i}", ["worker", self.address, "--host", "127.0.0.1", "--nthreads", "1",
                                      "--no-dashboard", "--local-directory", str(self.work / f"dask-{i}")])  # fmt: skip
            deadline = time.monotonic() + 120
            while True:
                try:
                    with Client(self.address, timeout=10) as c:
                        c.wait_for_workers(self.workers, timeout=max(1.0, deadline - time.monotonic()))
                    break
                except OSError:
                    if time.monotonic() > deadline or any(p.poll() is not None for p in self.procs):
                        raise SystemExit(f"the dask cluster did not start; see {logs}") from None
                    time.sleep(0.5)
        except BaseException:
            self.__exit__()
            raise
        self.started_in = time.perf_counter() - t0
        self.pids = [p.pid for p in self.procs]
        return self

    def tasks_per_worker(self) -> dict[str, int]:
        """Tasks each worker has run (``WorkerState.executed_count``), by worker address."""
        from distributed import Client

        with Client(self.address, timeout=30) as c:
            return c.run(lambda dask_worker: dask_worker.state.executed_count)

    def __exit__(self, *exc) -> None:
        import signal

        for p in reversed(self.procs):
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGTERM)
        for p in reversed(self.procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                pass
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGKILL)
            p.wait()


# -- the parent -----------------------------------------------------------------------------


def _run(cmd: list, log: Path) -> tuple[float, subprocess.CompletedProcess]:
    """Run a process with this checkout's code and no inherited Prefect/Dask settings; its
    wall time, and its output (also kept in ``log``)."""
    t0 = time.perf_counter()
    p = subprocess.run(cmd, cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=1800)
    wall = time.perf_counter() - t0
    log.write_text(p.stdout + "\n--- stderr ---\n" + p.stderr)
    return wall, p


def run_child(args: dict, log: Path) -> dict:
    process, p = _run([sys.executable, __file__, "--child", json.dumps(args)], log)
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith("BENCH-RESULT ")]
    if p.returncode != 0 or not lines:
        raise SystemExit(f"child {args} failed ({p.returncode}); see {log}\n{p.stderr[-2000:]}")
    out = json.loads(lines[-1][len("BENCH-RESULT ") :])
    out["process"] = process
    return out


def _env() -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PREFECT_", "DASK_"))}
    return env | {"PYTHONPATH": str(ROOT), "PREFECT_SERVER_ANALYTICS_ENABLED": "false"}


def run_cli(cat: Path, recipe: Path, log: Path) -> tuple[float, dict]:
    # `python -m mana.cli` with PYTHONPATH: this checkout's code, whatever is installed
    cmd = [sys.executable, "-m", "mana.cli", "enrich", "--catalog", cat, "--recipe", recipe, "--format", "json"]
    wall, p = _run(cmd, log)
    if p.returncode not in (0, 1):  # 1: some targets failed (reported in the summary)
        raise SystemExit(f"mana enrich failed ({p.returncode}); see {log}")
    return wall, json.loads(p.stdout)


def mib(b: float) -> str:
    return f"{b / 2**20:.0f}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--targets", type=int, default=1000)
    ap.add_argument("--small", type=int, default=250, help="second catalog size, for memory")
    ap.add_argument(
        "--batches",
        default="auto",
        help="batch sizes, 'auto' for the flow's default (the first also gets warm reruns and the report)",
    )
    ap.add_argument("--runners", default="processes,threads,dask", help="flow task runners to compare")
    ap.add_argument("--work", type=Path, help="work folder (default: a temporary one, removed)")
    ap.add_argument("--quick", action="store_true", help="one batch size, no CLI runs")
    ap.add_argument(
        "--repeat", type=int, default=2, help="passes over the loops and the flow grid (the fastest is kept)"
    )
    ap.add_argument(
        "--pairs",
        type=int,
        default=0,
        help="only K back-to-back pairs (the engine loop on processes and the flow as `mana enrich` runs it: "
        "processes, default batches, report on; which runs first alternates), each pair's ratio: on a noisy "
        "shared machine the load changes less within a pair than across a series",
    )
    ap.add_argument(
        "--against",
        default="loop",
        choices=["loop", "threads", "dask", "external-dask"],
        help="with --pairs: the baseline of each pair, the engine loop or the same flow on this runner "
        "(its ratio is then processes ÷ that runner); external-dask: a `dask scheduler` and two "
        "`dask worker` processes started as a user would, for each pair (killed after it), the "
        "flow given the scheduler's address",
    )
    ap.add_argument(
        "--report",
        default="on",
        choices=["on", "off"],
        help="with --pairs: the flow's HTML run report (on: as `mana enrich` runs it)",
    )
    ap.add_argument(
        "--memory",
        action="store_true",
        help="only the flow's memory at --small and --targets targets (processes, default batches, report on): "
        "RSS after each commit, peak RSS, Python's heap (tracemalloc: slower, so no times)",
    )
    ap.add_argument(
        "--commits",
        action="store_true",
        help="only the flow's per-batch commit path at --targets targets, without Prefect or the engine "
        "(B nudged as B'), each step timed per batch; and a cold read of the index with and without its snapshot",
    )
    ap.add_argument("--json", type=Path, help="write all results here")
    ap.add_argument(
        "--merge", type=Path, nargs="+", metavar="JSON", help="report the fastest of several --json results"
    )
    ap.add_argument("--child", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        child(a.child)
        return 0
    if a.merge:
        print(report(merge([json.loads(p.read_text()) for p in a.merge]), a.batches.split(",")))
        return 0
    work = a.work or Path(tempfile.mkdtemp(prefix="bench-enrich-"))
    work.mkdir(parents=True, exist_ok=True)
    batches = a.batches.split(",")[: 1 if a.quick else None]
    runners = a.runners.split(",")
    started = datetime.now(UTC)
    t0 = time.perf_counter()
    base = build(work, a.targets)
    small = build(work, a.small) if not (a.pairs or a.commits) else None  # these run at --targets only
    recipe = work / "bench-elderly.toml"
    print(f"built catalogs in {time.perf_counter() - t0:.1f} s ({len(pool_files())} source clips)", flush=True)
    res: dict = {}

    def meta() -> dict:
        return {
            "date": started.strftime("%Y-%m-%d %H:%M UTC"),
            "cpu": cpu_model(),
            "cores": os.cpu_count(),
            "targets": a.targets,
            "small": a.small,
            "python": platform.python_version(),
            "repeat": a.repeat,
        }

    def go(label: str, args: dict, src: Path = base) -> dict:
        cat = fresh_copy(src, work / "run")
        out = run_child({**args, "catalog": str(cat), "recipe": str(recipe)}, work / f"{label}.log")
        out["walls"] = [*res.get(label, {}).get("walls", []), out["cold"]["wall"]]
        if label not in res or out["cold"]["wall"] < res[label]["cold"]["wall"]:
            res[label] = out  # on a shared machine the fastest pass is the least disturbed one
        else:
            res[label]["walls"] = out["walls"]
        if a.json:  # after every run: a long benchmark killed half-way keeps what it measured
            a.json.write_text(json.dumps({**res, "meta": meta()}, indent=2))
        c = out["cold"]
        print(
            f"{label:28s} wall {c['wall']:7.2f} s  busy {100 * c['busy']:5.1f}%  computed {c['computed']:5d}"
            f"  failed {c['failed']:3d}"
            f"  load {c['load']:.1f}" + (f"  warm {out['warm']['wall']:.2f} s" if "warm" in out else ""),
            flush=True,
        )
        return out

    if a.commits:
        cat = fresh_copy(base, work / "run")
        r = run_child({"mode": "commits", "catalog": str(cat), "recipe": str(recipe)}, work / "commits.log")
        ix = run_child({"mode": "index", "catalog": str(cat)}, work / "index.log")
        r["worker_rss_max"] = 0  # no workers
        print(f"{r['targets']} targets committed in {r['total_s']:.1f} s (B read in {r['read_s']:.1f} s)")
        print("  " + per_batch(r))
        snap = "from its snapshot" if ix["snapshot"] else "again (no snapshot below Catalog.snapshot_rows)"
        print(f"  index of {ix['rows']} rows in {ix['parts']} parts, cold: {ix['cold_no_snapshot_s']:.2f} s "
              f"from the parts, {ix['cold_from_snapshot_s']:.2f} s {snap}; "
              f"snapshot write {ix['snapshot_write_s']:.2f} s")  # fmt: skip
        if a.json:
            a.json.write_text(json.dumps({"meta": meta(), "commits": r, "index": ix}, indent=1))
        return 0
    if a.memory:
        print("| targets | batches committed | flow RSS after 1st commit MiB | after last commit MiB "
              "| flow peak RSS MiB | Python heap after the run MiB | Python heap peak MiB |")  # fmt: skip
        print("|---:|---:|---:|---:|---:|---:|---:|")
        out = {}
        for n, src in ((a.small, small), (a.targets, base)):
            args = {"mode": "flow", "runner": "processes", "batch": None, "report": True, "memory": True,
                    "recipe": str(recipe), "catalog": str(fresh_copy(src, work / "run"))}  # fmt: skip
            r = out[n] = run_child(args, work / f"memory-{n}.log")
            rss = r["cold"]["rss_after_commit"]
            print(f"| {r['cold']['computed']} | {len(rss)} | {mib(rss[0])} | {mib(rss[-1])} | {mib(r['maxrss_self'])} "
                  f"| {mib(r['heap_after'])} | {mib(r['heap_peak'])} |", flush=True)  # fmt: skip
        if a.json:
            a.json.write_text(json.dumps({"meta": meta(), "memory": out}, indent=1))
        return 0
    if a.pairs:
        base_args = {"mode": "loop", "pool": "processes", "recipe": str(recipe)}
        flow_args = {"mode": "flow", "runner": "processes", "batch": None, "report": a.report == "on",
                     "recipe": str(recipe)}  # fmt: skip
        if a.against != "loop":  # the flow on another runner as the baseline, same job
            base_args = flow_args | {"runner": a.against.removeprefix("external-")}
        pairs = []
        for k in range(a.pairs):
            runs = {}
            # Alternate which runs first, so that a load drifting over a series hits both sides.
            for name, args in (("baseline", base_args), ("flow", flow_args))[:: 1 if k % 2 == 0 else -1]:
                args = args | {"catalog": str(fresh_copy(base, work / "run"))}
                with ExternalCluster(work) if name == "baseline" and a.against == "external-dask" else _nothing() as c:
                    if c is not None:
                        args |= {"address": c.address, "extra_pids": c.pids}
                    out = run_child(args, work / f"pair{k}-{name}.log")
                    runs[name] = out["cold"] | {"maxrss_self": out["maxrss_self"]}
                    if c is not None:
                        runs[name] |= {"cluster_start": c.started_in, "tasks_per_worker": c.tasks_per_worker()}
                print(f"  {name}: {runs[name]['wall']:.2f} s; {per_batch(runs[name])}", flush=True)
                if a.json:  # after every run: a long series killed half-way keeps what it measured
                    a.json.write_text(json.dumps({"meta": meta(), "pairs": pairs, "partial": runs}, indent=1))
            ref, flow = runs["baseline"], runs["flow"]
            pairs.append({"baseline": ref, "flow": flow, "wall_ratio": flow["wall"] / ref["wall"],
                          "cpu_ratio": flow["cpu"] / ref["cpu"]})  # fmt: skip
            print(f"pair {k + 1}: {a.against} {ref['wall']:.2f} s ({ref['cpu']:.1f} CPU s), "
                  f"flow {flow['wall']:.2f} s "
                  f"({flow['cpu']:.1f} CPU s, busy {100 * flow['busy']:.0f}%, load {flow['load']:.1f}): "
                  f"flow ÷ {a.against} {pairs[-1]['wall_ratio']:.3f} wall, {pairs[-1]['cpu_ratio']:.3f} CPU",
                  flush=True)  # fmt: skip
            if a.json:
                a.json.write_text(json.dumps({"meta": meta(), "pairs": pairs}, indent=1))
        for key in ("wall_ratio", "cpu_ratio"):
            r = sorted(p[key] for p in pairs)
            print(f"median flow ÷ {a.against} ({key.split('_')[0]}) over {a.pairs} pairs: {statistics.median(r):.3f} "
                  f"(all: {', '.join(f'{x:.3f}' for x in r)})")  # fmt: skip
        return 0
    first = batches[0]
    for _ in range(max(1, a.repeat)):  # interleaved passes: a burst of load hits one run, not a series
        for pool in ("processes", "threads"):
            go(f"loop-{pool}", {"mode": "loop", "pool": pool})
        for runner in runners:
            for b in batches:
                args = {"mode": "flow", "runner": runner, "batch": _size(b), "report": False, "warm": b == first}
                go(f"flow-{runner}-b{b}", args)
    for runner in ("processes", "threads"):  # the default configuration: the report on
        go(f"flow-{runner}-b{first}-report", {"mode": "flow", "runner": runner, "batch": _size(first), "report": True})
    for _ in range(max(1, a.repeat)):  # the smaller job: where threads and processes cross
        for pool in ("processes", "threads"):
            go(f"small-loop-{pool}", {"mode": "loop", "pool": pool}, small)
        for runner in ("threads", "processes"):
            args = {"mode": "flow", "runner": runner, "batch": None, "report": True}
            go(f"small-{runner}-report", args, small)
    if not a.quick:
        cat = fresh_copy(base, work / "cli")
        cold, s1 = run_cli(cat, recipe, work / "cli-cold.log")
        warm, s2 = run_cli(cat, recipe, work / "cli-warm.log")
        res["cli"] = {"cold": cold, "warm": warm, "computed": s1["computed"], "warm_computed": s2["computed"]}
        print(f"cli cold {cold:.1f} s ({s1['computed']} computed), warm {warm:.1f} s ({s2['computed']})")
    res["meta"] = meta()
    if a.json:
        a.json.write_text(json.dumps(res, indent=2))
    print()
    print(report(res, batches))
    if not a.work:
        shutil.rmtree(work, ignore_errors=True)
    return 0


def _size(batch: str) -> int | None:
    return None if batch == "auto" else int(batch)


def merge(results: list[dict]) -> dict:
    """Several runs' results as one: per configuration the fastest cold run, all wall times."""
    out: dict = {"meta": dict(results[-1]["meta"])}
    out["meta"]["repeat"] = sum(r["meta"].get("repeat", 1) for r in results)
    out["meta"]["date"] = ", ".join(r["meta"]["date"] for r in results)
    for r in results:
        for label, v in r.items():
            if label in ("meta", "cli"):
                continue
            walls = [*out.get(label, {}).get("walls", []), *v.get("walls", [v["cold"]["wall"]])]
            if label not in out or v["cold"]["wall"] < out[label]["cold"]["wall"]:
                out[label] = dict(v)
            out[label]["walls"] = walls
        if "cli" in r:
            out["cli"] = r["cli"]
    return out


def report(res: dict, batches: list[str]) -> str:
    m = res["meta"]
    loop = min(res[k]["cold"]["wall"] for k in ("loop-processes", "loop-threads"))
    first = batches[0]
    lines = [
        f"{m['date']}, {m['cpu']}, {m['cores']} cores, Python {m['python']}. {m['targets']} targets "
        f"(perturbed copies of real clips; a few fail in the engine, as in both loop and flow). Loops and "
        f"flow grid: fastest of {m['repeat']} interleaved passes (all passes' wall times in the last column).",
        "",
        "| run | batch | wall s | flow ÷ loop | CPU busy (2 cores) | Prefect API CPU s | computed | commits in flow s "
        "| index refreshes in flow | flow maxrss MiB | workers peak RSS MiB (sum) | load avg | all passes s |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]

    def row(label: str, name: str, batch: str, phase: str = "cold", base: float = loop) -> None:
        r = res[label]
        c = r[phase]
        cold = r["cold"]["wall"]
        rel = f"{c['wall'] / base:.2f}" if phase == "cold" else f"{100 * c['wall'] / cold:.1f}% of cold"
        commits = f"{c['commit_outcomes_s']:.1f} ({c['commit_outcomes_n']})" if "commit_outcomes_s" in c else "-"
        reads = str(c.get("index_reads", "-"))
        server = f"{c['cpu_server']:.1f}" if "cpu_server" in c and "loop" not in label else "-"
        walls = ", ".join(f"{w:.1f}" for w in r.get("walls", [])) if phase == "cold" else ""
        lines.append(
            f"| {name} | {batch} | {c['wall']:.2f} | {rel} | {100 * c['busy']:.0f}% | {server} | {c['computed']} "
            f"| {commits} | {reads} | {mib(r['maxrss_self'])} | {mib(c['worker_rss_sum'])} | {c['load']:.1f} "
            f"| {walls} |"
        )

    row("loop-processes", "engine loop, 2 processes", "-")
    row("loop-threads", "engine loop, 2 threads", "-")
    names = {
        "processes": "flow, process pool (ProcessPoolTaskRunner, 2)",
        "threads": "flow, threads (ThreadPoolTaskRunner, 2)",
        "dask": "flow, dask LocalCluster (2 processes)",
    }
    for runner in [r for r in names if f"flow-{r}-b{first}" in res]:
        for b in batches:
            row(f"flow-{runner}-b{b}", names[runner], str(b))
        row(f"flow-{runner}-b{first}", f"{names[runner]}: warm rerun", str(first), "warm")
    for runner in ("processes", "threads"):
        row(f"flow-{runner}-b{first}-report", f"{names[runner]}, HTML run report on", str(first))
    lines += [
        "",
        f"A job of {m['small']} targets (adaptive batch size, report on): the loops and both local runners.",
        "",
        *lines[2:4],
    ]
    small_loop = min(res[k]["cold"]["wall"] for k in ("small-loop-processes", "small-loop-threads"))
    for pool in ("processes", "threads"):
        row(f"small-loop-{pool}", f"engine loop, 2 {pool}, {m['small']} targets", "-", base=small_loop)
    for runner in ("threads", "processes"):
        row(f"small-{runner}-report", f"{names[runner]}, {m['small']} targets", "auto", base=small_loop)
    for runner in ("processes", "threads"):
        rep = res[f"flow-{runner}-b{first}-report"]["cold"]
        plain = res[f"flow-{runner}-b{first}"]["cold"]
        lines += [
            "",
            f"HTML run report on, {names[runner]}, {m['targets']} targets: {rep['wall'] - plain['wall']:+.1f} s "
            f"wall vs report off; flow process peak RSS {mib(res[f'flow-{runner}-b{first}-report']['maxrss_self'])} "
            f"MiB vs {mib(res[f'flow-{runner}-b{first}']['maxrss_self'])} MiB.",
        ]
    if "cli" in res:
        c = res["cli"]
        lines += [
            "",
            f"`mana enrich` whole process (defaults: --runner local, adaptive batch, embedded Prefect, report on): "
            f"cold {c['cold']:.1f} s "
            f"({c['computed']} computed), warm rerun {c['warm']:.1f} s ({c['warm_computed']} computed, "
            f"{100 * c['warm'] / c['cold']:.0f}% of cold).",
        ]
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
