"""Shared fixtures: the committed sample clips and, where present, the full developer set;
``procs``, the real processes a test starts (``subprocs.py``); and what is costly to make and
the same for every test, made once per session: a real `prefect server` (``prefect_server``:
one, its tests grouped on one pytest-xdist worker), the crowded catalog (``crowded``, copied by each test that
writes) and a Prefect home that the temporary API has already set up (``warm_prefect``), these
two made once for the whole run however many workers share it; a user cache of the session's
own (``user_cache``); and ``browser``, a headless Chromium per test module (``browser.py``).

`make test` runs the tests on pytest-xdist workers (``-n auto --dist loadgroup``): tests
sharing a module's costly fixture run on one worker (``pytest_collection_modifyitems``), and a
test marked ``alone`` runs with no other beside it (``pytest_runtest_protocol``)."""

from __future__ import annotations

import fcntl
import os
import shutil
import socket
import sqlite3
import subprocess
import sys
from collections.abc import Callable
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "data_samples"
SHARED = ROOT.parent / "shared" / "data_samples_src"
sys.path.insert(0, str(ROOT / "bench"))  # bench/quadruples.py: the scored quadruples
WORKER = os.environ.get("PYTEST_XDIST_WORKER")  # "gw0", "gw1"...: a pytest-xdist worker; None: a plain run


# -- beside other pytest-xdist workers -------------------------------------------------------


def pytest_configure(config):
    config.addinivalue_line(
        "markers",
        "alone: runs with no other test beside it, under pytest-xdist too (a time limit that a "
        "second busy test on the same 2 cores would make a coin toss)",
    )


@pytest.hookimpl(tryfirst=True)  # before pytest-xdist reads the groups off the items
def pytest_collection_modifyitems(config, items):
    """Under pytest-xdist (``--dist loadgroup``) the tests that use the `prefect server`
    (``prefect_server``) go to one worker, so one server runs (it costs CPU while it idles:
    ~7 s a minute measured), and the tests of a module that use the same module-scoped
    fixtures go to one worker, so each such fixture (a catalog with real enrich runs, a Prefect
    test harness) is made once, not once per worker that gets one of them."""
    if WORKER is None:  # a plain run; under xdist, the workers collect
        return
    for item in items:
        info = getattr(item, "_fixtureinfo", None)
        if info is None or item.get_closest_marker("xdist_group"):
            continue
        if "prefect_server" in item.fixturenames:
            item.add_marker(pytest.mark.xdist_group("prefect_server"))
            continue
        shared = sorted(n for n, defs in info.name2fixturedefs.items() if defs and defs[-1].scope == "module")
        if shared:
            item.add_marker(pytest.mark.xdist_group(f"{item.module.__name__}:{'+'.join(shared)}"))


def _run_dir(config) -> Path:
    """The folder the workers of this run share: the parent of each one's basetemp (what the
    ``tmp_path_factory`` fixture gives, read before any fixture is set up)."""
    return config._tmp_path_factory.getbasetemp().parent


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    """Under pytest-xdist each test, its fixtures' setup and teardown included, holds the run's
    turn lock: shared, or exclusive for a test marked ``alone``. Each first passes the
    turnstile, which an ``alone`` test holds while it waits for its turn: so the other
    workers' next tests wait behind it instead of keeping it waiting."""
    if WORKER is None:
        yield
        return
    run = _run_dir(item.config)
    alone = item.get_closest_marker("alone") is not None
    with open(run / "turnstile.lock", "a") as turnstile, open(run / "turn.lock", "a") as turn:
        fcntl.flock(turnstile, fcntl.LOCK_EX)
        try:
            fcntl.flock(turn, fcntl.LOCK_EX if alone else fcntl.LOCK_SH)
        finally:
            fcntl.flock(turnstile, fcntl.LOCK_UN)
        try:
            yield
        finally:
            fcntl.flock(turn, fcntl.LOCK_UN)


def made_once(tmp_path_factory, name: str, make: Callable[[Path], None]) -> Path:
    """A folder ``name`` that ``make(folder)`` fills, made once for the whole run: under
    pytest-xdist by the first worker that asks (the others wait for it, then read the same
    folder); in a plain run, in the session's own temporary folder. Its users only read it."""
    if WORKER is None:
        folder = tmp_path_factory.mktemp(name)
        make(folder)
        return folder
    run = tmp_path_factory.getbasetemp().parent
    folder, done = run / name, run / f"{name}.made"
    with open(run / f"{name}.lock", "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not done.exists():
            shutil.rmtree(folder, ignore_errors=True)  # left by a worker that died making it
            folder.mkdir()
            make(folder)
            done.touch()
    return folder


@cache
def _load(path: Path):
    from engine.bvh import read_bvh

    return read_bvh(path)


@pytest.fixture(scope="module")
def browser():
    """Headless Chromium (``browser.py``), one per test module; skipped where it is missing."""
    from browser import launched

    yield from launched()


@pytest.fixture(scope="session", autouse=True)
def user_cache(tmp_path_factory) -> Path:
    """XDG_CACHE_HOME for the session, inherited by every `mana` a test starts: the temporary
    API's template database (flows/local_api.py) is made there, not in the real user's
    ~/.cache. The session's first new catalog makes it; later ones copy it."""
    cache = tmp_path_factory.mktemp("user-cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("XDG_CACHE_HOME", str(cache))
        yield cache


@pytest.fixture(scope="session")
def clip():
    """clip("walk_normal_001") -> the Bandai sample Motion (read once per session)."""

    def get(label: str):
        return _load(SAMPLES / "bandai" / f"dataset-2_{label}.bvh")

    return get


@pytest.fixture(scope="session")
def cmu_clip():
    return _load(SAMPLES / "cmu" / "131_01.bvh")


@pytest.fixture
def procs(tmp_path):
    """A :class:`subprocs.Procs` logging to ``tmp_path``; every process it started is ended after."""
    from subprocs import Procs

    ps = Procs(tmp_path)
    try:
        yield ps
    finally:
        ps.close()


@pytest.fixture(scope="session")
def prefect_server(tmp_path_factory):
    """A real `prefect server start` on 127.0.0.1 with its own PREFECT_HOME, shared by the
    session (a start is 15-30 s here); its API URL. Tests tell their runs apart by id or by a
    name of their own, never by counting what the server holds."""
    import psutil
    from subprocs import WAIT_S

    from flows.prefect_env import start_server

    home = tmp_path_factory.mktemp("prefect-server")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.MonkeyPatch.context() as mp:  # start_server copies os.environ: scrub it for the child
        for k in [k for k in os.environ if k.startswith("PREFECT_")]:
            mp.delenv(k)
        mp.setenv("PREFECT_LOGGING_LEVEL", "WARNING")
        server = start_server(port, home)
    family = []
    try:
        yield f"http://127.0.0.1:{port}/api"
    finally:
        try:
            family = psutil.Process(server.pid).children(recursive=True)
        except psutil.NoSuchProcess:
            pass
        server.terminate()  # the server shares pytest's process group: end it by pid
        try:
            server.wait(timeout=30)
        except subprocess.TimeoutExpired:
            server.kill()
            server.wait(timeout=WAIT_S)
        for c in family:
            try:
                c.kill()
            except psutil.Error:
                pass


@pytest.fixture(scope="session")
def crowded(tmp_path_factory) -> Path:
    """``catalogs.crowded_catalog``, ingested once per run (``made_once``). Read it in place; a
    test that writes (or runs anything that may) works on ``catalogs.copy_catalog`` of it."""
    from catalogs import crowded_catalog

    return made_once(tmp_path_factory, "crowded", crowded_catalog) / "catalog"


def _migrated_prefect_home(folder: Path) -> None:
    """``folder/.prefect``: the Prefect home a first start of the temporary local API leaves."""
    from subprocs import WAIT_S, child_env

    template = folder / ".prefect"
    template.mkdir()
    start_stop = (
        "from prefect.server.api.server import SubprocessASGIServer\n"
        "s = SubprocessASGIServer()\n"
        "s.start(timeout=120)\n"
        "s.stop()\n"
    )
    made = subprocess.run(
        [sys.executable, "-c", start_stop],
        env=child_env(PREFECT_HOME=str(template)),
        capture_output=True,
        text=True,
        timeout=2 * WAIT_S,
    )
    assert made.returncode == 0, made.stderr[-3000:]
    with sqlite3.connect(template / "prefect.db") as db:  # the write-ahead log into the file
        db.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    db.close()
    for name in ("prefect.db-wal", "prefect.db-shm"):
        (template / name).unlink(missing_ok=True)
    assert (template / "memo_store.toml").is_file()  # the block types were registered


@pytest.fixture(scope="session")
def warm_prefect(tmp_path_factory):
    """``warm(cat)``: give catalog ``cat`` the Prefect home (CAT/.prefect) that a first run with
    the temporary local API leaves: its database migrated, its block types registered (made
    once per run, ``made_once``).

    A catalog's first embedded run creates and migrates prefect.db (117 migrations: ~10 s on
    2 idle cores, 30 s and more loaded); every later run starts on the migrated one. Tests that
    are about anything but that first start begin where a user's second run does. The first
    start itself is still run for real by the tests that do not take this (`mana demo`, the
    full-disk tests, the CLI's habits)."""
    template = made_once(tmp_path_factory, "prefect-home", _migrated_prefect_home) / ".prefect"

    def warm(cat: Path) -> Path:
        assert not (cat / ".prefect").exists(), cat
        shutil.copytree(template, cat / ".prefect")
        return cat

    return warm
