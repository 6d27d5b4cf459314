"""The catalog's errors: each a one-line message naming the catalog, file or clip."""

from __future__ import annotations

# What h5py raises on a damaged shard (a truncated file, an overwritten object header or
# attribute): any of these is a CatalogError naming the shard and the clip, never a traceback.
SHARD_ERRORS = (OSError, KeyError, ValueError, RuntimeError, TypeError)


class CatalogError(ValueError):
    """A user-facing catalog problem, one line naming the catalog or clip."""


class CatalogLocked(CatalogError):
    """Another writer holds the catalog's lock."""


class CatalogReadOnly(CatalogError):
    """The catalog cannot be written (a read-only mount, or no write permission)."""


class UnknownClip(CatalogError):
    """No clip (or more than one) matches the given id."""


def first_line(e: BaseException) -> str:
    """The first line of an exception's message (its type's name if it has none)."""
    return str(e).splitlines()[0] if str(e) else type(e).__name__
