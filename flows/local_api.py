"""Prefect's temporary local API, kept out of reach of the terminal's Ctrl-C, started first.

With no Prefect server configured, a run reports to Prefect's temporary API: a ``uvicorn``
process that Prefect would start as a child of the command, in its process group. A Ctrl-C in
the terminal goes to that whole group, so it stopped the API at the very moment the flow,
interrupted, wanted to tell the API it crashed: the command then spent over a minute retrying
a dead server and printed several tracebacks (measured: 71 s with worker processes, 86 s with
threads). So the API runs in a small keeper process in a session of its own, which Ctrl-C
does not reach: the interrupted flow records its end and the command exits.

Its start is most of a short run's time (importing Prefect's server: ~6 s of CPU here), so a
command starts the keeper before anything else (``start_local_api``), and plans, imports and
chooses its Prefect API while the keeper imports. The keeper touches nothing until it is told
to serve (``use_local_api``, once the run is sure to need it): it first resolves the user's
Prefect configuration as Prefect does, and exits when that names a server; a command that ends
without a run (nothing to compute, a user's server) ends it before it wrote anything.

Like Prefect's own temporary API, it is stopped when the command exits (after Prefect's last
log and event flushes, which run at exit too): told to stop when its pipe from the command
closes, however the command ends, it finishes on its own, without the command waiting for it
(``catalog.lifeline`` ends it too, if it lingers).
"""

from __future__ import annotations

import atexit
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

NEW_DB = 8 * 2**20  # a new prefect.db with its write-ahead log: 4.7 MB measured (Prefect 3)
HOME_ENV = "MANA_KEEPER_HOME"  # the temporary API's PREFECT_HOME, for the keeper
DEFAULTS_ENV = "MANA_KEEPER_ENV"  # the settings the command sets for it (JSON), unless the user has
SERVE = b"serve\n"  # the command's word to the keeper: the run needs the API

# How Prefect's ``SubprocessASGIServer`` starts its temporary server (Prefect 3).
SERVER_ENV = {"PREFECT_UI_ENABLED": "0", "PREFECT__SERVER_EPHEMERAL": "1", "PREFECT__SERVER_FINAL": "1"}
# Unless the user's settings say otherwise (by setting path): automations (the triggers and the
# actions they take) need someone to define them on an API that outlives a command; this one
# does not. Nor does it tell Prefect of its start over the network.
SERVER_DEFAULTS = {
    "PREFECT_SERVER_SERVICES_TRIGGERS_ENABLED": ("server.services.triggers", "enabled", "false"),
    "PREFECT_SERVER_ANALYTICS_ENABLED": ("server", "analytics_enabled", "false"),
}
# On a database at the template's migration (a copy of it, or one this Prefect made before): it
# needs no migrating (alembic reads Prefect's whole history to see that), and its block types
# are registered (Prefect loads every installed collection, prefect-dask's dask with it, only
# to see that).
REGISTERED = {
    "PREFECT_SERVER_REGISTER_BLOCKS_ON_START": ("server", "register_blocks_on_start", "false"),
    "PREFECT_SERVER_MEMOIZE_BLOCK_AUTO_REGISTRATION": ("server", "memoize_block_auto_registration", "false"),
}
MIGRATED = {"PREFECT_SERVER_DATABASE_MIGRATE_ON_START": ("server.database", "migrate_on_start", "false")}

_pending: subprocess.Popen | None = None  # a keeper started, not told to serve yet
_serving: subprocess.Popen | None = None  # a keeper told to serve


class LocalApiError(OSError):
    """Prefect's temporary API did not start: a failure of the machine (a port, the disk, its
    database), said in one line as the CLI says OSErrors."""


def keep() -> None:
    """(The keeper process.) Resolve the user's Prefect configuration; if it names a server, say
    ``configured`` and exit. Else import Prefect's server, and wait: told to serve, serve
    Prefect's temporary API in this process, print its URL on one line once it answers, and stop
    it when standard input ends; standard input ending first, exit having touched nothing. On
    failure, print ``error: ...`` and exit 1.

    Prefect's own ``SubprocessASGIServer`` would import Prefect's server here only to start
    another Python that imports it again: one import of the server and one process fewer when
    the keeper serves the same application, ``prefect.server.api.server:create_app`` as an
    ephemeral server, with uvicorn itself. Its socket is bound before the start, on a port the
    system chose: no port is taken twice.
    """
    import socket
    import threading

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    # The pipe to the command carries one line; what the server writes on standard output goes
    # where the command's errors go, not into a pipe nobody reads (a full pipe would stall it).
    to_command = os.fdopen(os.dup(1), "w")
    os.dup2(2, 1)
    # The server's libraries log through the root logger: SQLAlchemy's error for each request
    # cut short as the server stops (at the end of every interrupted run) is none of the user's.
    os.environ.setdefault("PREFECT_LOGGING_ROOT_LEVEL", "CRITICAL")
    try:
        from flows.prefect_env import configured_api

        if configured_api()[0]:  # the user's server: the command uses it
            _say(to_command, "configured")
            return
        os.environ.setdefault("PREFECT_HOME", os.environ[HOME_ENV])
        for k, v in json.loads(os.environ.get(DEFAULTS_ENV, "{}")).items():
            os.environ.setdefault(k, v)
        os.environ.update(SERVER_ENV)  # what Prefect's temporary server is started with
        db = _set_up(SERVER_DEFAULTS)
        import prefect.server.api.server  # noqa: F401 - most of the start, done before being asked
        import uvicorn
    except Exception as e:  # noqa: BLE001 - said to the command, which raises it as one line
        _say(to_command, "error: " + " ".join(str(e).split())[:500])
        sys.exit(1)
    if sys.stdin.buffer.readline() != SERVE:
        return  # no run: nothing was written
    # Told to stop from now on (standard input ending, or the lifeline's SIGTERM): stop serving,
    # let the server finish what it was sent, then exit.
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        new = db is not None and not db.exists()
        template = _from_template(db) if new else None
        if db is not None and db.exists() and _at_template_migration(db):
            _set_up(REGISTERED | MIGRATED)
        sock = socket.socket()
        sock.bind(("127.0.0.1", 0))
        config = uvicorn.Config(
            "prefect.server.api.server:create_app", factory=True, log_level="error", lifespan="on"
        )
        server = uvicorn.Server(config)
    except Exception as e:  # noqa: BLE001 - said to the command, which raises it as one line
        _say(to_command, "error: " + " ".join(str(e).split())[:500])
        sys.exit(1)
    url = f"http://127.0.0.1:{sock.getsockname()[1]}/api"

    def tell_and_wait() -> None:
        while not (server.started or server.should_exit or done.is_set()):
            time.sleep(0.05)
        if server.started:
            if new and template is None:
                _to_template(db)  # before the run writes to it: the template holds no run
            _say(to_command, url)
            threading.Thread(target=lambda: (sys.stdin.buffer.read(), stop.set()), daemon=True).start()
            stop.wait()
        server.should_exit = True

    done = threading.Event()
    threading.Thread(target=tell_and_wait, daemon=True).start()
    try:
        server.run(sockets=[sock])
    finally:
        done.set()
    if not server.started:
        _say(to_command, "error: its server's start-up failed (see its log above)")
        sys.exit(1)
    # Stopped: the database is closed with the server's lifespan; the interpreter's own teardown
    # (its modules, its threads) has nothing left to write.
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


def _set_up(defaults: dict[str, tuple[str, str, str]]) -> Path | None:
    """Set the settings of ``defaults`` the user's configuration does not set, and read the
    settings again; the temporary API's own database (``_own_database``)."""
    from prefect.context import refresh_global_settings_context
    from prefect.settings import get_current_settings

    settings = get_current_settings()
    for env, (path, field, value) in defaults.items():
        model = settings
        for part in path.split("."):
            model = getattr(model, part)
        if field not in model.model_fields_set:
            os.environ.setdefault(env, value)
    refresh_global_settings_context()
    return _own_database(Path(os.environ["PREFECT_HOME"]))


def _say(to_command, line: str) -> None:
    try:
        print(line, file=to_command, flush=True)
    except OSError:  # the command is gone
        pass


def _own_database(home: Path) -> Path | None:
    """The temporary API's SQLite database when it is Prefect's default one in ``home`` (not a
    database of the user's configuration, which mana leaves alone), else None."""
    from prefect.settings import get_current_settings

    url = get_current_settings().server.database.connection_url
    url = url.get_secret_value() if url is not None else None
    db = home / "prefect.db"
    return db if url in (None, f"sqlite+aiosqlite:///{db}") else None


def template_path() -> Path:
    """A migrated, empty Prefect database of this Prefect version, per user: a new catalog's
    temporary API starts from a copy of it rather than running Prefect's migrations (about as
    long as the rest of the API's start-up). Keyed on Prefect's version, whose migrations made it."""
    import prefect

    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return cache / "mana" / f"prefect-{prefect.__version__}.db"


def migration_of(db: Path) -> str | None:
    """The alembic revision a Prefect database is at, if it is a whole SQLite database that
    says one (SQLite's quick check of every page first: a cached file may be cut short or
    damaged), else None."""
    import sqlite3

    try:
        with open(db, "rb") as f:
            if f.read(16) != b"SQLite format 3\x00":
                return None
        con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
        try:
            if con.execute("PRAGMA quick_check").fetchone() != ("ok",):
                return None
            rows = con.execute("SELECT version_num FROM alembic_version").fetchall()
        finally:
            con.close()
    except (OSError, sqlite3.Error):
        return None
    return rows[0][0] if len(rows) == 1 and isinstance(rows[0][0], str) else None


def _at_template_migration(db: Path) -> bool:
    """Whether ``db`` is at the migration of this Prefect's template (so, at its head)."""
    import sqlite3

    head = migration_of(template_path())
    try:
        con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
        try:
            rows = con.execute("SELECT version_num FROM alembic_version").fetchall()
        finally:
            con.close()
    except sqlite3.Error:
        return False
    return head is not None and rows == [(head,)]


def _from_template(db: Path) -> Path | None:
    """Make the new database ``db`` a copy of the template, if there is a whole one; the template
    copied, or None (a damaged template is replaced by the next database migrated)."""
    template = template_path()
    if migration_of(template) is None:
        return None
    from catalog.atomic import atomic_write

    try:
        db.parent.mkdir(parents=True, exist_ok=True)
        # whole or not at all: Prefect migrates a missing database itself
        atomic_write(db, lambda tmp: shutil.copyfile(template, tmp))
    except OSError:
        return None
    return template


def _to_template(db: Path) -> None:
    """Keep a copy of the database just migrated, as the template of the next new one (SQLite's
    backup: consistent though the server has it open), in place of a missing or damaged one;
    nothing if it cannot be written."""
    import sqlite3

    template = template_path()
    if migration_of(template) is not None:
        return  # another command made one meanwhile
    from catalog.atomic import atomic_write

    def backup(part: Path) -> None:
        src, dst = sqlite3.connect(db), sqlite3.connect(part)
        try:
            src.backup(dst)
            dst.execute("PRAGMA journal_mode=DELETE")  # one file: readers leave no -wal or -shm beside it
        finally:
            dst.close()
            src.close()

    try:
        template.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(template, backup)  # readers see the old file or the whole new one
    except (OSError, sqlite3.Error):
        pass


def room_for_prefect(home: Path) -> None:
    """A ``DiskFull`` naming Prefect's database unless it has room to be written: SQLite on a
    full disk fails the server's start in the middle of its migrations, said as a traceback."""
    from catalog.space import RUN_RESERVE, check_room

    db = home / "prefect.db"
    check_room(db, 0 if db.exists() else NEW_DB, RUN_RESERVE)


def start_local_api(home: Path, settings: dict[str, str], address: str | None = None) -> None:
    """Start the keeper of Prefect's temporary API now, without waiting for it, unless it will
    not be wanted: the first thing a command that may run a flow does, before it imports Prefect
    or plans, so that the API starts meanwhile (its start is most of a short run's time).

    Parameters
    ----------
    home : Path
        The temporary API's PREFECT_HOME (the catalog's, ``prefect_env.temporary_settings``).
    settings : dict
        The Prefect settings the command sets for the temporary API (environment variables),
        unless the user's environment sets them.
    address : str, optional
        The dask scheduler the run will use (none for the local runners).

    A server in PREFECT_API_URL is seen here; one in a profile or a Prefect file, by the keeper,
    which resolves the configuration as Prefect does and then exits at once.
    """
    global _pending
    if _pending is not None or _serving is not None or os.environ.get("PREFECT_API_URL"):
        return
    if not _on_this_host(address):
        return
    env = {**os.environ, HOME_ENV: str(home), DEFAULTS_ENV: json.dumps(settings)}
    _pending = subprocess.Popen(
        [sys.executable, "-c", "from flows.local_api import keep; keep()"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        env=env,
        start_new_session=True,
    )
    atexit.register(_stop, _pending)


def drop_local_api() -> None:
    """End a keeper that was not told to serve (no run, or the user's server): it wrote nothing."""
    global _pending
    keeper, _pending = _pending, None
    if keeper is not None:
        _stop(keeper)


def use_local_api(runner=None) -> str | None:
    """Point this process at Prefect's temporary API, in a session of its own, when no Prefect API
    is configured (a user's own server, profile or PREFECT_API_URL always wins).

    Parameters
    ----------
    runner : task runner, optional
        A dask runner on another host needs a real server (the temporary API listens on
        127.0.0.1): nothing is started for it, and Prefect says so as it would.

    Returns
    -------
    str or None
        The temporary API's URL when this call started it, else None.

    The URL goes into the environment and Prefect's global settings, not only a settings
    context: the settings travel with every task, so worker processes report to this API
    rather than each starting a temporary server of its own on the same database, and threads
    Prefect starts without the context (its event loop, the process pool's message
    forwarding) would otherwise start one in the command's process group.
    """
    global _pending, _serving
    from prefect.context import refresh_global_settings_context
    from prefect.settings import get_current_settings

    if get_current_settings().api.url or not _on_this_host(getattr(runner, "address", None)):
        drop_local_api()
        return None
    if _pending is None:  # not started first (this process set its settings already)
        home = os.environ["PREFECT_HOME"]
        start_local_api(Path(home), {}, getattr(runner, "address", None))
    keeper, _pending = _pending, None
    try:
        keeper.stdin.write(SERVE)
        keeper.stdin.flush()
    except OSError:  # it ended: its line says why
        pass
    line = keeper.stdout.readline().decode(errors="replace").strip()
    if not line.startswith("http"):
        _stop(keeper)
        keeper.wait()
        why = line.removeprefix("error: ") or f"its keeper exited with status {keeper.returncode}"
        if line == "configured":  # this process and its keeper read the configuration differently
            why = "its keeper found a Prefect server configured"
        raise LocalApiError(f"prefect: the temporary local API did not start: {why}")
    _serving = keeper
    os.environ["PREFECT_API_URL"] = line
    refresh_global_settings_context()
    return line


def _on_this_host(address: str | None) -> bool:
    from flows.runners import address_host

    return address is None or address_host(address) in ("127.0.0.1", "localhost", "::1")


def _stop(keeper: subprocess.Popen) -> None:
    """Tell the keeper to stop, without waiting for it: one told to serve stops its server and
    exits on its own (the lifeline's SIGTERM, if it lingers, only says the same again); one
    that was not holds nothing yet, and is ended at once."""
    if keeper.stdin.closed:
        return
    if keeper is not _serving and keeper.poll() is None:
        keeper.kill()
        keeper.wait()
    try:
        keeper.stdin.close()
    except OSError:  # its end of the pipe is gone already
        pass
    keeper.stdout.close()
