"""A catalog directory: HDF5 shards of clip arrays, an append-only Parquet index, skeletons.

Commit protocol (crash safety): a writer holds ``CAT/lock`` (an exclusive ``flock``), writes
the batch's shard under a temporary name, flushes it to disk and renames it into place, writes
new skeleton files the same way, and finally writes the batch's index part and renames it.
That last rename is the commit: readers list only ``index/part-*.parquet`` and every clip such
a part names is already on disk. A process killed anywhere leaves at most an orphan shard or
a temporary file, which ``fsck --repair`` removes; committed rows are never rewritten.
"""

from __future__ import annotations

import errno
import fcntl
import hashlib
import json
import logging
import os
import re
import tempfile
import time
import uuid
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import h5py
import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from engine.bvh import FRAME_TIME_RANGE, MAX_VALUE
from engine.motion import Motion, Skeleton

from .cache import ResultCache
from .describe import channel_attrs, end_offset_attrs, offset_attrs
from .schema import COLUMNS, INDEX_SCHEMA, INDEX_VERSION, conform, schema_mismatch

FORMAT = "mana-catalog"
LOCK_TIMEOUT_S = 60.0  # default wait for the write lock; MANA_LOCK_TIMEOUT_S overrides it
LAYOUT = ("shards", "index", "skeletons", "cache")  # what ``create`` makes before the marker
SNAPSHOT_ROWS = 5000  # below this, reading the Parquet parts is already fast
PART_DIGEST_ATTR = "index_part_sha256"  # on a shard's root: the SHA-256 of its batch's index part
# index/_records.sha256: parts committed before shards held their digest. The leading "_" keeps
# it out of a dataset read of the folder (pyarrow, pandas, Spark skip "_" and "." files:
# `pd.read_parquet("CAT/index")` reads the parts only); catalogs recorded by a mana from before
# have it as records.sha256, read as well.
RECORDS = "_records.sha256"
LEGACY_RECORDS = "records.sha256"
# What a committed clip may hold (catalog/README.md, "What a commit accepts") is what a BVH file
# may hold (engine/bvh.py's FRAME_TIME_RANGE and MAX_VALUE): every committed clip can be
# exported and read back.
MAX_ABS_VALUE = MAX_VALUE

log = logging.getLogger("mana.catalog")

# The names of every temporary file mana writes (catalog/README.md, "Temporary files"): what
# fsck lists and ``--repair`` may remove. Anything else in the catalog is never touched. Every
# one ends in ".tmp", so no glob an analyst points at the catalog (DuckDB's 'index/*.parquet'
# matches hidden files too, 'shards/*.h5', 'runs/*.json') can pick up a half-written file; the
# names without the suffix are what a mana from before wrote, still listed so repair removes them.
TMP_SUFFIX = ".tmp"
_ATOMIC_TMP = re.compile(r"\.tmp-[0-9a-f]+-.+")  # _atomic_write: shards, parts, records, skeletons, runs, snapshots
_CACHE_TMP = re.compile(r"\.tmp-[0-9a-f]+\.(npz|failed)(\.tmp)?")  # ResultCache entries
_REPORT_TMP = re.compile(r"\..+\.html(\.blocks)?\.tmp")  # ReportWriter's page and its streamed blocks


def temp_name(final: str) -> str:
    """The temporary name a file is written under before its rename to ``final``: hidden,
    unique, and ending in ``.tmp`` (no ``*.parquet``, ``*.h5`` or ``*.json`` glob matches it)."""
    return f".tmp-{uuid.uuid4().hex}-{final}{TMP_SUFFIX}"


class CatalogError(ValueError):
    """A user-facing catalog problem, one line naming the catalog or clip."""


class CatalogLocked(CatalogError):
    """Another writer holds the catalog's lock."""


class CatalogReadOnly(CatalogError):
    """The catalog cannot be written (a read-only mount, or no write permission)."""


def lock_timeout() -> float:
    """Seconds a writer waits for the lock: ``MANA_LOCK_TIMEOUT_S`` if set, else 60."""
    text = os.environ.get("MANA_LOCK_TIMEOUT_S", "").strip()
    if not text:
        return LOCK_TIMEOUT_S
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not (0 <= value < 1e9):  # also rejects nan and inf
        raise CatalogError(f"MANA_LOCK_TIMEOUT_S={text!r} is not a number of seconds (0 or more)")
    return value


class UnknownClip(CatalogError):
    """No clip (or more than one) matches the given id."""


# What h5py raises on a damaged shard (a truncated file, an overwritten object header or
# attribute): any of these is a CatalogError naming the shard and the clip, never a traceback.
SHARD_ERRORS = (OSError, KeyError, ValueError, RuntimeError, TypeError)


def _first_line(e: BaseException) -> str:
    return str(e).splitlines()[0] if str(e) else type(e).__name__


def skeleton_json(sk: Skeleton, offsets: bool = False) -> str:
    """Canonical JSON of a skeleton: the same hierarchy always gives the same text.

    Without ``offsets`` it is the topology and channel layout only — what the catalog stores
    once per skeleton id. OFFSETs (bone lengths, start positions) vary between actors and
    takes of one skeleton, so they are stored with each clip.
    """
    d = {
        "names": list(sk.names),
        "parents": sk.parents.tolist(),
        "channels": [list(c) for c in sk.channels],
        "end_parents": sk.end_parents.tolist(),
    }
    if offsets:
        d["offsets"] = sk.offsets.tolist()
        d["end_offsets"] = sk.end_offsets.tolist()
    return json.dumps(d, separators=(",", ":"))


def skeleton_from_json(text: str, offsets: np.ndarray | None = None, end_offsets: np.ndarray | None = None) -> Skeleton:
    d = json.loads(text)
    n, e = len(d["names"]), len(d["end_parents"])
    return Skeleton(
        names=tuple(d["names"]),
        parents=np.array(d["parents"], dtype=np.int64),
        offsets=np.zeros((n, 3)) if offsets is None else np.asarray(offsets, dtype=np.float64).reshape(n, 3),
        channels=tuple(tuple(c) for c in d["channels"]),
        end_parents=np.array(d["end_parents"], dtype=np.int64),
        end_offsets=np.zeros((e, 3))
        if end_offsets is None
        else np.asarray(end_offsets, dtype=np.float64).reshape(e, 3),
    )


def skeleton_id(sk: Skeleton) -> str:
    """Id of the skeleton's topology and channel layout (clips that can share an analogy)."""
    return "s" + hashlib.sha256(skeleton_json(sk).encode()).hexdigest()[:15]


def motion_digest(m: Motion) -> str:
    """SHA-256 of skeleton (with offsets) + channel data (float64, little-endian) + frame time."""
    h = hashlib.sha256()
    h.update(skeleton_json(m.skeleton, offsets=True).encode())
    h.update(np.ascontiguousarray(m.channels, dtype="<f8").tobytes())
    h.update(repr(float(m.frame_time)).encode())
    return h.hexdigest()


def clip_id_of(digest: str) -> str:
    """Clip ids are content: the first 16 hex digits of the digest, prefixed."""
    return "c" + digest[:16]


@dataclass(frozen=True)
class StagedClip:
    """A clip ready to commit: its index row (all columns but ``shard`` and ``batch``), its
    channel data, and the JSON provenance stored as an attribute on the HDF5 group."""

    row: dict
    motion: Motion
    provenance: str | None = None


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _atomic_write(path: Path, write) -> None:
    """``write(tmp_path)``, flush to disk, rename over ``path``; no partial file ever visible."""
    tmp = path.with_name(temp_name(path.name))
    try:
        write(tmp)
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
        _fsync_dir(path.parent)
    finally:
        if tmp.exists():
            tmp.unlink()


def file_sha256(path: Path) -> str:
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def _parse_records(text: str) -> dict[str, str]:
    """``sha256sum`` lines (``<hex>  <file name>``) as file name → digest."""
    out = {}
    for line in text.splitlines():
        fields = line.split()
        if len(fields) == 2 and len(fields[0]) == 64:
            out[fields[1]] = fields[0]
    return out


def check_motion(m: Motion, clip_id: str) -> None:
    """Refuse a clip no catalog should hold: a CatalogError naming it if its channels do not
    match its skeleton or its channels, OFFSETs or frame time are not finite and sane."""
    ch = np.asarray(m.channels)
    width = sum(len(c) for c in m.skeleton.channels)
    if ch.ndim != 2 or ch.shape[0] < 1 or ch.shape[1] != width:
        raise CatalogError(f"{clip_id}: channels of shape {ch.shape}, expected (frames >= 1, {width})")
    for what, a in (("channels", ch), ("offsets", m.skeleton.offsets), ("end_offsets", m.skeleton.end_offsets)):
        a = np.asarray(a, dtype=np.float64)
        if not np.isfinite(a).all():
            raise CatalogError(f"{clip_id}: {what} hold non-finite values (NaN or infinity)")
        if a.size and np.abs(a).max() > MAX_ABS_VALUE:
            raise CatalogError(f"{clip_id}: {what} hold values beyond ±{MAX_ABS_VALUE:g}")
    ft = float(m.frame_time)
    lo, hi = FRAME_TIME_RANGE
    if not (lo <= ft <= hi):  # also false for NaN
        raise CatalogError(f"{clip_id}: frame time {ft!r} s is outside [{lo:g}, {hi:g}] s")


class Catalog:
    """A motion catalog directory (see catalog/README.md for the layout).

    Reading needs no lock: the index is the union of committed parts. Writing goes through
    ``commit`` under the catalog's lock.
    """

    snapshot_rows = SNAPSHOT_ROWS  # indexes at least this big keep a merged Arrow copy in cache/

    def __init__(self, root: str | os.PathLike[str]):
        self.root = Path(root)
        meta = self.root / "catalog.json"
        if not meta.is_file():
            raise CatalogError(f"{self.root}: not a mana catalog (no catalog.json); create it with `mana init`")
        try:
            info = json.loads(meta.read_text())
        except (OSError, ValueError) as e:
            raise CatalogError(f"{meta}: unreadable ({_first_line(e)})") from None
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
        self._records_seen = False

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

    @property
    def runs_dir(self) -> Path:
        """``CAT/runs/``: one JSON record per enrich run (``catalog/runs.py``)."""
        return self.root / "runs"

    @property
    def reports_dir(self) -> Path:
        """``CAT/reports/``: the runs' HTML reports."""
        return self.root / "reports"

    @property
    def prefect_home(self) -> Path:
        """``CAT/.prefect/``: the state of Prefect's temporary local API, when no server is
        configured (README.md, "The pipeline")."""
        return self.root.resolve() / ".prefect"

    @property
    def prefect_server_home(self) -> Path:
        """``CAT/.prefect-server/``: the state of the server ``mana serve`` starts itself."""
        return self.root.resolve() / ".prefect-server"

    def results(self) -> ResultCache:
        """The result cache (``CAT/cache/results/``): every computed B' and engine failure, by
        derivation key."""
        return ResultCache(self.cache_dir / "results")

    def run_record_paths(self) -> list[Path]:
        """The committed run records (never a writer's temporary file), by file name."""
        return sorted(p for p in self.runs_dir.glob("*.json") if not p.name.startswith("."))

    def write_run_record(self, run_id: str, text: str) -> Path:
        """Write (or replace) ``CAT/runs/<run_id>.json`` atomically; ``run_id`` is checked to be
        a file name of letters, digits and ``-`` (a record is named by it)."""
        if not (run_id and run_id.isascii() and run_id.replace("-", "").isalnum()):
            raise CatalogError(f"run id {run_id!r}: a run id is ASCII letters, digits and '-'")
        self.runs_dir.mkdir(exist_ok=True)
        path = self.runs_dir / f"{run_id}.json"
        _atomic_write(path, lambda p: p.write_text(text, encoding="utf-8"))
        return path

    @classmethod
    def create(cls, root: str | os.PathLike[str]) -> Catalog:
        """Create an empty catalog (or open the one already there) for writing.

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
                info = {"format": FORMAT, "index_version": INDEX_VERSION, "created_at": _now().isoformat()}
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
                    _fsync_dir(root)
                finally:
                    tmp.unlink(missing_ok=True)
            except OSError as e:
                if e.errno in (errno.EROFS, errno.EACCES, errno.EPERM):
                    raise CatalogReadOnly(f"{root}: catalog is read-only ({e.strerror})") from None
                raise
        cat = cls(root)
        cat.check_writable()
        return cat

    def check_writable(self) -> None:
        """Raise ``CatalogReadOnly`` at once if this catalog cannot be written.

        A read-only mount (which stops root too) shows only when a file is created, so one is
        in the catalog's folder: an unnamed temporary file where the platform has them, which
        nothing can leave behind. ``os.access`` then answers for the permissions of the
        folders inside.
        """
        try:
            with tempfile.TemporaryFile(dir=self.root, prefix=".tmp-", suffix=TMP_SUFFIX):
                pass
        except OSError as e:
            raise CatalogReadOnly(f"{self.root}: catalog is read-only ({e.strerror or e})") from None
        for sub in LAYOUT:
            d = self.root / sub
            if d.is_dir() and not os.access(d, os.W_OK | os.X_OK):
                raise CatalogReadOnly(f"{self.root}: catalog is read-only (cannot write in {d})")

    # -- locking ------------------------------------------------------------------------------

    @contextmanager
    def writer(self, timeout: float | None = None) -> Iterator[None]:
        """Hold the catalog's exclusive write lock; wait up to ``timeout`` seconds for it
        (default ``lock_timeout()``), then raise ``CatalogLocked`` naming the current holder.

        The lock is an ``flock`` on ``CAT/lock``: the kernel releases it when the holder dies,
        so a killed writer never leaves the catalog locked. The holder writes its pid into the
        file once it has the lock, in one write of a fixed width (so a reader never sees a
        mix of two pids), and a waiter that gives up reads the file then: it names whoever
        holds the lock at that moment.
        """
        timeout = lock_timeout() if timeout is None else timeout
        lock_path = self.root / "lock"
        try:
            fd = os.open(lock_path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as e:
            if e.errno in (errno.EROFS, errno.EACCES, errno.EPERM):
                raise CatalogReadOnly(f"{self.root}: catalog is read-only ({e.strerror})") from None
            raise
        deadline = time.monotonic() + timeout
        try:
            while True:
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    break
                except OSError as e:
                    if e.errno not in (errno.EAGAIN, errno.EACCES):
                        raise
                    if time.monotonic() >= deadline:
                        raise CatalogLocked(
                            f"{self.root}: another writer ({_holder(fd)}) holds the catalog lock; "
                            f"gave up after {timeout:g} s"
                        ) from None
                    time.sleep(0.05)
            record = f"{os.getpid():<20}\n".encode()
            os.pwrite(fd, record, 0)
            os.ftruncate(fd, len(record))  # a longer record from an older mana
            yield
        finally:
            os.close(fd)  # closing releases the flock

    # -- index --------------------------------------------------------------------------------

    def _parts(self) -> list[Path]:
        return sorted(p for p in self.index_dir.glob("part-*.parquet"))

    def _recording(self) -> bool:
        """Whether this catalog keeps commit records: ``index/_records.sha256`` exists once this
        mana has committed to it (a catalog from before has none until its next commit)."""
        if not self._records_seen:
            self._records_seen = self._records_file().is_file()
        return self._records_seen

    def _records_file(self) -> Path:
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
            unreadable = f"its commit record is in shards/{shard.name}, which is unreadable ({_first_line(e)})"
        try:
            digest = _parse_records(self._records_file().read_text(encoding="ascii")).get(part.name)
        except (OSError, UnicodeDecodeError):
            digest = None
        return digest, None if digest else unreadable

    def check_part(self, part: Path) -> tuple[pa.Table | None, str | None]:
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
            return None, f"unreadable Parquet ({_first_line(e)})"
        recorded, unreadable = self.recorded_digest(part)
        if recorded is None and self._recording():
            return None, unreadable or "not in the commit record (the catalog did not write it)"
        if recorded is not None and hashlib.sha256(data).hexdigest() != recorded:
            return None, "does not match its commit record (changed since it was committed)"
        return rows, None

    def table(self) -> pa.Table:
        """All committed index rows as a pyarrow Table (first row wins for a repeated clip id).

        Parts are never rewritten, so a Catalog keeps the ones it has read and, when new parts
        appear (another process committed, or this one), reads only those: a writer that
        commits batch after batch does not decode the whole index again each time. A part is
        checked against its commit record when first read; one that fails is left out with a
        one-line warning naming it (``skipped`` says why; ``mana fsck`` reports it).
        """
        parts = self._parts()
        key = tuple(p.name for p in parts)
        if self._index_cache is not None and self._index_cache[0] == key:
            return self._index_cache[1]
        known = self._part_tables
        cold = not any(p.name in known or p.name in self.skipped for p in parts)
        # A cold read starts from the merged snapshot of a big index, if one matches these parts.
        table = self._read_snapshot(key) if cold and parts else None
        if table is None and parts:
            for p in parts:
                if p.name not in known and p.name not in self.skipped:
                    rows, why = self.check_part(p)
                    if rows is None:
                        self.skipped[p.name] = why
                        log.warning("%s: skipped, %s; see `mana fsck`", p, why)
                    else:
                        known[p.name] = rows
            good = [known[p.name] for p in parts if p.name in known]
            table = pa.concat_tables(good) if good else INDEX_SCHEMA.empty_table()
            # all ids distinct (the usual case): checked in C; np.unique sorts Python strings
            if pc.count_distinct(table.column("clip_id")).as_py() != table.num_rows:
                ids = table.column("clip_id").to_numpy(zero_copy_only=False)
                _, first = np.unique(ids, return_index=True)
                table = table.take(np.sort(first))
            if cold and not self.skipped and table.num_rows >= self.snapshot_rows:
                self._write_snapshot(key, table)
        elif table is None:
            table = INDEX_SCHEMA.empty_table()
        self._index_cache = (key, table)
        return table

    # Decoding every Parquet part costs ~100 ms per 100,000 rows; an uncompressed Arrow copy of
    # the merged index, memory-mapped, loads in a few ms, plus the time to hash its bytes (about
    # half the parts' decoding, bench/RESULTS.md "Index checks"). It is a cache: named by a hash of the
    # committed part names (so it can never describe another index) and by the SHA-256 of its
    # own bytes (checked on every load: a damaged copy is a miss, and the parts are read),
    # written atomically by the first reader that misses it, never by a commit, and older
    # copies are removed. Only an index whose every part passed its check is snapshotted.
    def _snapshot_prefix(self, key: tuple[str, ...]) -> str:
        return "index-" + hashlib.sha256("\n".join(key).encode()).hexdigest()[:20] + "-"

    def _read_snapshot(self, key: tuple[str, ...]) -> pa.Table | None:
        prefix = self._snapshot_prefix(key)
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

    def _write_snapshot(self, key: tuple[str, ...], table: pa.Table) -> None:
        def write(tmp: Path) -> None:
            with pa.OSFile(str(tmp), "wb") as sink, pa.ipc.new_file(sink, table.schema) as writer:
                writer.write_table(table)

        prefix = self._snapshot_prefix(key)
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
                self._skeletons[sid] = path.read_text()
            except OSError as e:
                raise CatalogError(f"{path}: cannot read skeleton ({e.strerror})") from None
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
            raise CatalogError(f"{clip_id}: cannot read from shard {shard} ({_first_line(e)})") from None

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
                f"{row['clip_id']}: cannot read provenance from shard {row['shard']} ({_first_line(e)})"
            ) from None

    # -- writing ------------------------------------------------------------------------------

    def commit(self, staged: list[StagedClip], lock_timeout: float | None = None) -> list[dict]:
        """Add clips in one batch (one shard, one index part). Clips already present are skipped.

        Every clip is checked first (``check_motion``): one with non-finite or insane values
        refuses the whole batch with a CatalogError naming it, and nothing is written (callers
        that want the rest committed check their clips first, as the enrich pipeline does).
        Returns the rows actually added.
        """
        for s in staged:
            check_motion(s.motion, s.row["clip_id"])
        with self.writer(lock_timeout):
            self._adopt_unrecorded_parts()
            ids = self.table().column("clip_id")
            candidates = pa.array([s.row["clip_id"] for s in staged], type=pa.string())
            present = set(ids.filter(pc.is_in(ids, value_set=candidates)).to_pylist())
            seen: set[str] = set()
            fresh = []
            for s in staged:
                cid = s.row["clip_id"]
                if cid not in present and cid not in seen:
                    seen.add(cid)
                    fresh.append(s)
            if not fresh:
                return []
            batch = f"{_now().strftime('%Y%m%dT%H%M%S')}-{uuid.uuid4().hex[:8]}"
            shard = f"shard-{batch}.h5"

            rows = [{**{c: None for c in COLUMNS}, **s.row, "shard": shard, "batch": batch} for s in fresh]
            sink = pa.BufferOutputStream()
            pq.write_table(pa.Table.from_pylist(rows, schema=INDEX_SCHEMA), sink)
            part_bytes = sink.getvalue().to_pybytes()

            def write_shard(tmp: Path) -> None:
                # The 1.8 file format (2008) stores attributes beyond 64 KiB (the channel names
                # of a 1000-joint skeleton); the earliest one refuses them.
                with h5py.File(tmp, "w", libver=("v108", "latest")) as f:
                    # The commit record: the shard is durable before its part is renamed in.
                    f.attrs[PART_DIGEST_ATTR] = hashlib.sha256(part_bytes).hexdigest()
                    clips = f.create_group("clips")
                    for s in fresh:
                        g = clips.create_group(s.row["clip_id"])
                        sk = s.motion.skeleton
                        # Each dataset says what it holds (catalog/README.md, "Shards"), so
                        # h5py alone can interpret a clip.
                        d = g.create_dataset("channels", data=np.asarray(s.motion.channels, dtype="<f8"))
                        _set_attrs(d, channel_attrs(sk, s.motion.frame_time))
                        _set_attrs(g.create_dataset("offsets", data=sk.offsets), offset_attrs(sk))
                        _set_attrs(g.create_dataset("end_offsets", data=sk.end_offsets), end_offset_attrs(sk))
                        g.attrs["frame_time"] = float(s.motion.frame_time)
                        g.attrs["skeleton_id"] = s.row["skeleton_id"]
                        g.attrs["digest"] = s.row["digest"]
                        g.attrs["name"] = s.row.get("name") or s.motion.name
                        if s.provenance is not None:
                            g.attrs["provenance"] = s.provenance

            _atomic_write(self.shards / shard, write_shard)
            for s in fresh:
                sid = s.row["skeleton_id"]
                path = self.skeleton_dir / f"{sid}.json"
                if not path.exists():
                    text = skeleton_json(s.motion.skeleton)
                    _atomic_write(path, lambda p, text=text: p.write_text(text))
            _atomic_write(self.index_dir / f"part-{batch}.parquet", lambda p: p.write_bytes(part_bytes))
            return rows

    def _adopt_unrecorded_parts(self) -> None:
        """Under the lock: the first commit by a mana that keeps commit records writes
        ``index/_records.sha256`` with the digest of every part already there (none in a new
        catalog), as they are (catalog/README.md, "Commit record"). A catalog that already
        records adopts nothing again: from then on a part without a record is foreign."""
        if self._recording():
            return
        lines = []
        for part in self._parts():
            try:
                if schema_mismatch(pq.read_schema(part)) is None:
                    lines.append(f"{file_sha256(part)}  {part.name}\n")
            except (OSError, pa.ArrowException):
                continue  # a damaged part stays unrecorded: fsck names it
        _atomic_write(self.index_dir / RECORDS, lambda p: p.write_text("".join(lines), encoding="ascii"))
        self._records_seen = True

    def cleanup_candidates(self) -> tuple[list[Path], list[Path]]:
        """(files mana made that nothing uses, mana's leftover temporary files): what fsck may
        remove. Orphans: shards no index row uses (none is listed while a part is skipped: it
        may name them). Temporary files: only
        names mana's own writers make (see the patterns above), in the folders they write."""
        table = self.table()
        orphans: list[Path] = []
        if not self.skipped:
            used = set(table.column("shard").to_pylist())
            orphans += [p for p in self.shards.glob("shard-*.h5") if p.name not in used]
        return sorted(orphans), sorted(self.temp_files())

    def temp_files(self) -> list[Path]:
        """Every temporary file mana's writers can leave in this catalog, by their own names."""
        atomic = (self.root, self.shards, self.index_dir, self.skeleton_dir, self.cache_dir, self.runs_dir)
        found = [p for d in atomic for p in _listdir(d) if _ATOMIC_TMP.fullmatch(p.name)]
        results = self.cache_dir / "results"
        found += [p for d in [results, *_listdir(results)] for p in _listdir(d) if _CACHE_TMP.fullmatch(p.name)]
        found += [p for p in _listdir(self.reports_dir) if _REPORT_TMP.fullmatch(p.name)]
        return [p for p in found if p.is_file() and not p.is_symlink()]


def _set_attrs(obj: h5py.HLObject, attrs: dict) -> None:
    """HDF5 attributes; lists of text as arrays of variable-length UTF-8 strings (what h5py
    reads back as ``str``)."""
    for k, v in attrs.items():
        if isinstance(v, list) and all(isinstance(x, str) for x in v):
            v = np.array(v, dtype=h5py.string_dtype())
        obj.attrs[k] = v


def _listdir(d: Path) -> list[Path]:
    try:
        return list(d.iterdir()) if d.is_dir() and not d.is_symlink() else []
    except OSError:
        return []


def _holder(fd: int) -> str:
    """Who holds the lock, as its record in the lock file says: "pid N" (and "no longer
    running" when that pid is gone: then a process it started holds the lock)."""
    text = os.pread(fd, 64, 0).decode(errors="replace").strip()
    if not text.isdigit():
        return "pid unknown"
    pid = int(text)
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return f"pid {pid}, no longer running"
    except PermissionError:
        pass
    return f"pid {pid}"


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
            if any(not (sub == "index" and _ATOMIC_TMP.fullmatch(n) and "-catalog.json" in n) for n in inside):
                return (root / "catalog.json").is_file()  # created meanwhile, then written to
    except (NotADirectoryError, FileNotFoundError):
        return False
    return True


def _now() -> datetime:
    return datetime.now(UTC)
