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
import signal
import subprocess
import sys
from pathlib import Path

STOP_S = 15.0  # for the keeper to stop the API once told to
NEW_DB = 8 * 2**20  # a new prefect.db with its write-ahead log: 4.7 MB measured (Prefect 3)

_pending: subprocess.Popen | None = None  # a keeper started, its URL not read yet


class LocalApiError(OSError):
    """Prefect's temporary API did not start: a failure of the machine (a port, the disk, its
    database), said in one line as the CLI says OSErrors."""


def keep() -> None:
    """(The keeper process.) Start Prefect's temporary API, print its URL on one line, and stop it
    when standard input ends. On failure, print ``error: ...`` and exit 1."""
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))  # so that `finally` stops the API
    # The pipe to the command carries the one line; the server inherits standard output, and
    # what it writes there goes where the command's errors go, not into a pipe nobody reads
    # (a full pipe would stall the server).
    to_command = os.fdopen(os.dup(1), "w")
    os.dup2(2, 1)
    # The server's libraries log through the root logger: SQLAlchemy's error for each request
    # cut short as the server stops (at the end of every interrupted run) is none of the user's.
    os.environ.setdefault("PREFECT_LOGGING_ROOT_LEVEL", "CRITICAL")
    server = _server_class()()
    try:
        server.start()
        print(server.api_url, file=to_command, flush=True)
        sys.stdin.buffer.read()
    except Exception as e:  # noqa: BLE001 - said to the command, which raises it as one line
        print("error: " + " ".join(str(e).split())[:500], file=to_command, flush=True)
        sys.exit(1)
    finally:
        server.stop()


def room_for_prefect(home: Path) -> None:
    """A ``DiskFull`` naming Prefect's database unless it has room to be written: SQLite on a
    full disk fails the server's start, and Prefect takes that exit (status 3, as for a port
    already taken) as a cue to start it again, until its start-up timeout (two minutes)."""
    from catalog.space import RUN_RESERVE, check_room

    db = home / "prefect.db"
    check_room(db, 0 if db.exists() else NEW_DB, RUN_RESERVE)


def _server_class() -> type:
    from prefect.server.api.server import SubprocessASGIServer
    from prefect.settings import get_current_settings

    class Server(SubprocessASGIServer):
        """Prefect's temporary API server, whose every (re)start first checks the disk."""

        def _run_uvicorn_command(self):
            room_for_prefect(Path(get_current_settings().home))
            return super()._run_uvicorn_command()

    return Server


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
