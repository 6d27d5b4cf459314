"""Where mana may write a file: the one check for every path a user names as output, the
atomic writer every output goes through, and the open primitive under both.

A user-named output (``-o``, ``--output``, ``--report``, ``--export``) must be a regular file
or nothing yet: a device (``/dev/full``), a FIFO, a folder where a file is expected, or a
symbolic link to a file outside the folder it sits in is refused, and so is any path inside a
mana catalog (a folder with a ``catalog.json`` of the mana-catalog format, or under one): no
command writes into a catalog's folders except through the catalog. Each refusal is a
:class:`PathRefused`, one line naming the path and what is wrong.

This module imports nothing else of the catalog, so the catalog's own storage can use
:func:`open_nofollow` for its internal files.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import secrets
import stat
from collections.abc import Iterator
from pathlib import Path
from typing import IO

CATALOG_MARKER = "catalog.json"
CATALOG_FORMAT = "mana-catalog"  # catalog.json's "format" (catalog/store.py's FORMAT)
_MARKER_LIMIT = 1 << 16  # bytes of a catalog.json read to tell its format: the real one is ~100

PathLike = str | os.PathLike[str]


class PathRefused(OSError):
    """A path mana will not write (or open): the message is one line naming it and why.

    An ``OSError``, as the kernel's own refusals of such a path are (``ELOOP``, ``EISDIR``):
    every command already reports an ``OSError`` as one line without a traceback.
    """


def _kind(mode: int) -> str:
    """What a file of ``mode`` is, for a message: "a folder", "a FIFO", …"""
    for test, name in (
        (stat.S_ISREG, "a file"),
        (stat.S_ISDIR, "a folder"),
        (stat.S_ISFIFO, "a FIFO"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISSOCK, "a socket"),
        (stat.S_ISLNK, "a symbolic link"),
    ):
        if test(mode):
            return name
    return "not a regular file"


def open_nofollow(path: PathLike, flags: int, mode: int = 0o666) -> int:
    """``os.open`` that opens a regular file and nothing else; the descriptor it returns.

    ``O_NOFOLLOW`` refuses a symbolic link in the last component, ``O_NONBLOCK`` keeps the
    open of a FIFO from waiting for its other end (it is cleared again on the descriptor
    returned), and ``fstat`` on the open descriptor refuses whatever is not a regular file,
    so no check-then-open race lets a device or FIFO through.

    Parameters
    ----------
    path : str or PathLike
    flags : int
        ``os.O_*`` flags (``O_RDONLY``, ``O_WRONLY | O_CREAT | O_EXCL``, …).
    mode : int
        Permissions of a file created (the umask applies, as for any new file).

    Returns
    -------
    int
        An open file descriptor, blocking, close-on-exec.

    Raises
    ------
    PathRefused
        If ``path`` is a symbolic link, or opens as anything but a regular file.
    OSError
        Whatever else ``os.open`` raises (no such file, no permission, …).
    """
    extra = os.O_NOFOLLOW | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(path, flags | extra, mode)
    except OSError as e:
        if e.errno == errno.ELOOP:
            raise PathRefused(f"{path}: is a symbolic link; mana opens only regular files") from None
        if e.errno == errno.ENXIO:  # a FIFO no one reads, opened to write without waiting
            raise PathRefused(f"{path}: is a FIFO or a device, not a regular file") from None
        raise
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise PathRefused(f"{path}: is {_kind(st.st_mode)}, not a regular file")
        os.set_blocking(fd, True)
    except BaseException:
        os.close(fd)
        raise
    return fd


def _catalog_of(path: Path) -> Path | None:
    """The mana catalog holding ``path`` (``path`` itself or a folder above it), if any."""
    for folder in (path, *path.parents):
        try:
            fd = open_nofollow(folder / CATALOG_MARKER, os.O_RDONLY)
        except OSError:  # none there, a folder, a link: not a catalog's marker
            continue
        with os.fdopen(fd, "rb") as f:
            head = f.read(_MARKER_LIMIT)
        try:
            info = json.loads(head)
        except ValueError:
            continue
        if isinstance(info, dict) and info.get("format") == CATALOG_FORMAT:
            return folder
    return None


def _target(path: Path, folder: bool) -> Path:
    """The path a write to ``path`` lands on, once its last component is checked: ``path``
    itself, or where a symbolic link to a file in the same folder points."""
    try:
        st = path.lstat()
    except FileNotFoundError:
        return path
    if stat.S_ISLNK(st.st_mode):
        try:
            real = path.resolve(strict=False)
            st = real.stat()
        except FileNotFoundError:  # a link to nothing yet: the write creates its target
            st = None
        except (OSError, RuntimeError):  # a loop of links
            raise PathRefused(f"{path}: is a symbolic link that leads nowhere") from None
        if folder:
            if st is not None and not stat.S_ISDIR(st.st_mode):
                raise PathRefused(f"{path}: is a link to {_kind(st.st_mode)}, not a folder")
            return real
        if real.parent != path.parent.resolve():
            raise PathRefused(f"{path}: is a symbolic link to {real}, outside its folder; give the file itself")
        if st is not None and not stat.S_ISREG(st.st_mode):
            raise PathRefused(f"{path}: is a link to {_kind(st.st_mode)}, not a regular file")
        return real
    if folder:
        if not stat.S_ISDIR(st.st_mode):
            raise PathRefused(f"{path}: is {_kind(st.st_mode)}, not a folder")
    elif not stat.S_ISREG(st.st_mode):
        raise PathRefused(f"{path}: is {_kind(st.st_mode)}, not a regular file")
    return path


def check_output(path: PathLike, *, folder: bool = False) -> Path:
    """Check a user-named output path where it enters, before any work is done for it.

    Parameters
    ----------
    path : str or PathLike
        A file to write (or, with ``folder``, a folder to write files into); it need not exist.
    folder : bool
        ``path`` names a folder (``mana export -o DIR``): a folder, or a link to one, or nothing.

    Returns
    -------
    Path
        The path a write lands on: ``path``, or the target of a link to a file in its folder.

    Raises
    ------
    PathRefused
        If ``path`` is a device, a FIFO, a socket, a folder where a file is expected (or a file
        where a folder is), a link to a file outside its folder, or inside a mana catalog.
    """
    given = Path(path)
    real = _target(given, folder)
    catalog = _catalog_of(real.resolve(strict=False))
    if catalog is not None:
        raise PathRefused(
            f"{given}: is inside the mana catalog {catalog}; nothing is written into a catalog "
            "except through it (choose a path outside)"
        )
    return real


def temp_path(path: Path, tag: str = "") -> Path:
    """A unique hidden name next to ``path`` for writing it: ``.<stem>.<random><suffix><tag>.tmp``
    (``.walk.1f2e3d4c.bvh.tmp``: no ``*.bvh``, ``*.html`` or ``*.png`` glob matches it, and the
    catalog's patterns for its reports' temporary files, ``.*.html.tmp``, do)."""
    return path.with_name(f".{path.stem}.{secrets.token_hex(4)}{path.suffix}{tag}.tmp")


def _fsync_folder(folder: Path) -> None:
    fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_output(path: PathLike, *, binary: bool = False) -> Iterator[IO]:
    """Write ``path`` whole or not at all: a file object on a new temporary file in the same
    folder (``O_CREAT | O_EXCL | O_NOFOLLOW``, checked with ``fstat``), flushed to disk and
    renamed over ``path`` when the block ends; removed if it raises.

    The folder is created if missing. ``path`` is checked as by :func:`check_output` (without
    the catalog check: the catalog writes its own reports this way) when the block starts and
    again just before the rename, so the rename never replaces a device, a FIFO or a folder.

    Parameters
    ----------
    path : str or PathLike
    binary : bool
        A binary file object; else text, UTF-8, ``\\n`` line ends.

    Yields
    ------
    IO
        The temporary file, open for writing.
    """
    given = Path(path)
    final = _target(given, folder=False)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_path(final)
    fd = open_nofollow(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL)
    try:
        with os.fdopen(fd, "wb") if binary else os.fdopen(fd, "w", encoding="utf-8", newline="\n") as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        _target(given, folder=False)  # something put there meanwhile is not replaced either
        os.replace(tmp, final)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_folder(final.parent)
