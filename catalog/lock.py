"""The catalog's write lock: an exclusive ``flock`` on ``CAT/lock`` (catalog/README.md,
"Commit protocol")."""

from __future__ import annotations

import errno
import fcntl
import os
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from .atomic import open_nofollow
from .errors import CatalogError, CatalogLocked, CatalogReadOnly

LOCK_TIMEOUT_S = 60.0  # default wait for the write lock; MANA_LOCK_TIMEOUT_S overrides it


def lock_timeout() -> float:
    """Seconds a writer waits for the lock: ``MANA_LOCK_TIMEOUT_S`` if set, else 60."""
    text = os.environ.get("MANA_LOCK_TIMEOUT_S", "").strip()
    if not text:
        return LOCK_TIMEOUT_S
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not (0 <= value < 1e9):  # also rejects nan and inf
        raise CatalogError(f"MANA_LOCK_TIMEOUT_S={text!r} is not a number of seconds (0 or more)")
    return value


@contextmanager
def write_lock(root: Path, timeout: float | None = None) -> Iterator[None]:
    """Hold the catalog's exclusive write lock; wait up to ``timeout`` seconds for it
    (default ``lock_timeout()``), then raise ``CatalogLocked`` naming the current holder.

    The lock is an ``flock`` on ``CAT/lock``: the kernel releases it when the holder dies,
    so a killed writer never leaves the catalog locked. The holder writes its pid into the
    file once it has the lock, in one write of a fixed width (so a reader never sees a
    mix of two pids), and a waiter that gives up reads the file then: it names whoever
    holds the lock at that moment.
    """
    timeout = lock_timeout() if timeout is None else timeout
    lock_path = root / "lock"
    try:
        # Never through a link: a symbolic link at CAT/lock must not make a writer truncate
        # and overwrite what it points at.
        fd = open_nofollow(lock_path, os.O_RDWR | os.O_CREAT)
    except OSError as e:
        if e.errno in (errno.EROFS, errno.EACCES, errno.EPERM):
            raise CatalogReadOnly(f"{root}: catalog is read-only ({e.strerror})") from None
        if e.errno in (errno.ELOOP, errno.EINVAL, errno.EISDIR, errno.ENXIO):
            raise CatalogError(
                f"{lock_path}: not a regular file (a link, folder or device); mana will not write it"
            ) from None
        raise
    deadline = time.monotonic() + timeout
    try:
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except OSError as e:
                if e.errno not in (errno.EAGAIN, errno.EACCES):
                    raise
                if time.monotonic() >= deadline:
                    raise CatalogLocked(
                        f"{root}: another writer ({_holder(fd)}) holds the catalog lock; "
                        f"gave up after {timeout:g} s"
                    ) from None
                time.sleep(0.05)
        record = f"{os.getpid():<20}\n".encode()
        os.pwrite(fd, record, 0)
        os.ftruncate(fd, len(record))  # a longer record from an older mana
        yield
    finally:
        os.close(fd)  # closing releases the flock


def _holder(fd: int) -> str:
    """Who holds the lock, as its record in the lock file says: "pid N" (and "no longer
    running" when that pid is gone: then a process it started holds the lock)."""
    text = os.pread(fd, 64, 0).decode(errors="replace").strip()
    if not text.isdigit():
        return "pid unknown"
    pid = int(text)
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return f"pid {pid}, no longer running"
    except PermissionError:
        pass
    return f"pid {pid}"
