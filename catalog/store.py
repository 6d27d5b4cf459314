"""A catalog directory: HDF5 shards of clip arrays, an append-only Parquet index, skeletons.

Commit protocol (crash safety): a writer holds ``CAT/lock`` (an exclusive ``flock``), writes
the batch's shard under a temporary name, flushes it to disk and renames it into place, writes
new skeleton files the same way, and finally writes the batch's index part and renames it.
That last rename is the commit: readers list only ``index/part-*.parquet`` and every clip such
a part names is already on disk. A process killed anywhere leaves at most an orphan shard or
a temporary file, which ``fsck --repair`` removes; committed rows are never rewritten.
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
import os
import uuid
from collections.abc import Iterator, Sequence
from pathlib import Path

import h5py
import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from engine.motion import Motion, Skeleton

from . import derivations, descriptors, suggest, tagedits
from .atomic import atomic_write, open_nofollow
from .cache import ResultCache
from .creation import check_writable, make_catalog, utc_now
from .describe import write_clip
from .errors import SHARD_ERRORS, CatalogError, UnknownClip, first_line
from .identity import StagedClip, check_motion, skeleton_from_json, skeleton_json
from .integrity import PART_DIGEST_ATTR, CommitRecords
from .lock import write_lock
from .marker import FORMAT
from .records import RecordFiles, to_bytes
from .schema import COLUMNS, INDEX_SCHEMA, INDEX_VERSION
from .snapshot import IndexSnapshots, same_rows

SNAPSHOT_ROWS = 5000  # below this, reading the Parquet parts is already fast

log = logging.getLogger("mana.catalog")


class Catalog:
    """A motion catalog directory (see catalog/README.md for the layout).

    Reading needs no lock: the index is the union of committed parts. Writing goes through
    ``commit`` under the catalog's lock.
    """

    snapshot_rows = SNAPSHOT_ROWS  # indexes at least this big keep a merged Arrow copy in cache/

    def __init__(self, root: str | os.PathLike[str], *, without: tuple[str, ...] = ()):
        """``without``: index columns this Catalog leaves out of ``table()``, for a writer that
        never reads them (an enrich run's: ``catalog.enrich.RUN_WITHOUT``), whose memory would
        otherwise hold them for every clip; such a Catalog does not answer ``clips()``."""
        self.root = Path(root)
        self.without = tuple(without)
        meta = self.root / "catalog.json"
        if not meta.is_file():
            raise CatalogError(f"{self.root}: not a mana catalog (no catalog.json); create it with `mana init`")
        try:
            info = json.loads(meta.read_text())
        except (OSError, ValueError) as e:
            raise CatalogError(f"{meta}: unreadable ({first_line(e)})") from None
        if not isinstance(info, dict) or info.get("format") != FORMAT:
            raise CatalogError(f"{self.root}: catalog.json is not a {FORMAT} file")
        if str(info.get("index_version")) != INDEX_VERSION:
            raise CatalogError(
                f"{self.root}: index version {info.get('index_version')} is not supported "
                f"(this mana reads {INDEX_VERSION})"
            )
        self._index_cache: tuple[tuple[str, ...], pa.Table] | None = None
        self._part_tables: dict[str, pa.Table] = {}  # part file name → its rows (parts never change)
        self._skeletons: dict[str, str] = {}
        self.skipped: dict[str, str] = {}  # index part name → why table() left it out
        self.records = CommitRecords(self.root)
        self.derivation_files = derivations.DerivationFiles(self.root)
        self.descriptor_files = descriptors.DescriptorFiles(self.root)
        self.tag_edit_files = tagedits.TagEditFiles(self.root)
        self.suggestion_files = suggest.SuggestionFiles(self.root)
        self._clips_cache: tuple[tuple, pa.Table] | None = None
        self.snapshots = IndexSnapshots(self.cache_dir)

    # -- layout -------------------------------------------------------------------------------

    @property
    def shards(self) -> Path:
        return self.root / "shards"

    @property
    def index_dir(self) -> Path:
        return self.root / "index"

    @property
    def skeleton_dir(self) -> Path:
        return self.root / "skeletons"

    @property
    def cache_dir(self) -> Path:
        return self.root / "cache"

    def results(self) -> ResultCache:
        """The result cache (``CAT/cache/results/``): every computed B' and engine failure, by
        derivation key."""
        return ResultCache(self.cache_dir / "results")

    @classmethod
    def create(cls, root: str | os.PathLike[str]) -> Catalog:
        """Create an empty catalog (or open the one already there) for writing
        (``catalog.creation.make_catalog``)."""
        make_catalog(Path(root))
        cat = cls(root)
        cat.check_writable()
        return cat

    def check_writable(self) -> None:
        """Raise ``CatalogReadOnly`` at once if this catalog cannot be written
        (``catalog.creation.check_writable``)."""
        check_writable(self.root)

    # -- locking ------------------------------------------------------------------------------

    def writer(self, timeout: float | None = None):
        """Hold the catalog's exclusive write lock (``catalog.lock.write_lock``)."""
        return write_lock(self.root, timeout)

    # -- index --------------------------------------------------------------------------------

    def check_part(self, part: Path) -> tuple[pa.Table | None, str | None]:
        """(the part's rows, None), or (None, why it cannot be trusted): ``CommitRecords.check``."""
        return self.records.check(part)

    def accept_part(self, name: str, rows: pa.Table) -> None:
        """Keep an index part's rows that a check (``fsck``) has just passed, so ``table()``
        does not check the same bytes again."""
        self._part_tables[name] = self._kept(rows)

    def skip_part(self, name: str, why: str) -> None:
        """Leave an index part out of ``table()``: it failed a check (``skipped`` says why)."""
        self.skipped[name] = why

    def table(self) -> pa.Table:
        """All committed index rows as a pyarrow Table (first row wins for a repeated clip id).

        Parts are never rewritten, so a Catalog keeps the ones it has read and, when new parts
        appear (another process committed, or this one), reads only those: a writer that
        commits batch after batch does not decode the whole index again each time. A part is
        checked against its commit record when first read; one that fails is left out with a
        one-line warning naming it (``skipped`` says why; ``mana fsck`` reports it).
        """
        parts = self.records.parts()
        key = tuple(p.name for p in parts)
        if self._index_cache is not None and self._index_cache[0] == key:
            return self._index_cache[1]
        known = self._part_tables
        cold = not any(p.name in known or p.name in self.skipped for p in parts)
        # A cold read starts from the merged snapshot of a big index, if one matches these parts.
        table = self._from_snapshot(key, parts) if cold and parts else None
        if table is None and parts:
            for p in parts:
                if p.name not in known and p.name not in self.skipped:
                    rows, why = self.check_part(p)
                    if rows is None:
                        self.skipped[p.name] = why
                        log.warning("%s: skipped, %s; see `mana fsck`", p, why)
                    else:
                        known[p.name] = self._kept(rows)
            good = [known[p.name] for p in parts if p.name in known]
            table = pa.concat_tables(good) if good else self._kept(INDEX_SCHEMA.empty_table())
            # all ids distinct (the usual case): checked in C; np.unique sorts Python strings
            if pc.count_distinct(table.column("clip_id")).as_py() != table.num_rows:
                ids = table.column("clip_id").to_numpy(zero_copy_only=False)
                _, first = np.unique(ids, return_index=True)
                table = table.take(np.sort(first))
            if cold and not self.skipped and not self.without and table.num_rows >= self.snapshot_rows:
                self.snapshots.write(key, table, self._records_of(parts))
        elif table is None:
            table = self._kept(INDEX_SCHEMA.empty_table())
        self._index_cache = (key, table)
        return table

    def _records_of(self, parts: list[Path]) -> list[list[str | None]]:
        return [[p.name, self.records.recorded_digest(p)[0]] for p in parts]

    def _from_snapshot(self, key: tuple[str, ...], parts: list[Path]) -> pa.Table | None:
        """The index from its snapshot, if it is bound to today's commit records and holds the
        newest part's rows as that part does (catalog/snapshot.py); else None."""
        table = self.snapshots.read(key, self._records_of(parts))
        if table is None:
            return None
        rows, why = self.records.check(parts[-1])
        if rows is None or not same_rows(table, rows):
            log.warning("%s: index snapshot ignored (it does not hold %s as committed)", self.cache_dir, parts[-1].name)
            return None
        return self._kept(table)

    def _kept(self, table: pa.Table) -> pa.Table:
        """``table`` without the columns this Catalog leaves out."""
        gone = [c for c in self.without if c in table.column_names]
        return table.drop_columns(gone) if gone else table

    def derivations(self) -> pa.Table:
        """The derivation records of the committed index parts that belong to a clip of the
        index (``derivations.check_records``; fsck names the others): a clip's later
        derivations, by other recipes or runs (catalog/README.md, "Derivation records")."""
        table = self.table()
        accepted = [name for name in self._index_key() if name not in self.skipped]
        records = self.derivation_files.committed(accepted)
        ok, _ = derivations.check_records(table, records)
        return records if ok.all() else records.filter(pa.array(ok))

    def clips(self) -> pa.Table:
        """The index as analysts query it (``mana query``, ``sql``, recipes' selections): every
        row with the tags of all its derivations, then its tag edits applied
        (catalog/tagedits.py), ``recipes``, every recipe that made it, and ``suggested_tags``
        (catalog/suggest.py)."""
        records = self.derivations()
        described = self.descriptor_records()
        edits = self.tag_edits()
        suggested = self.suggestions()
        key = (self._index_key(), tuple(records.column("derivation_key").to_pylist()), described.num_rows,
               edits.num_rows, suggested.num_rows)  # fmt: skip
        if self._clips_cache is None or self._clips_cache[0] != key:
            merged = derivations.merged(self.table(), records)
            table = tagedits.applied(descriptors.joined(merged, described), edits)
            self._clips_cache = (key, suggest.joined(table, suggested))
        return self._clips_cache[1]

    def _belonging(self, files: RecordFiles) -> pa.Table:
        """The records of one kind (tag edits, suggestions) of the committed index parts that
        name a clip of the index with its digest and hold well-formed tags
        (``tagedits.check_records``; fsck names the others)."""
        table = self.table()
        accepted = [name for name in self._index_key() if name not in self.skipped]
        records = files.committed(accepted)
        ok, _ = tagedits.check_records(table, records, files.folder)
        return records if ok.all() else records.filter(pa.array(ok))

    def tag_edits(self) -> pa.Table:
        """The tag-edit records that belong (catalog/tagedits.py), in file order."""
        return self._belonging(self.tag_edit_files)

    def suggestions(self) -> pa.Table:
        """The suggestion records that belong (catalog/suggest.py), in file order."""
        return self._belonging(self.suggestion_files)

    def descriptor_records(self) -> pa.Table:
        """The descriptor records of the committed index parts that belong to a clip of the
        index with the same digest (catalog/descriptors.py)."""
        if "descriptor" in self.without:
            raise CatalogError(f"{self.root}: this reader of the catalog keeps no descriptors")
        table = self.table()
        accepted = [name for name in self._index_key() if name not in self.skipped]
        return descriptors.belonging(table, self.descriptor_files.committed(accepted))

    def clip_row(self, ref: str) -> dict:
        """The clip's row as ``clips()`` has it (an id or a unique prefix), with
        ``derivations``: its derivation records, oldest first, and ``tag_history``: its tag
        edits, oldest first (``mana show``)."""
        cid = self.resolve(ref)
        t = self.clips()
        row = t.slice(pc.index(t.column("clip_id"), cid).as_py(), 1).to_pylist()[0]
        records = self.derivations()
        row["derivations"] = records.filter(pc.equal(records.column("clip_id"), cid)).to_pylist()
        row["tag_history"] = tagedits.history(self.tag_edits(), cid)
        return row

    def _index_key(self) -> tuple[str, ...]:
        """The part names of the index ``table()`` last read."""
        return self._index_cache[0] if self._index_cache is not None else ()

    def frame(self):
        """The index as a pandas DataFrame (tags and parents as Python lists)."""
        return self.table().to_pandas()

    def ids(self) -> set[str]:
        return set(self.table().column("clip_id").to_pylist())

    def resolve(self, ref: str) -> str:
        """The full clip id for an id or a unique prefix of one."""
        ids = self.table().column("clip_id")
        if pc.index(ids, ref).as_py() >= 0:
            return ref
        hits = ids.filter(pc.starts_with(ids, pattern=ref)).to_pylist()
        if len(hits) == 1:
            return hits[0]
        if not hits:
            raise UnknownClip(f"{ref}: no such clip in {self.root}")
        raise UnknownClip(f"{ref}: ambiguous, matches {len(hits)} clips in {self.root}")

    def row(self, clip_id: str) -> dict:
        clip_id = self.resolve(clip_id)
        t = self.table()
        return t.slice(pc.index(t.column("clip_id"), clip_id).as_py(), 1).to_pylist()[0]

    # -- clips --------------------------------------------------------------------------------

    def skeleton_text(self, sid: str) -> str:
        if sid not in self._skeletons:
            path = self.skeleton_dir / f"{sid}.json"
            try:
                fd = open_nofollow(path)
                with os.fdopen(fd, "rb") as f:
                    self._skeletons[sid] = f.read().decode("utf-8")
            except OSError as e:
                raise CatalogError(f"{path}: cannot read skeleton ({e.strerror or e})") from None
            except UnicodeDecodeError as e:
                raise CatalogError(f"{path}: damaged skeleton file (not UTF-8 text at byte {e.start})") from None
        return self._skeletons[sid]

    def skeleton(self, sid: str, offsets: np.ndarray | None = None, end_offsets: np.ndarray | None = None) -> Skeleton:
        """The stored topology with the given (per-clip) OFFSETs, zeros if none."""
        text = self.skeleton_text(sid)
        try:
            return skeleton_from_json(text, offsets, end_offsets)
        except (ValueError, KeyError, TypeError, AttributeError) as e:
            what = "not a skeleton" if not isinstance(e, ValueError) else str(e).splitlines()[0]
            raise CatalogError(f"{self.skeleton_dir / (sid + '.json')}: damaged skeleton file ({what})") from None

    @staticmethod
    def _motion_from_group(skeleton: Skeleton, g: h5py.Group, channels: bool = True) -> Motion:
        name = str(g.attrs.get("name", ""))
        if not channels:  # the skeleton and name only: no frames read
            return Motion(skeleton, np.zeros((0, skeleton.n_channels)), float(g.attrs["frame_time"]), name)
        return Motion(skeleton, g["channels"][()], float(g.attrs["frame_time"]), name)

    def clip_skeleton(self, sid: str, g: h5py.Group) -> Skeleton:
        return self.skeleton(sid, g["offsets"][()], g["end_offsets"][()])

    def read_motion(self, clip_id: str) -> Motion:
        """The clip's Motion, read from its shard (each call opens the file: safe across processes)."""
        row = self.row(clip_id)
        return self.read_at(row["clip_id"], row["shard"], row["skeleton_id"])

    def read_at(self, clip_id: str, shard: str, skeleton_id: str, channels: bool = True) -> Motion:
        """A clip read straight from the shard its index row names (rows and shards are never
        rewritten, so a row read once stays true). With ``channels=False`` only its skeleton
        (with its OFFSETs), frame time and name: the Motion has no frames."""
        try:
            with h5py.File(self.shards / shard, "r") as f:
                g = f["clips"][clip_id]
                return self._motion_from_group(self.clip_skeleton(skeleton_id, g), g, channels)
        except CatalogError:
            raise
        except SHARD_ERRORS as e:
            raise CatalogError(f"{clip_id}: cannot read from shard {shard} ({first_line(e)})") from None

    def read_motions(self, clip_ids: Sequence[str]) -> Iterator[Motion | CatalogError]:
        """The clips in the given order after one index lookup for all of them: each a Motion,
        or the CatalogError that reading it gave (an unknown id, a damaged shard). A generator,
        so that memory holds one clip at a time."""
        t = self.table()
        wanted = pa.array(list(dict.fromkeys(clip_ids)), type=pa.string())
        rows = t.filter(pc.is_in(t.column("clip_id"), value_set=wanted)).select(["clip_id", "shard", "skeleton_id"])
        where = {r["clip_id"]: r for r in rows.to_pylist()}
        for cid in clip_ids:
            r = where.get(cid)
            if r is None:
                yield UnknownClip(f"{cid}: no such clip in {self.root}")
                continue
            try:
                yield self.read_at(cid, r["shard"], r["skeleton_id"])
            except CatalogError as e:
                yield e

    def provenance(self, clip_id: str) -> dict | None:
        """The JSON provenance stored on the HDF5 clip (derived clips), or None."""
        row = self.row(clip_id)
        try:
            with h5py.File(self.shards / row["shard"], "r") as f:
                text = f["clips"][row["clip_id"]].attrs.get("provenance")
            return None if text is None else json.loads(text)
        except SHARD_ERRORS as e:
            raise CatalogError(
                f"{row['clip_id']}: cannot read provenance from shard {row['shard']} ({first_line(e)})"
            ) from None

    # -- writing ------------------------------------------------------------------------------

    def commit(
        self,
        staged: list[StagedClip],
        lock_timeout: float | None = None,
        extra: Sequence[tuple[RecordFiles, list[dict]]] = (),
    ) -> list[dict]:
        """Add clips in one batch (one shard, one index part). A clip already present is not
        added again; a derived one whose derivation key is new gets a derivation record on the
        clip instead (catalog/derivations.py), committed with the batch.

        Every clip is checked first (``check_motion``): one with non-finite or insane values
        refuses the whole batch with a CatalogError naming it, and nothing is written (callers
        that want the rest committed check their clips first, as the enrich pipeline does).
        ``extra``: record files to commit with the batch (catalog/records.py), each kind with
        its records (their ``batch`` is filled in here).

        Returns the rows actually added.
        """
        for s in staged:
            check_motion(s.motion, s.row["clip_id"])
        with self.writer(lock_timeout):
            self.records.adopt_unrecorded()
            table = self.table()
            ids = table.column("clip_id")
            candidates = pa.array([s.row["clip_id"] for s in staged], type=pa.string())
            present = set(ids.filter(pc.is_in(ids, value_set=candidates)).to_pylist())
            seen: set[str] = set()
            fresh = []
            for s in staged:
                cid = s.row["clip_id"]
                if cid not in present and cid not in seen:
                    seen.add(cid)
                    fresh.append(s)
            batch = f"{utc_now().strftime('%Y%m%dT%H%M%S')}-{uuid.uuid4().hex[:8]}"
            # The batch's keys that a row or a record already holds, found in C: a set of every
            # key in the index, made at each commit, grew with the catalog.
            keys = pa.array([s.derivation["derivation_key"] for s in staged if s.derivation], type=pa.string())
            held = pc.or_(pc.is_in(keys, value_set=table.column("derivation_key")),
                          pc.is_in(keys, value_set=self.derivations().column("derivation_key")))  # fmt: skip
            known = set(keys.filter(held).to_pylist())
            records = derivations.new_records(staged, fresh, known, batch)
            extra_bytes = [
                (files, to_bytes([{**r, "batch": batch} for r in rows], files.schema)) for files, rows in extra if rows
            ]
            if not fresh and not records and not extra_bytes:
                return []
            shard = f"shard-{batch}.h5"

            rows = [{**{c: None for c in COLUMNS}, **s.row, "shard": shard, "batch": batch} for s in fresh]
            sink = pa.BufferOutputStream()
            pq.write_table(pa.Table.from_pylist(rows, schema=INDEX_SCHEMA), sink)
            part_bytes = sink.getvalue().to_pybytes()
            record_bytes = derivations.to_bytes(records) if records else None

            # The shard is made in memory and written as bytes: a disk that fills is then an
            # OSError naming the temporary file, never HDF5 failing halfway through its own
            # writes (whose cleanup crashed the process). The 1.8 file format (2008) stores
            # attributes beyond 64 KiB (the channel names of a 1000-joint skeleton); the
            # earliest one refuses them.
            image = io.BytesIO()
            with h5py.File(image, "w", libver=("v108", "latest")) as f:
                # The commit record: the shard is durable before its part is renamed in.
                f.attrs[PART_DIGEST_ATTR] = hashlib.sha256(part_bytes).hexdigest()
                if record_bytes is not None:
                    f.attrs[derivations.DIGEST_ATTR] = hashlib.sha256(record_bytes).hexdigest()
                for files, data in extra_bytes:
                    f.attrs[files.digest_attr] = hashlib.sha256(data).hexdigest()
                clips = f.create_group("clips")
                for s in fresh:
                    write_clip(clips, s)
            shard_bytes = image.getvalue()
            atomic_write(self.shards / shard, lambda p: p.write_bytes(shard_bytes))
            for s in fresh:
                sid = s.row["skeleton_id"]
                path = self.skeleton_dir / f"{sid}.json"
                if not path.exists():
                    text = skeleton_json(s.motion.skeleton)
                    atomic_write(path, lambda p, text=text: p.write_text(text))
            if record_bytes is not None:
                # Before the part: the part's rename commits the records too (a kill before it
                # leaves them an orphan, as it leaves the shard).
                self.derivation_files.dir.mkdir(exist_ok=True)  # a catalog made before records
                path = self.derivation_files.dir / derivations.file_name(batch)
                atomic_write(path, lambda p: p.write_bytes(record_bytes))
            for files, data in extra_bytes:
                files.dir.mkdir(exist_ok=True)
                atomic_write(files.dir / files.file_name(batch), lambda p, data=data: p.write_bytes(data))
            atomic_write(self.index_dir / f"part-{batch}.parquet", lambda p: p.write_bytes(part_bytes))
            return rows
