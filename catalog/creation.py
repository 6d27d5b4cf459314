"""Making a catalog folder, and telling at once whether one can be written (catalog/README.md,
"Commit protocol")."""

from __future__ import annotations

import errno
import json
import os
from datetime import UTC, datetime
from pathlib import Path

from . import derivations
from .atomic import ATOMIC_TMP, creation_refused, fsync_dir, temp_name
from .errors import CatalogError, CatalogReadOnly
from .marker import FORMAT
from .schema import INDEX_VERSION

LAYOUT = ("shards", "index", "skeletons", "cache", derivations.FOLDER)  # what ``make_catalog`` makes first


def utc_now() -> datetime:
    """Now, in UTC (commit times, batch names)."""
    return datetime.now(UTC)


def make_catalog(root: Path) -> None:
    """Make an empty catalog at ``root``, unless one is there already.

    Safe against another process creating the same catalog at the same moment: the
    marker ``catalog.json`` is written whole under a temporary name and hard-linked into
    place last, and the link fails if the other process's marker is already there, which
    then stands. A folder holding only what such a creation makes is not "not empty".
    """
    root = Path(root)
    marker = root / "catalog.json"
    if not marker.is_file():
        if root.exists() and not _being_created(root):
            raise CatalogError(f"{root}: exists, is not empty and is not a mana catalog")
        try:
            for sub in LAYOUT:
                (root / sub).mkdir(parents=True, exist_ok=True)
            info = {"format": FORMAT, "index_version": INDEX_VERSION, "created_at": utc_now().isoformat()}
            tmp = root / "index" / temp_name("catalog.json")
            try:
                tmp.write_text(json.dumps(info, indent=2) + "\n")
                fd = os.open(tmp, os.O_RDONLY)
                try:
                    os.fsync(fd)
                finally:
                    os.close(fd)
                try:
                    os.link(tmp, marker)
                except FileExistsError:
                    pass  # another process created it first
                fsync_dir(root)
            finally:
                tmp.unlink(missing_ok=True)
        except OSError as e:
            if e.errno in (errno.EROFS, errno.EACCES, errno.EPERM):
                raise CatalogReadOnly(f"{root}: catalog is read-only ({e.strerror})") from None
            raise


def check_writable(root: Path) -> None:
    """Raise ``CatalogReadOnly`` at once if the catalog at ``root`` cannot be written: a file
    cannot be created in its folder (``atomic.creation_refused``), or ``os.access`` refuses a
    folder inside."""
    if (e := creation_refused(root)) is not None:
        raise CatalogReadOnly(f"{root}: catalog is read-only ({e.strerror or e})")
    for sub in LAYOUT:
        d = root / sub
        if d.is_dir() and not os.access(d, os.W_OK | os.X_OK):
            raise CatalogReadOnly(f"{root}: catalog is read-only (cannot write in {d})")


def _being_created(root: Path) -> bool:
    """Whether ``root`` holds only what ``Catalog.create`` makes before its marker: another
    process is creating a catalog here (or has just done so)."""
    try:
        names = set(os.listdir(root))
        if "catalog.json" in names:
            return True
        if not names <= set(LAYOUT):
            return False
        for sub in names:
            inside = os.listdir(root / sub)
            if any(not (sub == "index" and ATOMIC_TMP.fullmatch(n) and "-catalog.json" in n) for n in inside):
                return (root / "catalog.json").is_file()  # created meanwhile, then written to
    except (NotADirectoryError, FileNotFoundError):
        return False
    return True
