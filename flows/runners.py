"""Task runners: where an enrich run's batches execute.

- ``processes``: Prefect's ProcessPoolTaskRunner, one spawned process per worker. The engine
  holds the GIL for much of its numpy work, so only processes keep every core busy.
- ``threads``: Prefect's ThreadPoolTaskRunner; nothing to start, so the faster for small jobs.
- ``local``: of those two, the one measured faster for the job's size (bench/RESULTS.md,
  "Enrich pipeline"): threads below ``PROCESSES_FROM`` targets to compute, else processes.
- ``dask``: prefect-dask's DaskTaskRunner on an existing dask.distributed scheduler
  (``address``), or on a local process cluster it starts. prefect-dask is the optional extra
  ``mana[dask]``.

A process pool spawns its workers on the first submitted batch, so a run with nothing to
compute starts none. Its workers end when the process that made the runner does
(``catalog.lifeline.watch_parent``); the CLI's supervisor ends whatever else a run starts.
"""

from __future__ import annotations

from contextlib import contextmanager

RUNNERS = ("local", "processes", "threads", "dask")
PROCESSES_FROM = 250  # targets to compute: where the two cross on 2 cores (bench/RESULTS.md)


class RunnerError(ValueError):
    """A runner asked for with options it does not take."""


def check_runner(runner: str, address: str | None) -> None:
    """Refuse a runner that cannot be made, without importing Prefect (so a command can say so
    before it sets Prefect up): an unknown name, ``--address`` without dask, or dask without
    its optional extra (pyproject.toml)."""
    import importlib.util

    if runner not in RUNNERS:
        raise RunnerError(f"unknown runner {runner!r} (one of {', '.join(RUNNERS)})")
    if runner == "dask" and importlib.util.find_spec("prefect_dask") is None:
        raise RunnerError("--runner dask needs prefect-dask: pip install 'mana[dask]'")
    if runner != "dask" and address:
        raise RunnerError("--address needs --runner dask")


def task_runner(runner: str, address: str | None, workers: int, todo: int | None = None):
    """The task runner for a run.

    Parameters
    ----------
    runner : one of ``RUNNERS``
    address : str, optional
        ``tcp://HOST:PORT`` of a dask scheduler (``dask`` only).
    workers : int
        Processes or threads on this machine (local runners, or a local dask cluster).
    todo : int, optional
        Targets the run will compute, for ``local`` to choose by; unknown means processes.
    """
    check_runner(runner, address)
    if runner == "dask":
        from prefect_dask import DaskTaskRunner

        if address:
            return DaskTaskRunner(address=address)
        return DaskTaskRunner(cluster_kwargs={"n_workers": workers, "threads_per_worker": 1, "processes": True})
    from prefect.task_runners import ProcessPoolTaskRunner, ThreadPoolTaskRunner

    from catalog.lifeline import watch_parent

    if runner == "local":
        runner = "threads" if todo is not None and todo < PROCESSES_FROM else "processes"
    if runner == "threads":
        return ThreadPoolTaskRunner(max_workers=workers)
    # Prefect submits from threads of its own, so a worker watches its parent process rather
    # than relying on PR_SET_PDEATHSIG (catalog/lifeline.py). No pid is fixed here: a served
    # deployment pickles this runner into the process that runs the flow, whose workers these are.
    return ProcessPoolTaskRunner(max_workers=workers, initializer=watch_parent)


@contextmanager
def api_for_workers(runner):
    """Embedded mode with worker processes (a process pool or dask): start the temporary Prefect
    API here, in the flow's process, and put its URL in the flow's settings. The settings travel
    with every task, so worker processes report to this API instead of each starting a temporary server of
    its own on the same database (slow, and past Prefect's 20 s startup limit on a busy
    machine the task fails). Only for a local cluster or one on this host: the temporary API
    listens on 127.0.0.1; workers on other hosts need a real server (PREFECT_API_URL)."""
    from urllib.parse import urlsplit

    from prefect.settings import PREFECT_API_URL, get_current_settings, temporary_settings
    from prefect.task_runners import ThreadPoolTaskRunner

    address = getattr(runner, "address", None)
    host = address and urlsplit(address if "://" in address else "tcp://" + address).hostname
    local = address is None or host in ("127.0.0.1", "localhost", "::1")
    in_process = isinstance(runner, ThreadPoolTaskRunner)
    if get_current_settings().api.url or in_process or not local:
        yield
        return
    from prefect.server.api.server import SubprocessASGIServer

    server = SubprocessASGIServer()  # the instance get_client() would start; stopped at exit
    server.start()
    with temporary_settings(updates={PREFECT_API_URL: server.api_url}):
        yield
