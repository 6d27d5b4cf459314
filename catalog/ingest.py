"""Ingest BVH folders into a catalog: scan, parse in parallel, label, commit in batches.

Source files are only read. Bad files are reported with their reason and skipped; the good
ones still go in. Each batch is one commit, so a killed ingest loses at most its last batch.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path

from engine.bvh import BvhError, read_bvh
from engine.motion import Motion

from .lifeline import exit_with_parent
from .store import Catalog, CatalogError, StagedClip, _now, clip_id_of, motion_digest, skeleton_id

# dataset-2_walk-turn-left_elderly_001 → content:walk-turn-left, style:elderly, take:001
BANDAI_PATTERN = r"dataset-\d+_(?P<content>[^_]+)_(?P<style>[^_]+)_(?P<take>\d+)"
BATCH = 64


def label_regex(pattern: str | None) -> re.Pattern[str]:
    """A label pattern as a regex over the file stem.

    Either a regex with named groups, or a template such as ``{subject}_{trial}`` where each
    ``{name}`` matches a run of characters other than ``_``. Each named group becomes a tag
    ``name:value``.
    """
    pattern = pattern or BANDAI_PATTERN
    if "(?P<" not in pattern:
        parts = re.split(r"\{(\w+)\}", pattern)
        if len(parts) == 1:
            raise CatalogError(f"label pattern {pattern!r} has no {{name}} fields or named groups")
        pattern = "".join(re.escape(p) if i % 2 == 0 else f"(?P<{p}>[^_]+)" for i, p in enumerate(parts))
    try:
        rx = re.compile(pattern)
    except re.error as e:
        raise CatalogError(f"label pattern {pattern!r} is not a valid regex: {e}") from None
    if not rx.groupindex:
        raise CatalogError(f"label pattern {pattern!r} has no named groups")
    return rx


def label_tags(stem: str, rx: re.Pattern[str]) -> list[str]:
    m = rx.fullmatch(stem)
    return [] if m is None else [f"{k}:{v}" for k, v in m.groupdict().items() if v]


def check_tag(tag: str) -> str:
    key, sep, value = tag.partition(":")
    if not sep or not key or not value or any(c.isspace() for c in tag):
        raise CatalogError(f"tag {tag!r} is not KEY:VALUE")
    return tag


def scan(folders: Iterable[str | os.PathLike[str]]) -> list[Path]:
    """Every ``*.bvh`` (any case) under the folders, recursively, sorted; folders must exist."""
    found: set[Path] = set()
    for folder in folders:
        folder = Path(folder)
        if not folder.exists():
            raise CatalogError(f"{folder}: no such folder")
        if folder.is_file():
            found.add(folder.absolute())
            continue
        for dirpath, _, files in os.walk(folder, followlinks=False):
            found.update(Path(dirpath, f).absolute() for f in files if f.lower().endswith(".bvh"))
    return sorted(found)


def _parse(path: Path) -> tuple[Path, Motion | None, str | None]:
    """Read one file; a failure is returned as a one-line reason, never raised."""
    try:
        return path, read_bvh(path), None
    except BvhError as e:
        return path, None, e.what if e.line is None else f"line {e.line}: {e.what}"
    except OSError as e:
        return path, None, f"unreadable: {e.strerror or e}"
    except (ValueError, UnicodeDecodeError) as e:
        return path, None, f"not a BVH file: {e}"


def parse_files(paths: list[Path]) -> list[tuple[Path, Motion | None, str | None]]:
    """Parse files in this process; each result is (path, motion or None, reason or None)."""
    return [_parse(p) for p in paths]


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
    now = _now()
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
        "fps": motion.fps,
        "duration": motion.n_frames * motion.frame_time,
        "tags": all_tags,
        "source": str(path),
        "replaces": prior if prior and prior != cid else None,
        "ingested_at": now,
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
    if workers is None:
        # Measured (bench/bench_catalog.py): a spawned parser per core loses to parsing here on
        # a 2-core machine — each worker starts a Python first and shares the cores with the
        # committing process. Leave a core to this process; parse small folders in-process.
        workers = 1 if len(paths) < 64 else max(1, (os.cpu_count() or 1) - 1)
    results: Iterable[tuple[Path, Motion | None, str | None]]
    pool = None
    if workers > 1 and len(paths) > 1:
        # The parsers are spawned by this thread (in map) and it waits for them (shutdown), so
        # the kernel may end them with their parent: a killed ingest leaves none behind.
        pool = ProcessPoolExecutor(
            max_workers=min(workers, len(paths)),
            mp_context=get_context("spawn"),
            initializer=exit_with_parent,
            initargs=(os.getpid(),),
        )
        results = pool.map(_parse, paths, chunksize=4)
    else:
        results = map(_parse, paths)
    try:
        for done, parsed in enumerate(results, 1):
            if progress:
                progress(done, len(paths))
            sink.add(*parsed)
        sink.flush()
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
    return sink.report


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

    def add(self, path: Path, motion: Motion | None, error: str | None) -> None:
        if motion is None:
            self.report.failed.append((str(path), error or "unknown error"))
            return
        staged = stage(path, motion, [*label_tags(path.stem, self.rx), *self.user_tags], self.previous)
        if staged.row["clip_id"] in self.present:
            self.report.already_present += 1
            return
        self.present.add(staged.row["clip_id"])
        self.pending.append(staged)
        if len(self.pending) >= self.batch:
            self.flush()

    def flush(self) -> None:
        if self.pending:
            added = self.catalog.commit(self.pending)
            self.report.added.extend(r["clip_id"] for r in added)
            self.report.already_present += len(self.pending) - len(added)
            self.pending.clear()
