"""Shared fixtures: the committed sample clips and, where present, the full developer set;
``procs``, the real processes a test starts (``subprocs.py``); and what is costly to make and
the same for every test, made once per session: a real `prefect server` (``prefect_server``),
the crowded catalog (``crowded``, copied by each test that writes), a Prefect home that the
temporary API has already set up (``warm_prefect``) and a user cache of the session's own
(``user_cache``); and ``browser``, a headless Chromium per test module (``browser.py``)."""

from __future__ import annotations

import os
import shutil
import socket
import sqlite3
import subprocess
import sys
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "data_samples"
SHARED = ROOT.parent / "shared" / "data_samples_src"
sys.path.insert(0, str(ROOT / "bench"))  # bench/quadruples.py: the scored quadruples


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
    """``catalogs.crowded_catalog``, ingested once per session. Read it in place; a test that
    writes (or runs anything that may) works on ``catalogs.copy_catalog`` of it."""
    from catalogs import crowded_catalog

    return crowded_catalog(tmp_path_factory.mktemp("crowded"))


@pytest.fixture(scope="session")
def warm_prefect(tmp_path_factory):
    """``warm(cat)``: give catalog ``cat`` the Prefect home (CAT/.prefect) that a first run with
    the temporary local API leaves: its database migrated, its block types registered.

    A catalog's first embedded run creates and migrates prefect.db (117 migrations: ~10 s on
    2 idle cores, 30 s and more loaded); every later run starts on the migrated one. Tests that
    are about anything but that first start begin where a user's second run does. The first
    start itself is still run for real by the tests that do not take this (`mana demo`, the
    full-disk tests, the CLI's habits)."""
    from subprocs import WAIT_S, child_env

    template = tmp_path_factory.mktemp("prefect-home") / ".prefect"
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

    def warm(cat: Path) -> Path:
        assert not (cat / ".prefect").exists(), cat
        shutil.copytree(template, cat / ".prefect")
        return cat

    return warm
