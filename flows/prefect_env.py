"""Prefect's plumbing for runs started from a command line: which API a run reports to
(``prefect_environment``: the user's own server, or the temporary local API with its state in the
catalog), a server of mana's own for ``mana serve`` (``start_server``), the machine's time zone
for schedules, and the log noise of a Prefect shutting down.

Nothing of Prefect is imported before ``prefect_environment`` has set its environment.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

from flows.local_api import room_for_prefect


class ServerUnanswered(ConnectionError):
    """The Prefect server the user's configuration names does not answer: said in one line
    (status 1), as the command line says OSErrors."""


def prefect_environment(catalog: Path, verbose: bool = False) -> dict:
    """Choose the Prefect API a run reports to, and say which on stderr; must be called
    before anything else of Prefect is imported.

    The user's own Prefect configuration first, as Prefect resolves it (PREFECT_API_URL in the
    environment, or in the active profile of PREFECT_HOME/profiles.toml, ``prefect config
    set``): the run goes to that server, with its logs. Only when none names an API, the
    temporary local API, with its state (PREFECT_HOME) in the catalog and quiet unless
    ``verbose``. Returns what was chosen: {"api": URL or "temporary", "profile", "home"}
    (the run record keeps it)."""
    url, profile, prefect_home = configured_api()
    if url:
        check_answers(url, profile)
        used = {"api": url, "profile": profile, "home": prefect_home}
        env = {} if verbose else {"PREFECT_LOGGING_HANDLERS_CONSOLE_LEVEL": "WARNING"}
        print(f"prefect: server {url} (profile {profile})", file=sys.stderr, flush=True)
    else:
        home, env = temporary_settings(catalog, verbose)
        room_for_prefect(home)  # a full disk is said now, not at the API's start-up timeout
        used = {"api": "temporary", "profile": None, "home": str(home)}
        env = {"PREFECT_HOME": str(home), **env}
        print(f"prefect: temporary local API (state in {home})", file=sys.stderr, flush=True)
    env["PREFECT_LOGGING_SERVER_LEVEL"] = "CRITICAL"
    for k, v in env.items():
        os.environ.setdefault(k, v)
    # The flow's run record says which API it reported to (flows/enrich.py).
    os.environ["MANA_PREFECT_USED"] = json.dumps(used)
    from prefect.context import refresh_global_settings_context

    refresh_global_settings_context()  # Prefect read its settings on import: read them again
    return used


def temporary_settings(catalog: Path, verbose: bool = False) -> tuple[Path, dict[str, str]]:
    """The temporary local API's PREFECT_HOME (the user's PREFECT_HOME if set, else the
    catalog's) and the Prefect settings a run with it sets unless the environment does (quiet
    unless ``verbose``); without importing Prefect (the keeper is started with them)."""
    from catalog.runfolders import RunFolders

    home = Path(os.environ.get("PREFECT_HOME") or RunFolders(catalog).prefect_home)
    return home, {
        "PREFECT_LOGGING_LEVEL": "INFO" if verbose else "WARNING",
        "PREFECT_LOGGING_TO_API_ENABLED": "false" if not verbose else "true",
        # The temporary API's first start creates and migrates CAT/.prefect/prefect.db: ~10 s
        # on 2 idle cores, past Prefect's default limit of 20 s on a busy machine.
        "PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS": "120",
        "PREFECT_LOGGING_SERVER_LEVEL": "CRITICAL",
    }


def check_answers(url: str, profile: str | None) -> None:
    """A ``ServerUnanswered`` naming the server if nothing answers at ``url`` (any HTTP answer counts:
    a server that wants a key still answers), rather than Prefect's traceback minutes later."""
    import urllib.error
    import urllib.request

    try:
        urllib.request.urlopen(url.rstrip("/") + "/health", timeout=10).close()
    except urllib.error.HTTPError:
        return
    except (OSError, ValueError) as e:
        why = getattr(e, "reason", None) or e
        raise ServerUnanswered(
            f"prefect: server {url} (profile {profile}) does not answer ({why}); start it, or unset "
            "PREFECT_API_URL (`prefect config unset PREFECT_API_URL`) for mana's own"
        ) from None


def configured_api() -> tuple[str | None, str | None, str]:
    """The API URL the user's Prefect configuration names, as Prefect itself resolves it (the
    environment, the active profile, prefect.toml): (URL or None, profile name, PREFECT_HOME)."""
    os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
    home_before = Path(os.environ.get("PREFECT_HOME") or Path.home() / ".prefect")
    made_home = not home_before.exists()
    from prefect.context import SettingsContext
    from prefect.settings import get_current_settings

    settings = get_current_settings()
    if not settings.api.url and made_home and home_before.is_dir() and not any(home_before.iterdir()):
        # Importing Prefect made its default home, empty; mana keeps its own Prefect state elsewhere.
        home_before.rmdir()
    return settings.api.url, SettingsContext.get().profile.name, str(settings.home)


def local_timezone() -> str:
    """This machine's time zone as an IANA name (for schedules): TZ, else the /etc/localtime
    link, else /etc/timezone; "UTC" if none names a zone Python knows."""
    from zoneinfo import ZoneInfo

    candidates = [os.environ.get("TZ", "").lstrip(":")]
    try:
        link = os.readlink("/etc/localtime")
        candidates.append(link.split("zoneinfo/", 1)[1] if "zoneinfo/" in link else "")
    except OSError:
        pass
    try:
        candidates.append(Path("/etc/timezone").read_text().strip())
    except (OSError, UnicodeDecodeError):
        pass
    for name in candidates:
        if name and not name.startswith("/"):
            try:
                ZoneInfo(name)
                return name
            except (ValueError, KeyError, OSError):  # ZoneInfoNotFoundError is a KeyError
                continue
    return "UTC"


def silence_shutdown_noise() -> None:
    import logging

    for name in ("sqlalchemy", "sqlalchemy.pool", "prefect.server", "asyncio"):
        logging.getLogger(name).setLevel(logging.CRITICAL)
    logging.getLogger("prefect.flow_runs").addFilter(_skip_catalog_errors)
    for name in ("prefect.flow_runs", "prefect.task_runs"):
        logging.getLogger(name).addFilter(_skip_interrupt_crash)


def _skip_catalog_errors(record) -> bool:
    """Log filter: leave out Prefect's report (with traceback) of a flow that failed on a catalog
    error (the catalog stayed locked, say) or a full disk: that is the user's to read, and
    `mana` prints it as one line."""
    from catalog import CatalogError
    from catalog.space import no_space

    e = record.exc_info[1] if record.exc_info else None
    return not (isinstance(e, CatalogError) or no_space(e) is not None)


def _skip_interrupt_crash(record) -> bool:
    """Log filter: leave out Prefect's reports of a run stopped by Ctrl-C — the flow's "Crash
    detected! Execution was aborted by an interrupt signal.", and each batch task that the
    interruption cancelled on its thread ("Crash detected! ... cancelled", with its
    ``CancelledError``): `mana` says that it was interrupted, in one line (the runs' states on
    the server are Crashed all the same). A task that crashes for any other reason is still
    reported."""
    import asyncio

    e = record.exc_info[1] if record.exc_info else None
    if isinstance(e, KeyboardInterrupt | asyncio.CancelledError):
        return False
    text = record.getMessage()
    return not ("Crash" in text and ("interrupt" in text or "cancelled" in text.lower()))


def prefect_label() -> str:
    """What a run waits for before its first batch: Prefect's temporary API starting, or the
    configured server."""
    from prefect.settings import get_current_settings

    url = get_current_settings().api.url
    return f"connecting to Prefect at {url}…" if url else "starting Prefect (temporary local API)…"


def free_port(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) != 0


def start_server(port: int, home: Path) -> subprocess.Popen:
    """`prefect server start` on 127.0.0.1:port, waiting until its API answers. The server
    (and what it starts) ends with this process, however this process ends."""
    import urllib.request

    from catalog.lifeline import supervise

    supervise()
    env = {**os.environ, "PREFECT_HOME": str(home), "PREFECT_SERVER_ANALYTICS_ENABLED": "false"}
    prefect = shutil.which("prefect", path=str(Path(sys.executable).parent)) or "prefect"
    proc = subprocess.Popen(
        [prefect, "server", "start", "--host", "127.0.0.1", "--port", str(port)],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    url = f"http://127.0.0.1:{port}/api/health"
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"prefect server exited with status {proc.returncode}")
        try:
            with urllib.request.urlopen(url, timeout=2) as r:
                if r.status == 200:
                    return proc
        except OSError:
            time.sleep(0.5)
    proc.kill()
    raise RuntimeError(f"prefect server did not answer on port {port} within 90 s")
