"""Check a catalog against itself: every index part against its commit record, every index row
against its shard, the skeleton files and run records; list what nothing uses."""

from __future__ import annotations

import json
import re
import shutil
import socket
import time
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from engine.motion import Motion

from . import descriptors, tagedits
from .atomic import ATOMIC_TMP, listdir
from .derivations import batch_of, check_records
from .errors import SHARD_ERRORS, CatalogError, first_line
from .identity import motion_digest
from .integrity import cleanup_candidates
from .records import RecordFiles
from .runfolders import RunFolders
from .runs import RunSummary, process_started
from .schema import INDEX_SCHEMA
from .store import Catalog


@dataclass
class FsckReport:
    rows: int = 0
    parts: int = 0
    problems: list[str] = field(default_factory=list)  # "<file>: what is wrong": damaged or foreign data
    orphans: list[str] = field(default_factory=list)  # files mana made that nothing uses, and its temporary files
    notes: list[str] = field(default_factory=list)  # worth knowing, not damage (an unfinished run, a legacy part)
    removed: list[str] = field(default_factory=list)
    repaired: list[str] = field(default_factory=list)  # what --repair added: descriptor records
    kept: list[str] = field(default_factory=list)  # orphans --repair left (a live run may still write them)
    cannot_repair: list[str] = field(default_factory=list)
    problem_files: list[str] = field(default_factory=list)  # the files the problems name, once each
    recomputed: int = 0  # derived clips recomputed from their lineage (``recompute``)

    @property
    def clean(self) -> bool:
        return not self.problems and not self.orphans

    def problem(self, path: str, what: str, line: str | None = None) -> None:
        """A problem in the file ``path`` (relative to the catalog): ``line``, or "path: what"."""
        self.problems.append(line or f"{path}: {what}")
        if path not in self.problem_files:
            self.problem_files.append(path)


def fsck(catalog: Catalog, repair: bool = False, recompute: bool = False, sample: int | None = None) -> FsckReport:
    """Check every index part (readable, in the commit record with the recorded digest, the
    index schema), every row (shard readable, clip present, shape, finite, digest recomputed
    from the data), the skeleton files and the run records; list orphans and temporary files.

    With ``repair``, delete only what mana made and nothing uses (orphans, temporary files);
    damaged committed data is never deleted: each such file is named in ``cannot_repair``.

    With ``recompute``, every derived clip (or a ``sample`` of them) is also recomputed from its
    lineage and its digest compared (``catalog.recompute``): one that differs is a problem.
    """
    report = FsckReport()
    rel = lambda p: str(Path(p).relative_to(catalog.root))  # noqa: E731
    good = []
    parts = catalog.records.parts()
    report.parts = len(parts)
    recording = catalog.records.recording()
    for part in parts:
        rows, why = catalog.check_part(part)
        # What fsck found is what the catalog's own reads use (no second check, no warnings).
        if rows is None:
            catalog.skip_part(part.name, why)
            report.problem(rel(part), why)
            if why.startswith("its commit record is in shards/"):
                report.problem_files.append(why.split()[5].rstrip(","))  # the damaged shard too
            continue
        catalog.accept_part(part.name, rows)
        good.append(rows)
        if not recording:
            report.notes.append(
                f"{rel(part)}: no commit record (written before mana kept them); the next commit records it"
            )
    table = pa.concat_tables(good) if good else INDEX_SCHEMA.empty_table()
    if pc.count_distinct(table.column("clip_id")).as_py() != table.num_rows:
        _, first = np.unique(table.column("clip_id").to_numpy(zero_copy_only=False), return_index=True)
        table = table.take(np.sort(first))
    report.rows = table.num_rows
    bad_skeletons = _check_skeletons(catalog, report, rel)
    by_shard: dict[str, list[dict]] = {}
    for row in table.select(["clip_id", "digest", "shard", "skeleton_id", "frames", "channels"]).to_pylist():
        by_shard.setdefault(row["shard"], []).append(row)
    for shard, rows in sorted(by_shard.items()):
        _check_shard(catalog, shard, [r for r in rows if r["skeleton_id"] not in bad_skeletons], report)
    _check_derivations(catalog, table, report, rel)
    _check_descriptors(catalog, table, report, rel)
    _check_tag_records(catalog, table, report, rel)
    _check_snapshots(catalog, table, report, rel)
    _check_cache(catalog, report, rel)
    _check_foreign(catalog, report, rel)
    live = _check_runs(catalog, report, rel)
    if recompute:
        _recompute(catalog, report, sample)
    orphans, temps = cleanup_candidates(catalog)
    report.orphans = [rel(p) for p in [*orphans, *temps]]
    if repair:
        if report.orphans:
            with catalog.writer():
                # Re-list under the lock: a writer may have committed meanwhile.
                orphans, temps = cleanup_candidates(catalog)
                for p in [*orphans, *temps]:
                    if live and not _written_under_lock(catalog, p):
                        report.kept.append(f"{rel(p)} (run {live[0]} is still running)")
                        continue
                    if p.is_dir() and not p.is_symlink():  # a report's folder, half written
                        shutil.rmtree(p, ignore_errors=True)
                    else:
                        p.unlink(missing_ok=True)
                    report.removed.append(rel(p))
            report.orphans = [o for o in report.orphans if o not in report.removed]
        report.cannot_repair = [
            f"{f}: damaged committed data; restore it from a backup or re-ingest its clips"
            for f in report.problem_files
        ]
        _repair_descriptors(catalog, report)
    return report


def _recompute(catalog: Catalog, report: FsckReport, sample: int | None) -> None:
    from .recompute import derived_ids, recompute

    t0 = time.perf_counter()
    results = [recompute(catalog, cid) for cid in derived_ids(catalog, sample)]
    for r in results:
        if r.status == "differs":
            report.problems.append(f"{r.clip_id}: {r.why}")
        elif r.status == "skipped":
            report.notes.append(f"{r.clip_id}: not recomputed, {r.why}")
    done = [r for r in results if r.status != "skipped"]
    seconds = time.perf_counter() - t0
    report.recomputed = len(done)
    per = f", {seconds / len(results):.2f} s per clip" if results else ""
    report.notes.append(
        f"recomputed {len(done)} derived clip(s) from their lineage in {seconds:.1f} s{per}: "
        f"{sum(r.status == 'same' for r in done)} the same"
    )


def _check_derivations(catalog: Catalog, table: pa.Table, report: FsckReport, rel) -> None:
    """The invariant of one clip, many derivations (catalog/README.md, "Derivation records"):
    every committed derivation-record file is recorded on its shard, every record names a
    clip of the index with the same digest and a key no row or earlier record holds, and every
    derived clip's key is findable (no other clip's), so a rerun finds it done."""
    records = _check_record_files(catalog, catalog.derivation_files, report, rel)
    for path, line in check_records(table, records)[1]:
        report.problem(path, "", line)
    owner: dict[str, str] = {}
    derived = table.filter(pc.equal(table.column("kind"), "derived")).select(["clip_id", "derivation_key", "batch"])
    for r in derived.to_pylist():
        key, cid, part = r["derivation_key"], r["clip_id"], f"index/part-{r['batch']}.parquet"
        # A clip made outside a recipe's plan has no key: there is no rerun to find it.
        if key and owner.setdefault(key, cid) != cid:
            report.problem(part, "", f"{cid}: derivation key {key[:12]} is clip {owner[key]}'s too")


def _check_descriptors(catalog: Catalog, table: pa.Table, report: FsckReport, rel) -> None:
    """Every row's descriptor is null (computed later, as a record) or sound: ``LENGTH`` finite
    values (catalog/descriptors.py); every descriptor-record file is its shard's record."""
    why = descriptors.damage(table.column("descriptor").combine_chunks())
    bad = np.flatnonzero((why != "") & (why != "missing"))
    for i, r in zip(bad, table.select(["clip_id", "batch"]).take(pa.array(bad)).to_pylist(), strict=True):
        report.problem(f"index/part-{r['batch']}.parquet", "", f"{r['clip_id']}: descriptor {why[i]}")
    _check_record_files(catalog, catalog.descriptor_files, report, rel)


def _check_record_files(catalog: Catalog, files: RecordFiles, report: FsckReport, rel) -> pa.Table:
    """Every record file of one kind whose commit is accepted is its shard's record, readable,
    of its kind's schema (catalog/records.py): the records of those that are."""
    accepted = {p.name for p in catalog.records.parts()} - set(catalog.skipped)
    good = []
    for path in files.paths():
        if f"part-{batch_of(path)}.parquet" not in accepted:
            continue  # a killed commit's (an orphan), or its part is the problem already named
        rows, what = files.check(path)
        if rows is None:
            files.skipped[path.name] = what or ""
            report.problem(rel(path), what or "")
        else:
            files.accept(path.name, rows)
            good.append(rows)
    return pa.concat_tables(good) if good else files.schema.empty_table()


def _check_tag_records(catalog: Catalog, table: pa.Table, report: FsckReport, rel) -> None:
    """Tag-edit and suggestion records (catalog/tagedits.py, catalog/suggest.py): each file its
    shard's record, each record naming a clip of the index with its digest and KEY:VALUE tags."""
    for files in (catalog.tag_edit_files, catalog.suggestion_files):
        records = _check_record_files(catalog, files, report, rel)
        for path, line in tagedits.check_records(table, records, files.folder)[1]:
            report.problem(path, "", line)


def _repair_descriptors(catalog: Catalog, report: FsckReport) -> None:
    """Compute the descriptors the clips lack (none in their row or a record, or a damaged or
    older one) and commit them as descriptor records, in batches."""
    todo = descriptors.missing(catalog)
    for start in range(0, len(todo), REPAIR_BATCH):
        made = []
        for rec in descriptors.compute_records(catalog, todo[start : start + REPAIR_BATCH]):
            if isinstance(rec, tuple):
                report.cannot_repair.append(f"{rec[0]}: no descriptor ({rec[1]})")
            else:
                made.append(rec)
        descriptors.add_records(catalog, made)
        report.repaired.extend(f"{r['clip_id']}: descriptor computed (a descriptor record)" for r in made)


def _check_snapshots(catalog: Catalog, table: pa.Table, report: FsckReport, rel) -> None:
    """The snapshot of today's index must hold exactly the rows its parts hold (a forged one
    whose bytes match its own name is still not the index)."""
    if catalog.skipped:
        return
    key = tuple(p.name for p in catalog.records.parts())
    snap = catalog.snapshots.read(key)
    if snap is not None and not snap.equals(table):
        for path in catalog.snapshots.paths():
            if path.name.startswith(catalog.snapshots.prefix(key)):
                report.problems.append(
                    f"{rel(path)}: an index snapshot that does not hold the index parts' rows (forged?); "
                    "never served while the newest part disagrees; delete it"
                )


def _check_cache(catalog: Catalog, report: FsckReport, rel) -> None:
    """Every result and failure in the cache must be its key's (catalog/cache.py): one that is
    not is never used, and is listed here."""
    cache = catalog.results()
    for path in cache.entries():
        why = cache.check_entry(path)
        if why:
            report.problems.append(f"{rel(path)}: {why}; delete it (the target is recomputed)")


# What each of the catalog's own folders holds (catalog/README.md, the layout): anything else
# there was not written by mana (an export pointed into the catalog, a copy) and is named.
REPAIR_BATCH = 500  # descriptors computed per commit by --repair

_OWN_NAMES = {
    "shards": re.compile(r"shard-.+\.h5"),
    "index": re.compile(r"part-.+\.parquet|_records\.sha256|records\.sha256"),
    "skeletons": re.compile(r"s[0-9a-f]+\.json"),
    "derivations": re.compile(r"derivations-.+\.parquet"),
    "descriptors": re.compile(r"descriptors-.+\.parquet"),
    "tag_edits": re.compile(r"tag_edits-.+\.parquet"),
    "suggestions": re.compile(r"suggestions-.+\.parquet"),
}


def _check_foreign(catalog: Catalog, report: FsckReport, rel) -> None:
    for sub, own in _OWN_NAMES.items():
        for path in listdir(catalog.root / sub):
            if not (own.fullmatch(path.name) or ATOMIC_TMP.fullmatch(path.name)):
                report.notes.append(f"{rel(path)}: not a file mana writes here (left as it is); move it out")


def _check_skeletons(catalog: Catalog, report: FsckReport, rel) -> set[str]:
    """Every skeleton file must parse; the ids of those that do not."""
    bad = set()
    for path in sorted(p for p in catalog.skeleton_dir.glob("*.json") if not p.name.startswith(".")):
        try:
            catalog.skeleton(path.stem)
        except CatalogError as e:
            bad.add(path.stem)
            report.problem(rel(path), str(e).split(": ", 1)[-1] + "; its clips cannot be read")
    return bad


def _check_shard(catalog: Catalog, shard: str, rows: list[dict], report: FsckReport) -> None:
    path = f"shards/{shard}"
    try:
        f = h5py.File(catalog.shards / shard, "r")
    except SHARD_ERRORS as e:
        report.problem(path, f"unreadable ({first_line(e)}); {len(rows)} clip(s) lost: {_ids(rows)}")
        return
    with f:
        for r in rows:
            cid = r["clip_id"]
            try:
                what = _check_clip(catalog, f, r)
            except CatalogError as e:
                what = str(e)
            except SHARD_ERRORS as e:
                what = f"damaged in shard {shard} ({first_line(e)})"
            if what:
                report.problem(path, what, f"{cid}: {what}")


def _check_clip(catalog: Catalog, f: h5py.File, r: dict) -> str | None:
    clips = f.get("clips")
    shard = r["shard"]
    if clips is None or r["clip_id"] not in clips:
        return f"missing from shard {shard}"
    g = clips[r["clip_id"]]
    data = np.asarray(g["channels"][()])
    if data.shape != (r["frames"], r["channels"]):
        return f"shape {data.shape} != ({r['frames']}, {r['channels']}) in shard {shard}"
    if not np.isfinite(data).all():
        return f"non-finite values in its channels in shard {shard}"
    m = Motion(catalog.clip_skeleton(r["skeleton_id"], g), data, float(g.attrs["frame_time"]))
    if motion_digest(m) != r["digest"]:
        return f"digest mismatch (data in {shard} changed)"
    return None


def _ids(rows: list[dict], n: int = 3) -> str:
    ids = [r["clip_id"] for r in rows]
    return ", ".join(ids[:n]) + (f" and {len(ids) - n} more" if len(ids) > n else "")


def _check_runs(catalog: Catalog, report: FsckReport, rel) -> list[str]:
    """Run records: unreadable ones are problems; one left "running" is a note (the run was
    killed, or is still going). Returns the ids of the runs still alive on this machine."""
    live = []
    for path in RunFolders(catalog.root).run_record_paths():
        try:
            run = RunSummary.from_dict(json.loads(path.read_text(encoding="utf-8")))
        except (OSError, ValueError) as e:
            report.problem(rel(path), f"unreadable run record ({first_line(e)})")
            continue
        if run.status != "running":  # an old record without a status is of a completed run
            continue
        if _alive(run):
            live.append(path.stem)
            report.notes.append(f"{rel(path)}: run of {run.recipe} is still running (pid {run.pid})")
        else:
            report.notes.append(
                f"{rel(path)}: run of {run.recipe} started {run.started_at} never finished "
                f"(killed?); what it committed is in the index, `mana report --run {path.stem[:8]}` shows it"
            )
    return live


def _alive(run: RunSummary) -> bool:
    """Whether the run's own process is alive here: its pid *and* its start time (a record
    without one, or a pid that another process has now, is of a run that is gone)."""
    if not isinstance(run.pid, int) or run.host != socket.gethostname():
        return False
    started = run.pid_started
    if not isinstance(started, int | float) or isinstance(started, bool):
        return False
    now = process_started(run.pid)
    return now is not None and abs(now - started) < 1.0


def _written_under_lock(catalog: Catalog, p: Path) -> bool:
    """Temporary files of commits (shards, index parts and records, skeletons) are written
    under the lock fsck holds; the cache's, reports' and run records' are not."""
    under_lock = (catalog.shards, catalog.index_dir, catalog.skeleton_dir, catalog.derivation_files.dir,
                  catalog.descriptor_files.dir, catalog.tag_edit_files.dir, catalog.suggestion_files.dir,
                  catalog.root)
    return p.parent in under_lock and p.name != "lock"


def run_alive(run: RunSummary) -> bool:
    """Whether the process of a run record is alive on this machine (a record left "running"
    by a process that is gone is a killed run)."""
    return _alive(run)
