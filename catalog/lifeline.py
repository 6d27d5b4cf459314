"""Child processes die with their parent, on Linux, whoever starts them.

A ``mana`` command may leave processes behind if it is killed (SIGKILL, the OOM killer): the
ingest's parser pool, Prefect's temporary API server (a ``uvicorn`` subprocess), the workers of
Prefect's process pool or of a local dask cluster, ``prefect server start``. Nothing in the
kernel ends a process's children when it dies, so three mechanisms, each for what it fits:

- ``exit_with_parent``: a pool initializer for processes *we* spawn from a thread that outlives
  them (the ingest's parser pool). ``PR_SET_PDEATHSIG`` makes the kernel SIGKILL the child the
  moment its parent dies. The signal fires when the parent *thread* that forked the child
  exits, not the process (``man 2 prctl``), hence the condition on the spawning thread.
- ``watch_parent``: a pool initializer for processes a library spawns from threads we do not
  control (Prefect's process pool submits from its own thread pool, so ``PR_SET_PDEATHSIG``
  could kill a healthy worker). A daemon thread polls ``getppid()``: it changes only when the
  parent *process* is gone and the child was re-parented. The engine's kernels release the
  GIL (``nogil``), so the thread runs even while the worker computes.
- ``supervise``: for everything else — processes started by Prefect, dask or uvicorn that we
  cannot hand an initializer, and their own children. A small supervisor process (this file,
  run as a script) records the main process's descendants once a second and, when the main
  process is gone, ends every recorded one that is still the same process (same pid *and*
  start time, so a reused pid is never touched) and every process that carries the main
  process's token in its environment (``MANA_LIFELINE``, inherited by whatever the main
  process starts after ``supervise``, even a process that left its session). It learns of the
  death at once through a pipe whose only writer is the main process. It runs in its own
  session, so a Ctrl-C in the terminal reaches the command (and its children) as before and
  not the supervisor; after a normal exit it finds nothing left and ends.

This module sits in ``catalog/`` because both the catalog (ingest) and the pipeline (flows/,
mana/) start processes, and the layers import downward only; it uses nothing from the
catalog. It is run as a script (``python -I catalog/lifeline.py``) so the supervisor starts
without importing the catalog's dependencies.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import select
import signal
import subprocess
import sys
import threading
import time

import psutil

ENV = "MANA_LIFELINE"  # "<pid>:<start time>" of the main process whose supervisor ends us
PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
SCAN_S = 1.0  # how often the supervisor records the main process's descendants
POLL_S = 0.25  # how often a watched child checks its parent
GRACE_S = 2.0  # between SIGTERM and SIGKILL for what the supervisor ends

_supervisor: subprocess.Popen | None = None
_pipe_w: int | None = None


def _linux() -> bool:
    return sys.platform.startswith("linux")


def exit_with_parent(parent_pid: int) -> None:
    """Pool initializer: the kernel SIGKILLs this process when its parent thread exits.

    Only for processes spawned by a thread that outlives them (see the module docstring).
    ``parent_pid`` is the spawning process's pid: if it died before the signal was armed,
    this process ends now.
    """
    if _linux():
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        if libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) != 0:
            watch_parent(parent_pid)  # cannot arm the signal: poll instead
            return
    if os.getppid() != parent_pid:
        os._exit(1)


def watch_parent(parent_pid: int | None = None) -> None:
    """Pool initializer: a daemon thread SIGKILLs this process once its parent process is gone.

    ``parent_pid`` defaults to the parent this process has now: right for a pool object that
    may be pickled into another process (a deployment's flow run) and start its workers there.
    """
    if parent_pid is None:
        parent_pid = os.getppid()
    elif os.getppid() != parent_pid:
        os._exit(1)

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(POLL_S)
        os.kill(os.getpid(), signal.SIGKILL)

    threading.Thread(target=watch, name="mana-watch-parent", daemon=True).start()


def supervise() -> None:
    """Start this process's supervisor (once; Linux only): from now on, every process this one
    starts, and their children, end when this process ends, however it ends."""
    global _supervisor, _pipe_w
    if _supervisor is not None or not _linux():
        return
    me = psutil.Process()
    token = f"{me.pid}:{me.create_time()!r}"
    r, w = os.pipe()  # not inherited by children (PEP 446): EOF when this process is gone
    try:
        _supervisor = subprocess.Popen(
            [sys.executable, "-I", os.path.abspath(__file__), token, str(r)],
            pass_fds=(r,),
            start_new_session=True,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    except BaseException:
        os.close(w)
        raise
    finally:
        os.close(r)
    _pipe_w = w
    os.environ[ENV] = token


def _same(pid: int, created: float) -> psutil.Process | None:
    """The process ``pid`` if it is still the one that started at ``created``."""
    try:
        p = psutil.Process(pid)
        return p if p.create_time() == created else None
    except psutil.Error:
        return None


def _leftovers(token: str, seen: dict[int, float]) -> list[psutil.Process]:
    """The recorded descendants still alive, the processes carrying ``token``, and their children."""
    me = os.getpid()
    found = {pid: p for pid, created in seen.items() if (p := _same(pid, created)) is not None}
    for p in psutil.process_iter():
        if p.pid == me or p.pid in found:
            continue
        try:
            if p.environ().get(ENV) == token:
                found[p.pid] = p
        except psutil.Error:
            pass  # gone, a zombie, or not ours to read
    for p in list(found.values()):
        try:
            for c in p.children(recursive=True):
                found.setdefault(c.pid, c)
        except psutil.Error:
            pass
    found.pop(me, None)
    return list(found.values())


def _end(procs: list[psutil.Process]) -> None:
    """SIGTERM, then SIGKILL what is still running after ``GRACE_S``. psutil refuses to signal
    a pid that now belongs to another process."""
    for p in procs:
        try:
            p.terminate()
        except psutil.Error:
            pass
    _, alive = psutil.wait_procs(procs, timeout=GRACE_S)
    for p in alive:
        try:
            p.kill()
        except psutil.Error:
            pass
    psutil.wait_procs(alive, timeout=GRACE_S)


def _run(token: str, fd: int) -> None:
    """The supervisor: wait for the main process to end, then end what it left."""
    for sig in (signal.SIGINT, signal.SIGHUP, signal.SIGPIPE):
        signal.signal(sig, signal.SIG_IGN)
    pid_text, _, created_text = token.partition(":")
    main = _same(int(pid_text), float(created_text))
    me = os.getpid()
    seen: dict[int, float] = {}
    while main is not None:
        ready, _, _ = select.select([fd], [], [], SCAN_S)
        if ready and not os.read(fd, 64):
            break  # EOF: the main process is gone
        try:
            if not main.is_running() or main.status() == psutil.STATUS_ZOMBIE:
                break
            for c in main.children(recursive=True):
                if c.pid != me:
                    seen.setdefault(c.pid, c.create_time())
        except psutil.NoSuchProcess:
            break
        except psutil.Error:
            pass  # a child vanished mid-scan: the next scan sees the rest
    for _ in range(3):  # a child may start one more before it is ended
        left = _leftovers(token, seen)
        if not left:
            return
        _end(left)


if __name__ == "__main__":
    _run(sys.argv[1], int(sys.argv[2]))
