"""Record files: rows beside the index that a commit adds without rewriting any index row.

Each kind lives in its own folder, ``CAT/<folder>/<folder>-<batch>.parquet``: derivation
records (catalog/derivations.py), descriptor records (catalog/descriptors.py). A commit writes
the file before its batch's index part, its SHA-256 is the root attribute ``<kind>_sha256`` of
the batch's shard (fsynced with the shard), and the rename of the batch's index part commits
it (catalog/README.md, "Commit protocol"). A file whose part is missing is a killed commit's:
an orphan. A file is checked once, when first read: readable, its kind's schema, its bytes the
ones its shard recorded, every record of its own batch.
"""

from __future__ import annotations

import hashlib
import logging
from collections.abc import Iterable
from pathlib import Path

import h5py
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from .errors import SHARD_ERRORS, first_line

log = logging.getLogger("mana.catalog")


def batch_of(path: Path) -> str:
    """The batch of a record file ``<folder>-<batch>.parquet``."""
    return path.name.split("-", 1)[1][: -len(".parquet")] if "-" in path.name else ""


def to_bytes(records: list[dict], schema: pa.Schema | None = None) -> bytes:
    """Records as the Parquet file a commit writes (its digest goes on the shard first); the
    derivation records' schema unless another is given."""
    if schema is None:
        from .schema import DERIVATION_SCHEMA

        schema = DERIVATION_SCHEMA
    sink = pa.BufferOutputStream()
    pq.write_table(pa.Table.from_pylist(records, schema=schema), sink)
    return sink.getvalue().to_pybytes()


def mismatch(schema: pa.Schema, ours: pa.Schema) -> str | None:
    """Why a file with this schema is not a file of ``ours``, or None when it is one."""
    if schema.names != ours.names:
        return f"columns {schema.names} are not {ours.names}"
    for f in schema:
        if not f.type.equals(ours.field(f.name).type):
            return f"column {f.name!r} is {f.type}, not {ours.field(f.name).type}"
    return None


class RecordFiles:
    """The record files of one kind in a catalog, each checked once against its commit record
    when first read (files are never rewritten)."""

    def __init__(self, root: Path, folder: str, digest_attr: str, schema: pa.Schema, what: str):
        self.dir = root / folder
        self.folder = folder
        self.digest_attr = digest_attr
        self.schema = schema
        self.what = what
        self.shards = root / "shards"
        self._tables: dict[str, pa.Table] = {}
        self.skipped: dict[str, str] = {}  # file name → why it was left out

    def file_name(self, batch: str) -> str:
        return f"{self.folder}-{batch}.parquet"

    def paths(self) -> list[Path]:
        return sorted(self.dir.glob(f"{self.folder}-*.parquet"))

    def check(self, path: Path) -> tuple[pa.Table | None, str | None]:
        """(the file's records, None), or (None, why it cannot be trusted): unreadable, not the
        kind's schema, or its bytes not the ones its batch's shard recorded."""
        try:
            data = path.read_bytes()
        except OSError as e:
            return None, f"unreadable ({e.strerror})"
        try:
            pf = pq.ParquetFile(pa.BufferReader(data))
            why = mismatch(pf.schema_arrow, self.schema)
            if why is not None:
                return None, f"not {self.what} (catalog/schema.py): {why}"
            rows = pf.read().cast(self.schema)
        except (pa.ArrowException, OSError, ValueError) as e:
            return None, f"unreadable Parquet ({first_line(e)})"
        shard = self.shards / f"shard-{batch_of(path)}.h5"
        try:
            with h5py.File(shard, "r") as f:
                recorded = f.attrs.get(self.digest_attr)
        except FileNotFoundError:
            recorded = None
        except SHARD_ERRORS as e:
            return None, f"its commit record is in shards/{shard.name}, which is unreadable ({first_line(e)})"
        if recorded is None:
            return None, "not in the commit record (the catalog did not write it)"
        if hashlib.sha256(data).hexdigest() != str(recorded):
            return None, "does not match its commit record (changed since it was committed)"
        if pc.any(pc.not_equal(rows.column("batch"), batch_of(path))).as_py():
            return None, "holds records of another commit"
        return rows, None

    def committed(self, parts: Iterable[str]) -> pa.Table:
        """The records of the commits whose index parts are ``parts`` (committed and accepted):
        a file without its part is a killed commit's (an orphan), and one whose part was left
        out goes with it. A file that fails its check is left out with a one-line warning."""
        accepted = set(parts)
        good = []
        for path in self.paths():
            if f"part-{batch_of(path)}.parquet" not in accepted or path.name in self.skipped:
                continue
            if path.name not in self._tables:
                rows, why = self.check(path)
                if rows is None:
                    self.skipped[path.name] = why or ""
                    log.warning("%s: skipped, %s; see `mana fsck`", path, why)
                    continue
                self._tables[path.name] = rows
            good.append(self._tables[path.name])
        return pa.concat_tables(good) if good else self.schema.empty_table()

    def accept(self, name: str, rows: pa.Table) -> None:
        """Keep a file's records that a check (``fsck``) has just passed."""
        self._tables[name] = rows

    def orphans(self, parts: Iterable[str]) -> list[Path]:
        """Files whose commit never happened: no index part of their batch."""
        present = set(parts)
        return [p for p in self.paths() if f"part-{batch_of(p)}.parquet" not in present]


def clip_problems(index: pa.Table, records: pa.Table) -> list[str | None]:
    """Per record, why its clip is not the index's (a record names the clip and its digest),
    or None: every record kind is checked against the index this way."""
    at = pc.index_in(records.column("clip_id"), value_set=index.column("clip_id")).to_pylist()
    digests = index.column("digest")
    out: list[str | None] = []
    for i, r in enumerate(records.select(["clip_id", "digest"]).to_pylist()):
        if at[i] is None:
            out.append(f"names clip {r['clip_id']}, which is not in the index")
        elif digests[at[i]].as_py() != r["digest"]:
            out.append(f"names clip {r['clip_id']} with digest {r['digest'][:12]}, not the index's")
        else:
            out.append(None)
    return out
