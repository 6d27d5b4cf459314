"""Ingest BVH folders into a catalog: scan, parse in parallel, label, commit in batches.

Source files are only read. Bad files are reported with their reason and skipped; the good
ones still go in. Each batch is one commit, so a killed ingest loses at most its last batch.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable, Generator, Iterable, Iterator
from concurrent.futures import BrokenExecutor, Executor, ProcessPoolExecutor
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path

import regex

from engine.bvh import BvhError, read_bvh
from engine.errors import control_char, printable, shown
from engine.motion import Motion

from .creation import utc_now
from .describe import captured_name, nominal_fps
from .descriptors import columns_of
from .errors import CatalogError
from .identity import StagedClip, check_motion, clip_id_of, motion_digest, skeleton_id
from .lifeline import exit_with_parent
from .space import check_room, clips_bytes
from .store import Catalog

# dataset-2_walk-turn-left_elderly_001 → content:walk-turn-left, style:elderly, take:001
BANDAI_PATTERN = r"dataset-\d+_(?P<content>[^_]+)_(?P<style>[^_]+)_(?P<take>\d+)"
BATCH = 64
# Seconds one file name may take to match the label pattern. A name matches in microseconds;
# a pattern that backtracks without end ('(a|aa)+b') would hang the ingest instead.
LABEL_TIMEOUT = 1.0


def label_regex(pattern: str | None) -> regex.Pattern[str]:
    """A label pattern as a regex over the file stem.

    Either a regex with named groups, or a template such as ``{subject}_{trial}`` where each
    ``{name}`` matches a run of characters other than ``_``. Each named group becomes a tag
    ``name:value``. The pattern is compiled by the ``regex`` package, whose matching takes a
    time limit (``label_tags``); its syntax is that of ``re``.
    """
    pattern = pattern or BANDAI_PATTERN
    if "(?P<" not in pattern:
        parts = re.split(r"\{(\w+)\}", pattern)
        if len(parts) == 1:
            raise CatalogError(f"label pattern {shown(pattern)} has no {{name}} fields or named groups")
        pattern = "".join(regex.escape(p) if i % 2 == 0 else f"(?P<{p}>[^_]+)" for i, p in enumerate(parts))
    try:
        rx = regex.compile(pattern)
    except regex.error as e:
        raise CatalogError(f"label pattern {shown(pattern)} is not a valid regex: {e}") from None
    if not rx.groupindex:
        raise CatalogError(f"label pattern {shown(pattern)} has no named groups")
    return rx


def label_tags(stem: str, rx: regex.Pattern[str]) -> list[str]:
    """The ``name:value`` tags of a file stem, by the label pattern ``rx`` (``label_regex``).

    Raises
    ------
    CatalogError
        When matching takes longer than ``LABEL_TIMEOUT``: the pattern is at fault, not the file.
    """
    try:
        m = rx.fullmatch(stem, timeout=LABEL_TIMEOUT)
    except TimeoutError:
        raise CatalogError(
            f"label pattern {shown(rx.pattern)} takes more than {LABEL_TIMEOUT:g} s to match {shown(stem)}:"
            " it backtracks without end (a repeat inside a repeat, as in '(a|aa)+'); simplify it"
        ) from None
    return [] if m is None else [f"{k}:{v}" for k, v in m.groupdict().items() if v]


def check_tag(tag: str) -> str:
    key, sep, value = tag.partition(":")
    if not sep or not key or not value or any(c.isspace() for c in tag):
        raise CatalogError(f"tag {shown(tag)} is not KEY:VALUE")
    return tag


def scan(folders: Iterable[str | os.PathLike[str]]) -> list[Path]:
    """Every ``*.bvh`` (any case) under the folders, recursively, and the other paths given, sorted.

    Only names are listed, nothing is opened: a FIFO, a device or a symlink to one named
    ``*.bvh`` is listed like a file and refused, by name, when it is read. Symlinked folders
    are not followed (no loops). A path given that is not a folder is taken as a file, and
    listed even if it is missing or not ``*.bvh``: reading it fails it alone, by name.
    Each path is absolute with its folder resolved (``_resolved``): what ``source`` records.
    """
    found: set[Path] = set()
    for folder in folders:
        folder = Path(folder)
        if not folder.is_dir():
            found.add(_resolved(folder))
            continue
        for dirpath, _, files in os.walk(folder, followlinks=False):
            found.update(_resolved(Path(dirpath, f)) for f in files if f.lower().endswith(".bvh"))
    return sorted(found)


def _resolved(path: Path) -> Path:
    """``path`` absolute, its folder resolved (``..`` and symlinked folders: one file, one
    ``source``, however it was reached; catalog/README.md, the ``source`` column). The file's
    own name is kept as given, so a symlink named ``*.bvh`` is still refused by its name."""
    return path.absolute().parent.resolve() / path.name


def _parse(path: Path) -> tuple[Path, Motion | None, str | None]:
    """Read one file; a failure is returned as a one-line reason, never raised.

    Whatever a file makes the reader raise — MemoryError, RecursionError, a bug of ours — is
    that file's failure, not the batch's (only KeyboardInterrupt and SystemExit go through).
    """
    try:
        str(path).encode("utf-8")
    except UnicodeEncodeError:
        # The catalog stores names as UTF-8 (Parquet, HDF5): such a name cannot be kept, nor
        # printed as it is. The report gets it with the bad bytes escaped.
        shown = os.fsencode(path).decode("utf-8", "backslashreplace")
        return Path(shown), None, "file name is not valid UTF-8 (rename the file)"
    bad = control_char(str(path))
    if bad is not None:
        # The path is the clip's source and its stem the clip's name: a newline or an escape
        # would split or forge the lines they are printed on. The report gets it escaped.
        return Path(printable(str(path))), None, f"file name has a control character {bad!r} (rename the file)"
    if not path.exists() and not path.is_symlink():
        return path, None, "no such file or folder"
    if path.suffix.lower() != ".bvh":  # only a path given by name can be another file
        return path, None, "not a .bvh file"
    try:
        return path, read_bvh(path), None
    except BvhError as e:
        return path, None, e.what if e.line is None else f"line {e.line}: {e.what}"
    except OSError as e:
        return path, None, f"unreadable: {e.strerror or e}"
    except (ValueError, UnicodeDecodeError) as e:
        return path, None, f"not a BVH file: {_one_line(e)}"
    except Exception as e:
        return path, None, f"could not be read ({type(e).__name__}: {_one_line(e)})"


def _one_line(e: BaseException) -> str:
    text = " ".join(str(e).split())
    return text[:200] if text else type(e).__name__


def parse_files(paths: list[Path]) -> list[tuple[Path, Motion | None, str | None]]:
    """Parse files in this process; each result is (path, motion or None, reason or None)."""
    return [_parse(p) for p in paths]


def parse_in_processes(
    paths: list[Path], make_pool: Callable[[int], Executor], workers: int, chunk: int = 4
) -> Iterator[tuple[Path, Motion | None, str | None]]:
    """Parse files in worker processes, results in order, as ``parse_files`` does.

    ``make_pool(n)`` makes a pool of n processes. A worker that dies (killed, out of memory,
    a crash in native code) breaks its pool: the files of the chunk whose result was lost (to
    that or any other failure of the pool) are then parsed one by one, each in a fresh
    one-process pool, so the file that kills its parser is reported failed and the others are
    kept; the files after it go on in a new pool. Each breakage settles at least one chunk, so
    this ends.
    """
    start = 0
    while start < len(paths):
        pool = make_pool(workers)
        try:
            chunks = [paths[k : k + chunk] for k in range(start, len(paths), chunk)]
            futures = [pool.submit(parse_files, c) for c in chunks]
            for c, fut in zip(chunks, futures, strict=True):
                try:
                    results = fut.result()
                except Exception:  # BrokenExecutor, or a result that could not come back
                    break
                start += len(c)
                yield from results
            else:
                return
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
        for path in paths[start : start + chunk]:
            yield _parse_alone(path, make_pool)
        start += chunk


def _parse_alone(path: Path, make_pool: Callable[[int], Executor]) -> tuple[Path, Motion | None, str | None]:
    pool = make_pool(1)
    try:
        return pool.submit(_parse, path).result()
    except BrokenExecutor:
        return path, None, "its parser process died (killed, or out of memory)"
    except Exception as e:
        return path, None, f"its parser process failed ({type(e).__name__}: {_one_line(e)})"
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


@dataclass
class IngestReport:
    """What an ingest did: ids added, how many were already present, and each failure."""

    added: list[str] = field(default_factory=list)
    already_present: int = 0
    failed: list[tuple[str, str]] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.failed


def stage(path: Path, motion: Motion, tags: list[str], previous: dict[str, str]) -> StagedClip:
    """The index row and data for a freshly parsed captured clip."""
    digest = motion_digest(motion)
    cid = clip_id_of(digest)
    sk = motion.skeleton
    now = utc_now()
    all_tags = sorted(set(["kind:captured", *tags]))
    prior = previous.get(str(path))
    row = {
        "clip_id": cid,
        "digest": digest,
        "kind": "captured",
        "skeleton_id": skeleton_id(sk),
        "joints": sk.n_joints,
        "channels": sk.n_channels,
        "frames": motion.n_frames,
        "fps": nominal_fps(motion.frame_time),
        "duration": motion.n_frames * motion.frame_time,
        "tags": all_tags,
        "source": str(path),
        "replaces": prior if prior and prior != cid else None,
        "ingested_at": now,
        "name": captured_name(path),
        "frame_time": float(motion.frame_time),
        **columns_of(motion),
    }
    return StagedClip(row=row, motion=motion)


def ingest(
    catalog: Catalog,
    folders: Iterable[str | os.PathLike[str]],
    tags: Iterable[str] = (),
    label_pattern: str | None = None,
    workers: int | None = None,
    batch: int = BATCH,
    progress: Callable[[int, int], None] | None = None,
) -> IngestReport:
    """Ingest every BVH file under ``folders``.

    Parameters
    ----------
    tags : KEY:VALUE strings added to every clip
    label_pattern : see ``label_regex``; the Bandai Namco scheme by default
    workers : parser processes (default: one per core but one, and none — parse here — for
        fewer than 64 files); 1 parses in this process
    batch : clips per commit
    progress : called as ``progress(done, total)`` after each file is parsed
    """
    paths = scan(folders)
    sink = IngestSink(catalog, tags, label_pattern, batch)
    sink.label(paths)  # a pattern that cannot match a name fails here, before any commit
    if workers is None:
        # Measured (bench/bench_catalog.py): a spawned parser per core loses to parsing here on
        # a 2-core machine — each worker starts a Python first and shares the cores with the
        # committing process. Leave a core to this process; parse small folders in-process.
        workers = 1 if len(paths) < 64 else max(1, (os.cpu_count() or 1) - 1)
    results: Iterator[tuple[Path, Motion | None, str | None]]
    if workers > 1 and len(paths) > 1:
        results = parse_in_processes(paths, _parser_pool, min(workers, len(paths)))
    else:
        results = map(_parse, paths)
    try:
        for done, parsed in enumerate(results, 1):
            if progress:
                progress(done, len(paths))
            sink.add(*parsed)
        sink.flush()
    finally:
        if isinstance(results, Generator):
            results.close()  # shuts its pool down
    return sink.report


def _parser_pool(workers: int) -> ProcessPoolExecutor:
    # The parsers are spawned by the thread that consumes their results and shuts the pool
    # down, so the kernel may end them with it: a killed ingest leaves none behind.
    return ProcessPoolExecutor(
        max_workers=workers,
        mp_context=get_context("spawn"),
        initializer=exit_with_parent,
        initargs=(os.getpid(),),
    )


class IngestSink:
    """The single writer of an ingest: labels parsed clips, skips known ones, commits in batches."""

    def __init__(
        self, catalog: Catalog, tags: Iterable[str] = (), label_pattern: str | None = None, batch: int = BATCH
    ):
        self.catalog = catalog
        self.user_tags = [check_tag(t) for t in tags]
        self.rx = label_regex(label_pattern)
        self.batch = batch
        self.report = IngestReport()
        frame = catalog.frame()
        self.previous: dict[str, str] = {}
        if len(frame):
            captured = frame[frame["kind"] == "captured"].sort_values("ingested_at")
            self.previous = dict(zip(captured["source"], captured["clip_id"], strict=True))
        self.present = set(frame["clip_id"]) if len(frame) else set()
        self.pending: list[StagedClip] = []
        self.labels: dict[str, list[str]] = {}

    def label(self, paths: Iterable[Path]) -> None:
        """Match the label pattern on every file's stem now (kept for ``add``): one it cannot
        match in time raises CatalogError before anything is parsed or committed."""
        for path in paths:
            if path.stem not in self.labels:
                self.labels[path.stem] = label_tags(path.stem, self.rx)

    def add(self, path: Path, motion: Motion | None, error: str | None) -> None:
        if motion is None:
            self.report.failed.append((str(path), error or "unknown error"))
            return
        try:  # what the commit would refuse fails this file alone, not its batch
            check_motion(motion, path.name)
        except CatalogError as e:
            self.report.failed.append((str(path), str(e).split(": ", 1)[-1]))
            return
        labels = self.labels.get(path.stem)
        if labels is None:
            labels = label_tags(path.stem, self.rx)
        staged = stage(path, motion, [*labels, *self.user_tags], self.previous)
        if staged.row["clip_id"] in self.present:
            self.report.already_present += 1
            return
        self.present.add(staged.row["clip_id"])
        self.pending.append(staged)
        if len(self.pending) >= self.batch:
            self.flush()

    def flush(self) -> None:
        if self.pending:
            # A full disk is said before the commit starts its shard (catalog/space.py).
            check_room(f"{self.catalog.shards}/", clips_bytes(s.motion for s in self.pending))
            added = self.catalog.commit(self.pending)
            self.report.added.extend(r["clip_id"] for r in added)
            self.report.already_present += len(self.pending) - len(added)
            self.pending.clear()
