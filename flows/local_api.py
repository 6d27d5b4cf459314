"""Prefect's temporary local API, kept out of reach of the terminal's Ctrl-C.

With no Prefect server configured, a run reports to Prefect's temporary API: a ``uvicorn``
process that Prefect would start as a child of the command, in its process group. A Ctrl-C in
the terminal goes to that whole group, so it stopped the API at the very moment the flow,
interrupted, wanted to tell the API it crashed: the command then spent over a minute retrying
a dead server and printed several tracebacks (measured: 71 s with worker processes, 86 s with
threads). So the API runs under a small keeper process in a session of its own, which Ctrl-C
does not reach: the interrupted flow records its end, the command exits at once, and the
keeper stops the API when the command closes its pipe, or when the command is gone (the pipe
reads end-of-file however the command ends; ``catalog.lifeline`` ends it too).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from contextlib import contextmanager
from urllib.parse import urlsplit

STOP_S = 15.0  # for the keeper to stop the API once told to


class LocalApiError(RuntimeError):
    """Prefect's temporary API did not start."""


def keep() -> None:
    """(The keeper process.) Start Prefect's temporary API, print its URL on one line, and stop it
    when standard input ends. On failure, print ``error: ...`` and exit 1."""
    from prefect.server.api.server import SubprocessASGIServer

    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))  # so that `finally` stops the API
    server = SubprocessASGIServer()
    try:
        server.start()
        print(server.api_url, flush=True)
        sys.stdin.buffer.read()
    except Exception as e:  # noqa: BLE001 - said to the command, which raises it as one line
        print("error: " + " ".join(str(e).split())[:500], flush=True)
        sys.exit(1)
    finally:
        server.stop()


@contextmanager
def local_api(runner=None):
    """Run what is inside against Prefect's temporary API, in a session of its own, when no
    Prefect API is configured (a user's own server, profile or PREFECT_API_URL, always wins).

    Parameters
    ----------
    runner : task runner, optional
        A dask runner on another host needs a real server (the temporary API listens on
        127.0.0.1): nothing is started for it, and Prefect says so as it would.

    Yields
    ------
    str or None
        The temporary API's URL, or None when none was started.

    The URL goes into the current Prefect settings, which travel with every task: worker
    processes report to this API rather than each starting a temporary server of its own on
    the same database (slow, and past Prefect's startup limit on a busy machine a task fails).
    """
    from prefect.settings import PREFECT_API_URL, get_current_settings, temporary_settings

    address = getattr(runner, "address", None)
    host = address and urlsplit(address if "://" in address else "tcp://" + address).hostname
    local = address is None or host in ("127.0.0.1", "localhost", "::1")
    settings = get_current_settings()
    if settings.api.url or not local:
        yield None
        return
    env = {**os.environ, **settings.to_environment_variables(exclude_unset=True)}
    keeper = subprocess.Popen(
        [sys.executable, "-c", "from flows.local_api import keep; keep()"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        env=env,
        start_new_session=True,
    )
    try:
        line = keeper.stdout.readline().decode(errors="replace").strip()
        if not line.startswith("http"):
            keeper.wait()
            why = line.removeprefix("error: ") or f"its keeper exited with status {keeper.returncode}"
            raise LocalApiError(f"prefect: the temporary local API did not start: {why}")
        with temporary_settings(updates={PREFECT_API_URL: line}):
            yield line
    finally:
        keeper.stdin.close()
        try:
            keeper.wait(timeout=STOP_S)
        except subprocess.TimeoutExpired:
            keeper.kill()
            keeper.wait()
        keeper.stdout.close()
