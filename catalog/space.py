"""A full disk, said in one line naming the file, before it breaks what writes it.

A write that runs out of room fails in ways worse than an ``OSError``: HDF5 leaves a shard's
library state broken (its close raises a ``RuntimeError``, and the interpreter can crash at
exit freeing it), SQLite fails the temporary Prefect API's start (which Prefect then retries
until its timeout). So the catalog's writers check the room first (``check_room``), keeping
``RESERVE`` free for what a run writes besides its clips (its record, Prefect's database),
and an ENOSPC that still happens is said as one line by ``disk_full_message``.
"""

from __future__ import annotations

import errno
import os
import re
import shutil
from pathlib import Path

RESERVE = 2**20  # left free by the catalog's writers: small files they write next (a record, a skeleton)
RUN_RESERVE = 8 * 2**20  # by an enrich run's: its record, and Prefect's database if in the catalog
PER_CLIP = 16 * 2**10  # a clip's HDF5 groups, attributes and index row, besides its arrays

_H5_FILENAME = re.compile(r"filename = '([^']*)'")
_NO_SPACE = ("No space left on device", "database or disk is full", "errno = 28")


class DiskFull(OSError):
    """No room left (ENOSPC) for a file: one line naming it."""

    def __init__(self, path: str | os.PathLike[str], detail: str = ""):
        self.path = str(path)
        super().__init__(errno.ENOSPC, f"disk full while writing {self.path}" + (f" ({detail})" if detail else ""))

    @classmethod
    def said(cls, message: str) -> DiskFull:
        """The error of a message ``str(DiskFull)`` gave (from another process)."""
        e = cls.__new__(cls)
        OSError.__init__(e, errno.ENOSPC, message)
        e.path = None
        return e

    def __reduce__(self):
        return DiskFull.said, (self.strerror,)

    def __str__(self) -> str:
        return self.strerror


def _mb(n: float) -> str:
    return f"{n / 2**20:.1f} MB"


def free_bytes(path: str | os.PathLike[str]) -> int:
    """Free bytes, for this process, on the file system of ``path`` (or of its nearest
    existing parent)."""
    p = Path(path)
    while not p.exists() and p != p.parent:
        p = p.parent
    return shutil.disk_usage(p).free


def check_room(path: str | os.PathLike[str], need: int, reserve: int = RESERVE) -> None:
    """Raise ``DiskFull`` naming ``path`` unless ``need`` bytes fit there with ``reserve`` to
    spare."""
    free = free_bytes(path)
    if free < need + reserve:
        raise DiskFull(path, f"{_mb(free)} free, needs {_mb(need)} and {_mb(reserve)} to spare")


def clips_bytes(motions) -> int:
    """About what a commit of these Motions writes (its shard and index part)."""
    total = 0
    for m in motions:
        total += PER_CLIP + m.channels.size * 8 + m.skeleton.offsets.nbytes + m.skeleton.end_offsets.nbytes
    return total


def no_space(e: BaseException | None) -> BaseException | None:
    """The error, in ``e`` or the errors it was raised from or during, that says the disk is
    full (an ENOSPC ``OSError``; HDF5's and SQLite's own errors that say so), or None."""
    seen = set()
    while e is not None and id(e) not in seen:
        seen.add(id(e))
        if isinstance(e, OSError) and e.errno in (errno.ENOSPC, errno.EDQUOT):
            return e
        if any(s in str(e) for s in _NO_SPACE):
            return e
        e = e.__cause__ or e.__context__
    return None


def disk_full_message(e: BaseException) -> str | None:
    """``disk full while writing FILE`` for an error that says the disk is full, else None."""
    found = no_space(e)
    if found is None:
        return None
    if isinstance(found, DiskFull):
        return str(found)
    path = getattr(found, "filename", None)
    if not path:
        m = _H5_FILENAME.search(str(found))
        path = m.group(1) if m else None
    return f"disk full while writing {path}" if path else "disk full (no space left on device)"
