"""A merged, memory-mappable copy of a big index in ``CAT/cache/`` (a cache, never needed).

Decoding every Parquet part costs ~100 ms per 100,000 rows; an uncompressed Arrow copy of the
merged index, memory-mapped, loads in a few ms, plus the time to hash its bytes (about half the
parts' decoding, bench/RESULTS.md "Index checks"). It is named by a hash of the committed part
names (so it can never describe another index) and by the SHA-256 of its own bytes (checked on
every load: a damaged copy is a miss, and the parts are read), written atomically by the first
reader that misses it, never by a commit, and older copies are removed. Only an index whose
every part passed its check is snapshotted.

A snapshot also carries the commit records of the parts it was made from (their recorded
SHA-256, in the Arrow file's schema metadata), checked against the records on every load: a
snapshot copied from another catalog, or made before a part was replaced, is a miss even when
its own bytes are whole. What it holds is spot-checked by the catalog against a part it names
(``Catalog.table``), and compared whole with the parts by ``fsck``.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from pathlib import Path

import pyarrow as pa
import pyarrow.compute as pc

from .atomic import file_sha256, temp_name
from .schema import INDEX_SCHEMA

log = logging.getLogger("mana.catalog")
BINDING = b"mana.parts"  # schema metadata: JSON [[part name, recorded SHA-256], ...]


class IndexSnapshots:
    """The index snapshots in a catalog's ``cache/`` folder, by the committed part names."""

    def __init__(self, cache_dir: Path):
        self.cache_dir = cache_dir

    @staticmethod
    def prefix(key: tuple[str, ...]) -> str:
        return "index-" + hashlib.sha256("\n".join(key).encode()).hexdigest()[:20] + "-"

    def paths(self) -> list[Path]:
        """Every snapshot file in the cache (what ``fsck`` checks)."""
        return sorted(self.cache_dir.glob("index-*.arrow"))

    def read(self, key: tuple[str, ...], records: list[list[str | None]] | None = None) -> pa.Table | None:
        """The snapshot of the index made of the parts named ``key``, or None (a miss).
        ``records``: [[part name, recorded SHA-256], ...] of those parts, as the commit records
        say now; a snapshot made from other records is a miss (logged)."""
        prefix = self.prefix(key)
        for path in self.cache_dir.glob(f"{prefix}*.arrow"):
            want = path.name[len(prefix) : -len(".arrow")]
            try:
                with pa.memory_map(str(path)) as source:
                    buf = source.read_buffer()
                    if hashlib.sha256(buf).hexdigest()[: len(want)] != want or len(want) != 32:
                        log.warning("%s: damaged index snapshot ignored (its bytes do not match its name)", path)
                        continue
                    table = pa.ipc.open_file(buf).read_all()
            except (OSError, pa.ArrowException):
                continue
            if not table.schema.equals(INDEX_SCHEMA):
                continue
            if records is not None and _binding(table) != records:
                log.warning("%s: index snapshot ignored (made from other commit records than the index's)", path)
                continue
            return table.replace_schema_metadata(None)
        return None

    def write(self, key: tuple[str, ...], table: pa.Table, records: list[list[str | None]] | None = None) -> None:
        """Keep ``table`` as the snapshot of the parts named ``key`` (with their commit
        ``records``), replacing older ones."""
        table = table.replace_schema_metadata({BINDING: json.dumps(records or [])})

        def write(tmp: Path) -> None:
            with pa.OSFile(str(tmp), "wb") as sink, pa.ipc.new_file(sink, table.schema) as writer:
                writer.write_table(table)

        prefix = self.prefix(key)
        tmp = self.cache_dir / temp_name(f"{prefix}.arrow")
        try:
            self.cache_dir.mkdir(exist_ok=True)
            write(tmp)
            path = self.cache_dir / f"{prefix}{file_sha256(tmp)[:32]}.arrow"
            os.replace(tmp, path)
            for old in self.cache_dir.glob("index-*.arrow"):
                if old != path:
                    old.unlink(missing_ok=True)
        except OSError:
            pass  # a read-only catalog still answers queries, only without the snapshot
        finally:
            tmp.unlink(missing_ok=True)


def _binding(table: pa.Table) -> list | None:
    try:
        return json.loads((table.schema.metadata or {}).get(BINDING, b"null"))
    except ValueError:
        return None


def same_rows(table: pa.Table, rows: pa.Table) -> bool:
    """Whether ``table`` holds every row of ``rows`` as it is (by clip id)."""
    at = pc.index_in(rows.column("clip_id"), value_set=table.column("clip_id"))
    if at.null_count:
        return False
    return table.take(at).equals(rows)
