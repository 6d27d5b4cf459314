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
    if address is not None:
        address_host(address)


def address_host(address: str) -> str:
    """The host of a dask scheduler address (``tcp://HOST:PORT``, or ``HOST:PORT``); a
    RunnerError naming the address if it is not one."""
    from urllib.parse import urlsplit

    from engine.errors import shown

    try:
        parts = urlsplit(address if "://" in address else "tcp://" + address)
        host, port = parts.hostname, parts.port
    except ValueError:
        host = port = None
    if not host or port is None or not address.isprintable():
        raise RunnerError(f"--address {shown(address)} is not a scheduler address (tcp://HOST:PORT)")
    return host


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
    from prefect.task_runners import ThreadPoolTaskRunner

    if runner == "local":
        runner = "threads" if todo is not None and todo < PROCESSES_FROM else "processes"
    if runner == "threads":
        return ThreadPoolTaskRunner(max_workers=workers)
    # Prefect submits from threads of its own, so a worker watches its parent process rather
    # than relying on PR_SET_PDEATHSIG (catalog/lifeline.py). No pid is fixed here: a served
    # deployment pickles this runner into the process that runs the flow, whose workers these are.
    _quiet_resource_tracker()
    return _process_pool_class()(max_workers=workers, initializer=start_worker)


# Said by multiprocessing's resource tracker when a killed worker leaves named semaphores.
_TRACKER_WARNING = "ignore:resource_tracker:UserWarning"


def _quiet_resource_tracker() -> None:
    """Keep the resource tracker's warning about the semaphores of a killed worker off the
    command's stderr. Prefect enters a runner of its own in each worker for the task it runs
    (queues: 8 named semaphores); a worker killed as a run stops leaves them to the tracker,
    which removes them as it should, and warns. The tracker is started with this process's
    ``-W`` options (``sys.warnoptions``), so this is said before it starts (a pool's first
    queue)."""
    import sys

    if _TRACKER_WARNING not in sys.warnoptions:
        sys.warnoptions.append(_TRACKER_WARNING)


def _process_pool_class() -> type:
    """Prefect's process pool runner, ending its workers when a run stops on an error or a
    Ctrl-C rather than waiting for their batches: its workers leave Ctrl-C to the command
    (``start_worker``), and Prefect's shutdown joins each on the batch it computes (measured:
    16 s of a Ctrl-C's 16.5 s under a load of 4 on 2 cores, `py-spy dump` in
    ``ProcessPoolExecutor.shutdown``). A batch so cut short is done again by the next run,
    with every target it had finished from the result cache. Same name as Prefect's: a run
    record says which runner a run used."""
    global _ProcessPool
    if _ProcessPool is None:
        from prefect.task_runners import ProcessPoolTaskRunner

        class ProcessPoolTaskRunner(ProcessPoolTaskRunner):  # noqa: PLW0621 - the name a record shows
            __qualname__ = "ProcessPoolTaskRunner"

            def __exit__(self, exc_type, exc_value, traceback) -> None:
                if exc_type is not None:
                    end_workers(self._executor)
                super().__exit__(exc_type, exc_value, traceback)

        _ProcessPool = ProcessPoolTaskRunner
    return _ProcessPool


_ProcessPool: type | None = None


def __getattr__(name: str):
    # The pool runner's class by name, for pickle (it is made on first use, with Prefect).
    if name == "ProcessPoolTaskRunner":
        return _process_pool_class()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def end_workers(executor) -> None:
    """SIGKILL the worker processes of a ``ProcessPoolExecutor`` (its shutdown then joins none
    on the task it runs); nothing if it has none."""
    for p in list((getattr(executor, "_processes", None) or {}).values()):
        try:
            p.kill()
        except (OSError, ValueError):  # gone already, or closed
            pass


def start_worker() -> None:
    """Process pool initializer: end with the parent process (``catalog.lifeline.watch_parent``),
    and leave a Ctrl-C in the terminal to the command, which ends the run and the pool (a worker
    that took it would die mid-batch with a traceback of its own)."""
    import signal

    from catalog.lifeline import watch_parent

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    watch_parent()
