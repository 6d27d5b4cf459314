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
import os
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

from engine.motion import Motion, Skeleton

from .schema import COLUMNS, INDEX_SCHEMA, INDEX_VERSION

FORMAT = "mana-catalog"
LOCK_TIMEOUT_S = 60.0  # default wait for the write lock; MANA_LOCK_TIMEOUT_S overrides it
LAYOUT = ("shards", "index", "skeletons", "cache")  # what ``create`` makes before the marker
SNAPSHOT_ROWS = 5000  # below this, reading the Parquet parts is already fast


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
    tmp = path.with_name(f".tmp-{uuid.uuid4().hex}-{path.name}")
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
        info = json.loads(meta.read_text())
        if info.get("format") != FORMAT:
            raise CatalogError(f"{self.root}: catalog.json is not a {FORMAT} file")
        if str(info.get("index_version")) != INDEX_VERSION:
            raise CatalogError(
                f"{self.root}: index version {info.get('index_version')} is not supported "
                f"(this mana reads {INDEX_VERSION})"
            )
        self._index_cache: tuple[tuple[str, ...], pa.Table] | None = None
        self._part_tables: dict[str, pa.Table] = {}  # part file name → its rows (parts never change)
        self._skeletons: dict[str, str] = {}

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
                tmp = root / "index" / f".tmp-{uuid.uuid4().hex}-catalog.json"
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
            with tempfile.TemporaryFile(dir=self.root, prefix=".tmp-"):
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

    def table(self) -> pa.Table:
        """All committed index rows as a pyarrow Table (first row wins for a repeated clip id).

        Parts are never rewritten, so a Catalog keeps the ones it has read and, when new parts
        appear (another process committed, or this one), reads only those: a writer that
        commits batch after batch does not decode the whole index again each time.
        """
        parts = self._parts()
        key = tuple(p.name for p in parts)
        if self._index_cache is not None and self._index_cache[0] == key:
            return self._index_cache[1]
        known = self._part_tables
        cold = not any(p.name in known for p in parts)
        # A cold read starts from the merged snapshot of a big index, if one matches these parts.
        table = self._read_snapshot(self._snapshot_path(key)) if cold and parts else None
        if table is None and parts:
            for p in parts:
                if p.name not in known:
                    known[p.name] = pq.read_table(p, schema=INDEX_SCHEMA)
            table = pa.concat_tables([known[p.name] for p in parts])
            # all ids distinct (the usual case): checked in C; np.unique sorts Python strings
            if pc.count_distinct(table.column("clip_id")).as_py() != table.num_rows:
                ids = table.column("clip_id").to_numpy(zero_copy_only=False)
                _, first = np.unique(ids, return_index=True)
                table = table.take(np.sort(first))
            if cold and table.num_rows >= self.snapshot_rows:
                self._write_snapshot(self._snapshot_path(key), table)
        elif table is None:
            table = INDEX_SCHEMA.empty_table()
        self._index_cache = (key, table)
        return table

    # Decoding every Parquet part costs ~100 ms per 100,000 rows; an uncompressed Arrow copy of
    # the merged index, memory-mapped, loads in a few ms. It is a cache: named by a hash of the
    # committed part names (so it can never describe another index), written atomically by the
    # first reader that misses it, never by a commit, and older copies are removed.
    def _snapshot_path(self, key: tuple[str, ...]) -> Path:
        digest = hashlib.sha256("\n".join(key).encode()).hexdigest()[:20]
        return self.cache_dir / f"index-{digest}.arrow"

    @staticmethod
    def _read_snapshot(path: Path) -> pa.Table | None:
        try:
            with pa.memory_map(str(path)) as source:
                table = pa.ipc.open_file(source).read_all()
        except (OSError, pa.ArrowInvalid):
            return None
        return table if table.schema.equals(INDEX_SCHEMA) else None

    def _write_snapshot(self, path: Path, table: pa.Table) -> None:
        def write(tmp: Path) -> None:
            with pa.OSFile(str(tmp), "wb") as sink, pa.ipc.new_file(sink, table.schema) as writer:
                writer.write_table(table)

        try:
            self.cache_dir.mkdir(exist_ok=True)
            _atomic_write(path, write)
            for old in self.cache_dir.glob("index-*.arrow"):
                if old != path:
                    old.unlink(missing_ok=True)
        except OSError:
            pass  # a read-only catalog still answers queries, only without the snapshot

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
        return skeleton_from_json(self.skeleton_text(sid), offsets, end_offsets)

    @staticmethod
    def _motion_from_group(skeleton: Skeleton, g: h5py.Group) -> Motion:
        return Motion(skeleton, g["channels"][()], float(g.attrs["frame_time"]), str(g.attrs.get("name", "")))

    def clip_skeleton(self, sid: str, g: h5py.Group) -> Skeleton:
        return self.skeleton(sid, g["offsets"][()], g["end_offsets"][()])

    def read_motion(self, clip_id: str) -> Motion:
        """The clip's Motion, read from its shard (each call opens the file: safe across processes)."""
        row = self.row(clip_id)
        return self.read_at(row["clip_id"], row["shard"], row["skeleton_id"])

    def read_at(self, clip_id: str, shard: str, skeleton_id: str) -> Motion:
        """A clip read straight from the shard its index row names (rows and shards are never
        rewritten, so a row read once stays true)."""
        try:
            with h5py.File(self.shards / shard, "r") as f:
                g = f["clips"][clip_id]
                return self._motion_from_group(self.clip_skeleton(skeleton_id, g), g)
        except (OSError, KeyError) as e:
            raise CatalogError(f"{clip_id}: cannot read from shard {shard} ({e})") from None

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
        with h5py.File(self.shards / row["shard"], "r") as f:
            text = f["clips"][row["clip_id"]].attrs.get("provenance")
        return None if text is None else json.loads(text)

    # -- writing ------------------------------------------------------------------------------

    def commit(self, staged: list[StagedClip], lock_timeout: float | None = None) -> list[dict]:
        """Add clips in one batch (one shard, one index part). Clips already present are skipped.

        Returns the rows actually added.
        """
        with self.writer(lock_timeout):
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

            def write_shard(tmp: Path) -> None:
                with h5py.File(tmp, "w") as f:
                    clips = f.create_group("clips")
                    for s in fresh:
                        g = clips.create_group(s.row["clip_id"])
                        g.create_dataset("channels", data=np.asarray(s.motion.channels, dtype="<f8"))
                        g.create_dataset("offsets", data=s.motion.skeleton.offsets)
                        g.create_dataset("end_offsets", data=s.motion.skeleton.end_offsets)
                        g.attrs["frame_time"] = float(s.motion.frame_time)
                        g.attrs["skeleton_id"] = s.row["skeleton_id"]
                        g.attrs["digest"] = s.row["digest"]
                        g.attrs["name"] = s.motion.name
                        if s.provenance is not None:
                            g.attrs["provenance"] = s.provenance

            _atomic_write(self.shards / shard, write_shard)
            for s in fresh:
                sid = s.row["skeleton_id"]
                path = self.skeleton_dir / f"{sid}.json"
                if not path.exists():
                    text = skeleton_json(s.motion.skeleton)
                    _atomic_write(path, lambda p, text=text: p.write_text(text))
            rows = [{**{c: None for c in COLUMNS}, **s.row, "shard": shard, "batch": batch} for s in fresh]
            table = pa.Table.from_pylist(rows, schema=INDEX_SCHEMA)
            _atomic_write(self.index_dir / f"part-{batch}.parquet", lambda p: pq.write_table(table, p))
            return rows

    def cleanup_candidates(self) -> tuple[list[Path], list[Path]]:
        """(shards no index row uses, leftover temporary files): what fsck may remove."""
        used = set(self.table().column("shard").to_pylist())
        orphans = sorted(p for p in self.shards.glob("shard-*.h5") if p.name not in used)
        temps = sorted(p for d in (self.shards, self.index_dir, self.skeleton_dir) for p in d.glob(".tmp-*"))
        return orphans, temps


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
            if any(not (sub == "index" and n.startswith(".tmp-") and n.endswith("-catalog.json")) for n in inside):
                return (root / "catalog.json").is_file()  # created meanwhile, then written to
    except (NotADirectoryError, FileNotFoundError):
        return False
    return True


def _now() -> datetime:
    return datetime.now(UTC)
