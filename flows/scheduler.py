"""The enrich flow's scheduling, and what a run keeps in this process.

How the batches of a run reach the task runner: their size (``batch_size_for``), a few in
flight at a time (``in_flight``), a Ctrl-C taken where the flow waits for them
(``ctrl_c_into``), each freed once committed (``release``). And the module's registries, which
hold what a flow run cannot take as a parameter: the progress listeners of the command line
(callables), and the plans its caller made (``PLANS``: too large to post to the API).

Nothing here imports Prefect: a command registers its listeners before Prefect is set up.
"""

from __future__ import annotations

import contextlib
import functools
import itertools
import queue
import signal
import threading
import uuid
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from catalog.enrich import Plan

# Targets per task when not given: enough batches to keep every worker busy to the end (about
# four per worker), each large enough that Prefect's per-task cost (~15 ms on threads; on a
# process pool ~40 ms to submit and ~75 ms of a worker, more on Dask) and the per-commit cost
# stay small. In the clip order of the plan: shrinking batches or longest clips first measured
# slower on 1,000 targets (bench/RESULTS.md).
MAX_BATCH = 50
BATCHES_PER_WORKER = 4


def batch_size_for(n_targets: int, workers: int) -> int:
    return max(1, min(MAX_BATCH, -(-n_targets // (BATCHES_PER_WORKER * max(workers, 1)))))


# In-process listeners for progress (the CLI's progress bar). Not a flow parameter: callables
# are not serialisable for the API or a deployment.
_listeners: list[Callable[[int, int, str], None]] = []


def add_progress_listener(fn: Callable[[int, int, str], None]) -> None:
    _listeners.append(fn)


def tell_progress(done: int, total: int, recipe: str) -> None:
    for fn in _listeners:
        fn(done, total, recipe)


# Plans made by the caller of ``flows.command.run_enrich``, by id, for the flow it runs in this
# process. A Plan holds a row per target (~1.5 KB each) and flow parameters are posted to and
# stored by the Prefect API, so a run of thousands of targets would send megabytes; the API sees
# only the id. A flow run that finds no plan under its id (a retry started from the UI) plans again.
PLANS: dict[str, Plan] = {}


@contextlib.contextmanager
def held(plan: Plan) -> Iterator[str]:
    """``plan`` in ``PLANS`` under a new id, the id given to the flow, for as long as the block runs."""
    plan_id = uuid.uuid4().hex
    PLANS[plan_id] = plan
    try:
        yield plan_id
    finally:
        PLANS.pop(plan_id, None)


_INTERRUPT = object()  # put among the completed batches by a Ctrl-C (``ctrl_c_into``)


@contextlib.contextmanager
def ctrl_c_into(done: queue.SimpleQueue) -> Iterator[None]:
    """A Ctrl-C while the batches run is raised (KeyboardInterrupt) where the flow waits for the
    next completed batch (``in_flight``), not wherever the main thread happens to be: one that
    landed in Prefect's submit came out of pydantic as a PydanticSerializationError traceback
    (status 1), and a commit under way ends first. A second Ctrl-C raises at once (a commit
    waiting for another writer's lock). Only where Ctrl-C raises KeyboardInterrupt (the main
    thread, SIGINT not ignored)."""
    if threading.current_thread() is not threading.main_thread() or (
        signal.getsignal(signal.SIGINT) is not signal.default_int_handler
    ):
        yield
        return

    def ctrl_c(*_) -> None:
        signal.signal(signal.SIGINT, previous)
        done.put(_INTERRUPT)  # SimpleQueue.put is reentrant: safe in a signal handler

    previous = signal.signal(signal.SIGINT, ctrl_c)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def in_flight(work: list[Callable], workers: int, done: queue.SimpleQueue | None = None) -> Iterator:
    """Submit the batches a few at a time (two per worker) and yield each future as it
    completes. Not all at once: a finished future keeps its result (for a process pool, the
    pickled batch) for as long as anything holds it, so a flow that mapped every batch up
    front would hold them all to the end and its memory would grow with the number of
    targets. Completion comes through a queue, not ``as_completed``: each of its generators
    leaves callbacks on the futures still pending, and those chain every finished future to
    the pending ones, so none would be freed either. ``done``: that queue (a Ctrl-C comes
    through it too, ``ctrl_c_into``)."""
    done = queue.SimpleQueue() if done is None else done
    todo = iter(work)
    running = 0

    def start(submit: Callable) -> None:
        submit().add_done_callback(done.put)

    for batch in itertools.islice(todo, 2 * max(workers, 1)):
        start(batch)
        running += 1
    while running:
        fut = done.get()
        if fut is _INTERRUPT:
            raise KeyboardInterrupt
        running -= 1
        for batch in itertools.islice(todo, 1):
            start(batch)
            running += 1
        yield fut


def release(fut, outcomes) -> None:
    """Free a committed batch's B' data (channels the commit read, player data, skeletons):
    a future keeps its task's result while anything holds it (and a dask cluster keeps its
    futures' results until released), so memory could otherwise grow with the number of
    targets."""
    for o in outcomes:
        o.channels = o.extra = o.skeleton = None
    release = getattr(getattr(fut, "wrapped_future", None), "release", None)  # a dask future
    if callable(release):
        release()
    give_back_freed_memory()


def give_back_freed_memory() -> None:
    """Return to the system the memory a committed batch freed. glibc keeps freed blocks in
    its arenas (one per thread: Prefect runs several) and Arrow in its pool, so a flow process
    that commits batch after batch grew by what fragmentation kept (bench/RESULTS.md, "Enrich
    pipeline": 90 of its 470 MiB after 1,000 targets were free memory held so)."""
    import pyarrow as pa  # loaded already: every commit reads and writes the index with it

    pa.default_memory_pool().release_unused()
    libc = _libc()
    if libc is not None:
        libc.malloc_trim(0)


@functools.cache
def _libc():
    """The C library this process runs on, if it has ``malloc_trim`` (glibc); else None (musl,
    macOS: nothing to trim)."""
    import ctypes

    try:
        libc = ctypes.CDLL(None)  # the symbols already loaded: the C library among them
    except (OSError, TypeError):  # a platform without a process-wide symbol table
        return None
    return libc if hasattr(libc, "malloc_trim") else None
