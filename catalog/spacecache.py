"""Prepared search spaces in ``CAT/cache/`` (``space-<h>-<sha>.arrow``): the points `mana similar`
compares, so a query in a new process does not prepare them again (a cache, never needed).

Preparing the points of a big catalog (``catalog.similar.Space.of``: every descriptor scaled by
its blocks, the style part centred by content group) takes seconds at 100,000 clips, a query on
them milliseconds (bench/RESULTS.md, "Similar clips"). So a space of at least
``Catalog.snapshot_rows`` clips is kept, per skeleton and part (content, style), as an
uncompressed Arrow IPC file — the clip ids in order, each point's squared length, the points
(float64) — and memory-mapped when read.

It is bound as the index snapshot is (catalog/snapshot.py). ``<h>`` hashes all a space is made
from: the committed index parts with their commit records (records of every kind are committed
with a part, and a committed file is never rewritten), the parts and record files readers left
out, the skeleton id, the part, ``DESCRIPTOR_VERSION`` and the blocks and weights
(``engine.descriptor.BLOCKS``): it is never served for another state of the catalog or another
definition. ``<sha>`` is 32 hex digits of the SHA-256 of its bytes, checked on every read: a
damaged file is a miss (logged in one line) and is rebuilt. It is written by temp file and
rename by the first query that misses it, never by a commit; the older spaces of the same
skeleton and part go then. `mana fsck` lists each space and names a damaged one.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from engine.descriptor import BLOCKS, DESCRIPTOR_VERSION

from .atomic import file_sha256, temp_name

if TYPE_CHECKING:
    from .store import Catalog

log = logging.getLogger("mana.catalog")
KEY = b"mana.space"  # schema metadata: JSON {"key", "skeleton_id", "by"}


@dataclass(frozen=True)
class Prepared:
    """A space's points as read: ``ids`` (n,) clip ids in order, ``points`` (n, d) float64 and
    ``norms2`` (n,) their squared lengths (read-only views of the memory-mapped file)."""

    ids: pa.Array
    points: np.ndarray
    norms2: np.ndarray


def state_key(catalog: Catalog, skeleton_id: str | None, by: str) -> str:
    """What a space of ``catalog`` is made from, as a hex digest; call after ``catalog.clips()``
    (which decides the parts and record files left out)."""
    records = catalog.records
    files = (catalog.derivation_files, catalog.descriptor_files, catalog.tag_edit_files, catalog.suggestion_files)
    blocks = [[name, np.asarray(cols).tolist(), w, cw, fl] for name, cols, w, cw, fl in BLOCKS[by]]
    what = {
        "parts": [[p.name, records.recorded_digest(p)[0]] for p in records.parts()],
        "skipped": sorted(catalog.skipped),
        "records skipped": sorted(name for f in files for name in f.skipped),
        "skeleton": skeleton_id,
        "by": by,
        "descriptor": DESCRIPTOR_VERSION,
        "blocks": blocks,
    }
    return hashlib.sha256(json.dumps(what, sort_keys=True).encode()).hexdigest()


class SpaceFiles:
    """The prepared spaces in a catalog's ``cache/`` folder."""

    def __init__(self, cache_dir: Path):
        self.cache_dir = cache_dir

    @staticmethod
    def prefix(key: str) -> str:
        return f"space-{key[:20]}-"

    def paths(self) -> list[Path]:
        """Every space file in the cache (what ``fsck`` lists)."""
        return sorted(self.cache_dir.glob("space-*.arrow"))

    def check(self, path: Path) -> tuple[dict | None, str]:
        """(its binding {"key", "skeleton_id", "by", "clips"}, "") or (None, why it is unusable)."""
        try:
            meta, _ = self._open(path)
        except (OSError, pa.ArrowException, ValueError) as e:
            return None, str(e).splitlines()[0] if str(e) else type(e).__name__
        return meta, ""

    def _open(self, path: Path) -> tuple[dict, pa.Table]:
        want = path.name.rsplit("-", 1)[-1][: -len(".arrow")]
        with pa.memory_map(str(path)) as source:
            buf = source.read_buffer()
        if len(want) != 32 or hashlib.sha256(buf).hexdigest()[:32] != want:
            raise ValueError("its bytes do not match its name (damaged)")
        table = pa.ipc.open_file(buf).read_all()
        meta = json.loads((table.schema.metadata or {}).get(KEY, b"null"))
        names = ["clip_id", "norms2", "points"]
        if not isinstance(meta, dict) or table.schema.names != names or table.column("points").null_count:
            raise ValueError("not a search space of this mana")
        # A cache file is input like any other: one whose numbers are not all finite would
        # rank clips by NaN distances, so it is refused as a damaged one is.
        values = [pc.list_flatten(table.column("points")), table.column("norms2")]
        if not all(pc.all(pc.is_finite(v)).as_py() is not False for v in values):
            raise ValueError("it holds non-finite numbers (damaged)")
        return {**meta, "clips": table.num_rows}, table

    def read(self, key: str) -> Prepared | None:
        """The space bound to ``key``, or None (a miss: none, or a damaged one, logged)."""
        for path in self.cache_dir.glob(f"{self.prefix(key)}*.arrow"):
            try:
                meta, table = self._open(path)
            except FileNotFoundError:
                continue  # replaced by another query meanwhile
            except (OSError, pa.ArrowException, ValueError) as e:
                log.warning("%s: search space ignored (%s); it is rebuilt", path, str(e).splitlines()[0])
                continue
            if meta.get("key") != key:
                continue
            pts = table.column("points").combine_chunks()
            d = pts.type.list_size
            points = pts.values.to_numpy(zero_copy_only=True).reshape(-1, d) if d else np.zeros((len(pts), 0))
            norms2 = table.column("norms2").combine_chunks().to_numpy(zero_copy_only=True)
            return Prepared(table.column("clip_id").combine_chunks(), points, norms2)
        return None

    def write(self, key: str, skeleton_id: str | None, by: str, space: Prepared) -> None:
        """Keep ``space`` under ``key``, replacing the older spaces of this skeleton and part.
        Best effort: a read-only catalog answers queries still, only without the cache."""
        d = space.points.shape[1]
        points = pa.FixedSizeListArray.from_arrays(pa.array(np.ascontiguousarray(space.points).ravel()), d)
        meta = {KEY: json.dumps({"key": key, "skeleton_id": skeleton_id, "by": by})}
        table = pa.table({"clip_id": space.ids, "norms2": pa.array(space.norms2), "points": points})
        table = table.replace_schema_metadata(meta)
        prefix = self.prefix(key)
        tmp = self.cache_dir / temp_name(f"{prefix}.arrow")
        try:
            self.cache_dir.mkdir(exist_ok=True)
            with pa.OSFile(str(tmp), "wb") as sink, pa.ipc.new_file(sink, table.schema) as writer:
                writer.write_table(table)
            path = self.cache_dir / f"{prefix}{file_sha256(tmp)[:32]}.arrow"
            os.replace(tmp, path)
            for old in self.paths():
                binding = self._binding(old)
                if old != path and binding in (None, (skeleton_id, by)):
                    old.unlink(missing_ok=True)
        except OSError:
            pass
        finally:
            tmp.unlink(missing_ok=True)

    def _binding(self, path: Path) -> tuple[str | None, str] | None:
        """(skeleton id, part) of a space file from its schema alone (no hash), or None when it
        is unreadable (a damaged file of any space: replaced as well)."""
        try:
            with pa.memory_map(str(path)) as source:
                meta = json.loads((pa.ipc.open_file(source).schema.metadata or {}).get(KEY, b"null"))
            return (meta["skeleton_id"], meta["by"])
        except (OSError, pa.ArrowException, ValueError, KeyError, TypeError):
            return None


def survey(catalog: Catalog) -> list[tuple[Path, str, bool]]:
    """Each space file of the catalog's cache with what it is, and whether that is a problem
    (`mana fsck`): (path, one line, damaged). Call after ``catalog.clips()``."""
    files = SpaceFiles(catalog.cache_dir)
    out = []
    for path in files.paths():
        meta, why = files.check(path)
        if meta is None:
            out.append((path, f"a search space that cannot be used ({why}); never served, rebuilt by the next "
                              "`mana similar`; delete it", True))  # fmt: skip
            continue
        current = meta.get("key") == state_key(catalog, meta.get("skeleton_id"), str(meta.get("by")))
        what = "the current index's" if current else "an earlier index's (replaced by the next `mana similar`)"
        out.append((path, f"search space by {meta.get('by')} of skeleton {meta.get('skeleton_id')}, "
                          f"{meta['clips']:,} clips: {what} (a cache)", False))  # fmt: skip
    return out
