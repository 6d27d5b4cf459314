"""Where mana may write a file: the one check for every path a user names as output, and the
atomic writer every output goes through (on ``catalog.atomic.open_nofollow``, the catalog's
own primitive, re-exported here for the layers above).

A user-named output (``-o``, ``--output``, ``--report``, ``--export``) must be a regular file
or nothing yet: a device (``/dev/full``), a FIFO, a folder where a file is expected, or a
symbolic link to a file outside the folder it sits in is refused, and so is any path inside a
mana catalog (a folder with a ``catalog.json`` of the mana-catalog format, or under one): no
command writes into a catalog's folders except through the catalog. Each refusal is a
:class:`PathRefused`, one line naming the path and what is wrong.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import secrets
import shutil
import stat
from collections.abc import Iterator
from pathlib import Path
from typing import IO

from engine.files import file_kind

from .atomic import fsync_dir, open_nofollow
from .errors import CatalogError
from .marker import CATALOG_MARKER, FORMAT

__all__ = [
    "PathRefused",
    "atomic_output",
    "check_output",
    "folder_target",
    "open_nofollow",
    "publish_folder",
    "staged_folder",
    "temp_path",
]

_MARKER_LIMIT = 1 << 16  # bytes of a catalog.json read to tell its format: the real one is ~100

PathLike = str | os.PathLike[str]


class PathRefused(CatalogError):
    """A path mana will not write: the message is one line naming it and why (bad input, of
    the catalog layer's family, as every command reports it)."""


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
        if isinstance(info, dict) and info.get("format") == FORMAT:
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
                raise PathRefused(f"{path}: is a link to {file_kind(st.st_mode)}, not a folder")
            return real
        if real.parent != path.parent.resolve():
            raise PathRefused(f"{path}: is a symbolic link to {real}, outside its folder; give the file itself")
        if st is not None and not stat.S_ISREG(st.st_mode):
            raise PathRefused(f"{path}: is a link to {file_kind(st.st_mode)}, not a regular file")
        return real
    if folder:
        if not stat.S_ISDIR(st.st_mode):
            raise PathRefused(f"{path}: is {file_kind(st.st_mode)}, not a folder")
    elif not stat.S_ISREG(st.st_mode):
        raise PathRefused(f"{path}: is {file_kind(st.st_mode)}, not a regular file")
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
    fd = open_nofollow(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)  # the umask decides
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
    fsync_dir(final.parent)


def folder_target(path: PathLike) -> Path:
    """The folder a write of a folder output lands on (``path``, or where a link to a folder
    points), checked as by :func:`check_output` ``(folder=True)`` without the catalog check."""
    return _target(Path(path), folder=True)


def staged_folder(path: PathLike, tag: str) -> tuple[Path, Path]:
    """A new, empty, hidden folder next to ``path`` to write a folder output in, before
    ``publish_folder`` puts it in place: ``(final, staged)``. The staged name is
    ``temp_path(final, tag)`` (``.<name>.<random><tag>.tmp``). ``path`` is checked as a folder
    output (a folder, a link to one, or nothing; without the catalog check, as ``atomic_output``)."""
    final = _target(Path(path), folder=True)
    final.parent.mkdir(parents=True, exist_ok=True)
    staged = temp_path(final, tag)
    staged.mkdir()  # not exist_ok: the random name is ours alone
    return final, staged


def publish_folder(staged: Path, final: Path, old: Path | None = None) -> None:
    """Put the folder ``staged`` in place of ``final``, whole: its files are flushed to disk,
    then one rename makes it ``final`` (an empty folder there is replaced by the rename
    itself). A folder ``final`` that is not empty is first renamed to ``old`` (a temporary name
    the caller gives, which its own temporary-file pattern matches) and removed after, so that
    no moment shows a mixture of the two. The caller decides beforehand whether ``final`` may
    be replaced."""
    for dirpath, _, names in os.walk(staged):
        for name in names:
            fd = open_nofollow(Path(dirpath) / name, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        fsync_dir(Path(dirpath))
    _target(final, folder=True)  # something put there meanwhile is not replaced
    try:
        os.rename(staged, final)
    except OSError as e:
        if e.errno not in (errno.ENOTEMPTY, errno.EEXIST) or old is None:
            raise
        os.rename(final, old)
        os.rename(staged, final)
        shutil.rmtree(old, ignore_errors=True)
    fsync_dir(final.parent)
