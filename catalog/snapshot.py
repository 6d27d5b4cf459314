"""A merged, memory-mappable copy of a big index in ``CAT/cache/`` (a cache, never needed).

Decoding every Parquet part costs ~100 ms per 100,000 rows; an uncompressed Arrow copy of the
merged index, memory-mapped, loads in a few ms, plus the time to hash its bytes (about half the
parts' decoding, bench/RESULTS.md "Index checks"). It is named by a hash of the committed part
names (so it can never describe another index) and by the SHA-256 of its own bytes (checked on
every load: a damaged copy is a miss, and the parts are read), written atomically by the first
reader that misses it, never by a commit, and older copies are removed. Only an index whose
every part passed its check is snapshotted.
"""

from __future__ import annotations

import hashlib
import logging
import os
from pathlib import Path

import pyarrow as pa

from .atomic import file_sha256, temp_name
from .schema import INDEX_SCHEMA

log = logging.getLogger("mana.catalog")


class IndexSnapshots:
    """The index snapshots in a catalog's ``cache/`` folder, by the committed part names."""

    def __init__(self, cache_dir: Path):
        self.cache_dir = cache_dir

    @staticmethod
    def _prefix(key: tuple[str, ...]) -> str:
        return "index-" + hashlib.sha256("\n".join(key).encode()).hexdigest()[:20] + "-"

    def read(self, key: tuple[str, ...]) -> pa.Table | None:
        """The snapshot of the index made of the parts named ``key``, or None (a miss)."""
        prefix = self._prefix(key)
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
            if table.schema.equals(INDEX_SCHEMA):
                return table
        return None

    def write(self, key: tuple[str, ...], table: pa.Table) -> None:
        """Keep ``table`` as the snapshot of the parts named ``key``, replacing older ones."""

        def write(tmp: Path) -> None:
            with pa.OSFile(str(tmp), "wb") as sink, pa.ipc.new_file(sink, table.schema) as writer:
                writer.write_table(table)

        prefix = self._prefix(key)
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
