"""The catalog's integrity API: the commit records that make an index part trusted, and the
files mana made that nothing uses (what ``fsck`` checks and ``--repair`` may remove).

``CommitRecords`` answers for the index folder (catalog/README.md, "Commit record");
``cleanup_candidates`` and ``temp_files`` for the catalog's temporary and orphan files.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import TYPE_CHECKING

import h5py
import pyarrow as pa
import pyarrow.parquet as pq

from .atomic import ATOMIC_TMP, CACHE_TMP, REPORT_TMP, atomic_write, file_sha256, listdir
from .errors import SHARD_ERRORS, first_line
from .runfolders import RunFolders
from .schema import conform, schema_mismatch

if TYPE_CHECKING:
    from .store import Catalog

PART_DIGEST_ATTR = "index_part_sha256"  # on a shard's root: the SHA-256 of its batch's index part
# index/_records.sha256: parts committed before shards held their digest. The leading "_" keeps
# it out of a dataset read of the folder (pyarrow, pandas, Spark skip "_" and "." files:
# `pd.read_parquet("CAT/index")` reads the parts only); catalogs recorded by a mana from before
# have it as records.sha256, read as well.
RECORDS = "_records.sha256"
LEGACY_RECORDS = "records.sha256"


def _parse_records(text: str) -> dict[str, str]:
    """``sha256sum`` lines (``<hex>  <file name>``) as file name → digest."""
    out = {}
    for line in text.splitlines():
        fields = line.split()
        if len(fields) == 2 and len(fields[0]) == 64:
            out[fields[1]] = fields[0]
    return out



class CommitRecords:
    """The index parts of a catalog and their commit records (``index/``, ``shards/``)."""

    def __init__(self, root: Path):
        self.index_dir = root / "index"
        self.shards = root / "shards"
        self._records_seen = False

    def parts(self) -> list[Path]:
        return sorted(p for p in self.index_dir.glob("part-*.parquet"))

    def recording(self) -> bool:
        """Whether this catalog keeps commit records: ``index/_records.sha256`` exists once this
        mana has committed to it (a catalog from before has none until its next commit)."""
        if not self._records_seen:
            self._records_seen = self.records_file().is_file()
        return self._records_seen

    def records_file(self) -> Path:
        """``index/_records.sha256``, or ``index/records.sha256`` where a mana from before wrote it."""
        legacy = self.index_dir / LEGACY_RECORDS
        return legacy if legacy.is_file() and not (self.index_dir / RECORDS).exists() else self.index_dir / RECORDS

    def recorded_digest(self, part: Path) -> tuple[str | None, str | None]:
        """(the SHA-256 the commit recorded for an index part, None), or (None, why there is
        none to be found). The record is the ``index_part_sha256`` attribute of its batch's
        shard (written and made durable before the part's rename) or, for a part from before
        that, its line in ``index/_records.sha256``."""
        batch = part.name[len("part-") : -len(".parquet")]
        shard = self.shards / f"shard-{batch}.h5"
        unreadable = None
        try:
            with h5py.File(shard, "r") as f:
                digest = f.attrs.get(PART_DIGEST_ATTR)
            if digest is not None:
                return str(digest), None
        except FileNotFoundError:
            pass
        except SHARD_ERRORS as e:
            unreadable = f"its commit record is in shards/{shard.name}, which is unreadable ({first_line(e)})"
        try:
            digest = _parse_records(self.records_file().read_text(encoding="ascii")).get(part.name)
        except (OSError, UnicodeDecodeError):
            digest = None
        return digest, None if digest else unreadable

    def check(self, part: Path) -> tuple[pa.Table | None, str | None]:
        """(the part's rows, None), or (None, why it cannot be trusted): unreadable, not in the
        commit record, its bytes not the recorded ones, or a schema other than the index's.
        Reads the file once: its digest and its rows come from the same bytes."""
        try:
            data = part.read_bytes()
        except OSError as e:
            return None, f"unreadable ({e.strerror})"
        try:
            pf = pq.ParquetFile(pa.BufferReader(data))
            why = schema_mismatch(pf.schema_arrow)
            if why is not None:
                return None, f"its schema is not the index schema (catalog/schema.py): {why}"
            rows = conform(pf.read())
        except (pa.ArrowException, OSError, ValueError) as e:
            return None, f"unreadable Parquet ({first_line(e)})"
        recorded, unreadable = self.recorded_digest(part)
        if recorded is None and self.recording():
            return None, unreadable or "not in the commit record (the catalog did not write it)"
        if recorded is not None and hashlib.sha256(data).hexdigest() != recorded:
            return None, "does not match its commit record (changed since it was committed)"
        return rows, None

    def adopt_unrecorded(self) -> None:
        """Under the lock: the first commit by a mana that keeps commit records writes
        ``index/_records.sha256`` with the digest of every part already there (none in a new
        catalog), as they are (catalog/README.md, "Commit record"). A catalog that already
        records adopts nothing again: from then on a part without a record is foreign."""
        if self.recording():
            return
        lines = []
        for part in self.parts():
            try:
                if schema_mismatch(pq.read_schema(part)) is None:
                    lines.append(f"{file_sha256(part)}  {part.name}\n")
            except (OSError, pa.ArrowException):
                continue  # a damaged part stays unrecorded: fsck names it
        atomic_write(self.index_dir / RECORDS, lambda p: p.write_text("".join(lines), encoding="ascii"))
        self._records_seen = True


def cleanup_candidates(catalog: Catalog) -> tuple[list[Path], list[Path]]:
    """(files mana made that nothing uses, mana's leftover temporary files): what fsck may
    remove. Orphans: shards no index row uses (none is listed while a part is skipped: it
    may name them). Temporary files: only
    names mana's own writers make (see the patterns above), in the folders they write."""
    table = catalog.table()
    orphans: list[Path] = []
    if not catalog.skipped:
        parts = [p.name for p in catalog.records.parts()]
        # A commit of derivation records only has a shard of no clips: its part names it.
        used = set(table.column("shard").to_pylist())
        used |= {f"shard-{n[len('part-') : -len('.parquet')]}.h5" for n in parts}
        orphans += [p for p in catalog.shards.glob("shard-*.h5") if p.name not in used]
        orphans += catalog.derivation_files.orphans(parts)  # records whose commit never happened
        orphans += catalog.descriptor_files.orphans(parts)
        orphans += catalog.tag_edit_files.orphans(parts)
        orphans += catalog.suggestion_files.orphans(parts)
    return sorted(orphans), sorted(temp_files(catalog))


def temp_files(catalog: Catalog) -> list[Path]:
    """Every temporary file mana's writers can leave in this catalog, by their own names."""
    runs = RunFolders(catalog.root)
    atomic = (
        catalog.root,
        catalog.shards,
        catalog.index_dir,
        catalog.skeleton_dir,
        catalog.derivation_files.dir,
        catalog.descriptor_files.dir,
        catalog.tag_edit_files.dir,
        catalog.suggestion_files.dir,
        catalog.cache_dir,
        runs.runs_dir,
    )
    found = [p for d in atomic for p in listdir(d) if ATOMIC_TMP.fullmatch(p.name)]
    results = catalog.cache_dir / "results"
    found += [p for d in [results, *listdir(results)] for p in listdir(d) if CACHE_TMP.fullmatch(p.name)]
    found = [p for p in found if p.is_file() and not p.is_symlink()]
    # A report is a folder: the one a writer is filling (or a report it is replacing) is too.
    reports = [p for p in listdir(runs.reports_dir) if REPORT_TMP.fullmatch(p.name)]
    return found + [p for p in reports if (p.is_file() or p.is_dir()) and not p.is_symlink()]
