"""How mana writes a file inside a catalog: under a temporary name, flushed, renamed into place
(catalog/README.md, "Commit protocol"), and opened without following symbolic links.

Every temporary name mana writes is listed here (catalog/README.md, "Temporary files"): what
fsck lists and ``--repair`` may remove. Anything else in the catalog is never touched. Every
one ends in ".tmp", so no glob an analyst points at the catalog (DuckDB's 'index/*.parquet'
matches hidden files too, 'shards/*.h5', 'runs/*.json') can pick up a half-written file; the
names without the suffix are what a mana from before wrote, still listed so repair removes them.
"""

from __future__ import annotations

import errno
import hashlib
import os
import re
import stat
import uuid
from collections.abc import Callable
from pathlib import Path

TMP_SUFFIX = ".tmp"
ATOMIC_TMP = re.compile(r"\.tmp-[0-9a-f]+-.+")  # atomic_write: shards, parts, records, skeletons, runs, snapshots
CACHE_TMP = re.compile(r"\.tmp-[0-9a-f]+\.(npz|failed)(\.tmp)?")  # ResultCache entries
# ReportWriter's folder while it is written (and an earlier report it replaces, on its way out);
# the page and streamed blocks of a mana before, when a report was one file.
REPORT_TMP = re.compile(r"\..+\.report\.tmp|\..+\.html(\.blocks)?\.tmp")


def temp_name(final: str) -> str:
    """The temporary name a file is written under before its rename to ``final``: hidden,
    unique, and ending in ``.tmp`` (no ``*.parquet``, ``*.h5`` or ``*.json`` glob matches it)."""
    return f".tmp-{uuid.uuid4().hex}-{final}{TMP_SUFFIX}"


def fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write(path: Path, write: Callable[[Path], object]) -> None:
    """``write(tmp_path)``, flush to disk, rename over ``path``; no partial file ever visible."""
    tmp = path.with_name(temp_name(path.name))
    try:
        write(tmp)
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
        fsync_dir(path.parent)
    finally:
        if tmp.exists():
            tmp.unlink()


def file_sha256(path: Path) -> str:
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def listdir(d: Path) -> list[Path]:
    """The entries of a real folder (none for a symbolic link, a file, or an unreadable one)."""
    try:
        return list(d.iterdir()) if d.is_dir() and not d.is_symlink() else []
    except OSError:
        return []


def open_nofollow(path: Path, flags: int = os.O_RDONLY, mode: int = 0o644) -> int:
    """A file descriptor for ``path`` that is a regular file, never through a symbolic link
    (``O_NOFOLLOW``, checked with ``fstat``): what mana opens inside a catalog. Raises
    ``OSError`` (``ELOOP`` for a link, ``EISDIR``/``ENXIO``-like for anything not a file)."""
    fd = os.open(path, flags | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC, mode)
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise OSError(errno.EINVAL, "not a regular file", str(path))
        os.set_blocking(fd, True)
    except BaseException:
        os.close(fd)
        raise
    return fd


def creation_refused(folder: Path) -> OSError | None:
    """Why a file cannot be created in ``folder`` (the OSError), or None if it can. A read-only
    mount (which stops root too) shows only when a file is created, so one is: an unnamed
    temporary file where the platform has them, which nothing can leave behind."""
    import tempfile

    try:
        with tempfile.TemporaryFile(dir=folder, prefix=".tmp-", suffix=TMP_SUFFIX):
            pass
    except OSError as e:
        return e
    return None
