"""Prefect's temporary local API, kept out of reach of the terminal's Ctrl-C.

With no Prefect server configured, a run reports to Prefect's temporary API: a ``uvicorn``
process that Prefect would start as a child of the command, in its process group. A Ctrl-C in
the terminal goes to that whole group, so it stopped the API at the very moment the flow,
interrupted, wanted to tell the API it crashed: the command then spent over a minute retrying
a dead server and printed several tracebacks (measured: 71 s with worker processes, 86 s with
threads). So the API runs under a small keeper process in a session of its own, which Ctrl-C
does not reach: the interrupted flow records its end and the command exits.

Like Prefect's own temporary API, it is started once per process and stopped when the process
exits (after Prefect's last log and event flushes, which run at exit too): the keeper stops it
when its pipe from this process closes, however this process ends (``catalog.lifeline`` ends
it too).
"""

from __future__ import annotations

import atexit
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

STOP_S = 15.0  # for the keeper to stop the API once told to
NEW_DB = 8 * 2**20  # a new prefect.db with its write-ahead log: 4.7 MB measured (Prefect 3)

# How Prefect's ``SubprocessASGIServer`` starts its temporary server (Prefect 3).
SERVER_ENV = {"PREFECT_UI_ENABLED": "0", "PREFECT__SERVER_EPHEMERAL": "1", "PREFECT__SERVER_FINAL": "1"}
# Unless the user's settings say otherwise: automations (the triggers and the actions they
# take) need someone to define them on an API that outlives a command; this one does not.
SERVER_DEFAULTS = {"PREFECT_SERVER_SERVICES_TRIGGERS_ENABLED": "false"}

_pending: subprocess.Popen | None = None  # a keeper started, its URL not read yet


class LocalApiError(OSError):
    """Prefect's temporary API did not start: a failure of the machine (a port, the disk, its
    database), said in one line as the CLI says OSErrors."""


def keep() -> None:
    """(The keeper process.) Serve Prefect's temporary API in this process, print its URL on one
    line once it answers, and stop it when standard input ends. On failure, print ``error: ...``
    and exit 1.

    Prefect's own ``SubprocessASGIServer`` would import Prefect's server here only to start
    another Python that imports it again: one import of the server (half the start-up, 10 s on a
    busy machine) and one process fewer when the keeper serves the same application,
    ``prefect.server.api.server:create_app`` as an ephemeral server, with uvicorn itself. Its
    socket is bound before the start, on a port the system chose: no port is taken twice.
    """
    import socket
    import threading

    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    # The pipe to the command carries the one line; what the server writes on standard output goes
    # where the command's errors go, not into a pipe nobody reads (a full pipe would stall it).
    to_command = os.fdopen(os.dup(1), "w")
    os.dup2(2, 1)
    # The server's libraries log through the root logger: SQLAlchemy's error for each request
    # cut short as the server stops (at the end of every interrupted run) is none of the user's.
    os.environ.setdefault("PREFECT_LOGGING_ROOT_LEVEL", "CRITICAL")
    # What Prefect's temporary server is started with: no UI, the ephemeral set of services.
    os.environ.update(SERVER_ENV)
    for k, v in SERVER_DEFAULTS.items():
        os.environ.setdefault(k, v)
    try:
        # Its room on the disk was checked by the command (``room_for_prefect``) before it started this.
        db = _own_database(Path(os.environ["PREFECT_HOME"]))
        new = db is not None and not db.exists()
        if new:
            _from_template(db)
        sock = socket.socket()
        sock.bind(("127.0.0.1", 0))
        import uvicorn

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
            if new:
                _to_template(db)  # before the run writes to it: the template holds no run
            _say(to_command, url)
            sys.stdin.buffer.read()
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
    long as the rest of the API's start-up). Keyed on Prefect's version, whose migrations made it;
    Prefect's start-up still checks the copy is at the head of its migrations."""
    import prefect

    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return cache / "mana" / f"prefect-{prefect.__version__}.db"


def _from_template(db: Path) -> None:
    template = template_path()
    if not template.is_file():
        return
    part = db.with_name(db.name + ".part")
    try:
        db.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(template, part)
        part.replace(db)  # whole or not at all: Prefect migrates a missing database itself
    except OSError:
        part.unlink(missing_ok=True)


def _to_template(db: Path) -> None:
    """Keep a copy of the database just migrated, as the template of the next new one (SQLite's
    backup: consistent though the server has it open); nothing if it cannot be written."""
    import sqlite3

    template = template_path()
    if template.exists():
        return
    part = template.with_name(f"{template.name}.{os.getpid()}.part")
    try:
        template.parent.mkdir(parents=True, exist_ok=True)
        with sqlite3.connect(db) as src, sqlite3.connect(part) as dst:
            src.backup(dst)
        dst.close()
        src.close()
        part.replace(template)
    except (OSError, sqlite3.Error):
        part.unlink(missing_ok=True)


def room_for_prefect(home: Path) -> None:
    """A ``DiskFull`` naming Prefect's database unless it has room to be written: SQLite on a
    full disk fails the server's start in the middle of its migrations, said as a traceback."""
    from catalog.space import RUN_RESERVE, check_room

    db = home / "prefect.db"
    check_room(db, 0 if db.exists() else NEW_DB, RUN_RESERVE)


def start_local_api(address: str | None = None) -> None:
    """Start the keeper of Prefect's temporary API now, without waiting for it, when
    ``use_local_api`` will want it: a command calls this as soon as its Prefect settings are
    chosen, so that the API starts while the command imports and plans (about 1 s here).

    Parameters
    ----------
    address : str, optional
        The dask scheduler the run will use (none for the local runners).
    """
    global _pending
    from prefect.settings import get_current_settings

    settings = get_current_settings()
    if _pending is not None or settings.api.url or not _on_this_host(address):
        return
    env = {**os.environ, **settings.to_environment_variables(exclude_unset=True)}
    _pending = subprocess.Popen(
        [sys.executable, "-c", "from flows.local_api import keep; keep()"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        env=env,
        start_new_session=True,
    )
    atexit.register(_stop, _pending)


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
    global _pending
    from prefect.context import refresh_global_settings_context
    from prefect.settings import get_current_settings

    if get_current_settings().api.url or not _on_this_host(getattr(runner, "address", None)):
        return None
    start_local_api()
    keeper, _pending = _pending, None
    line = keeper.stdout.readline().decode(errors="replace").strip()
    if not line.startswith("http"):
        _stop(keeper)
        why = line.removeprefix("error: ") or f"its keeper exited with status {keeper.returncode}"
        raise LocalApiError(f"prefect: the temporary local API did not start: {why}")
    os.environ["PREFECT_API_URL"] = line
    refresh_global_settings_context()
    return line


def _on_this_host(address: str | None) -> bool:
    from flows.runners import address_host

    return address is None or address_host(address) in ("127.0.0.1", "localhost", "::1")


def _stop(keeper: subprocess.Popen) -> None:
    if keeper.stdin.closed:
        return
    keeper.stdin.close()
    try:
        keeper.wait(timeout=STOP_S)
    except subprocess.TimeoutExpired:
        keeper.kill()
        keeper.wait()
    keeper.stdout.close()
