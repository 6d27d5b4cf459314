"""Check a catalog against itself: every index row against its shard, and what nothing uses."""

from __future__ import annotations

from dataclasses import dataclass, field

import h5py
import numpy as np

from engine.motion import Motion

from .store import Catalog, CatalogError, motion_digest


@dataclass
class FsckReport:
    rows: int = 0
    problems: list[str] = field(default_factory=list)  # index rows whose data is wrong or missing
    orphans: list[str] = field(default_factory=list)  # files no index row uses
    removed: list[str] = field(default_factory=list)

    @property
    def clean(self) -> bool:
        return not self.problems and not self.orphans


def fsck(catalog: Catalog, repair: bool = False) -> FsckReport:
    """Check every row (shard present, clip present, shape, digest recomputed from the data);
    list orphan shards and temporary files; with ``repair``, delete only those orphans."""
    table = catalog.table()
    report = FsckReport(rows=table.num_rows)
    by_shard: dict[str, list[dict]] = {}
    for row in table.select(["clip_id", "digest", "shard", "skeleton_id", "frames", "channels"]).to_pylist():
        by_shard.setdefault(row["shard"], []).append(row)
    for shard, rows in sorted(by_shard.items()):
        path = catalog.shards / shard
        try:
            f = h5py.File(path, "r")
        except OSError as e:
            report.problems.extend(f"{r['clip_id']}: shard {shard} unreadable ({e})" for r in rows)
            continue
        with f:
            clips = f.get("clips")
            for r in rows:
                cid = r["clip_id"]
                if clips is None or cid not in clips:
                    report.problems.append(f"{cid}: missing from shard {shard}")
                    continue
                g = clips[cid]
                data = g["channels"][()]
                if data.shape != (r["frames"], r["channels"]):
                    report.problems.append(f"{cid}: shape {data.shape} != ({r['frames']}, {r['channels']})")
                    continue
                try:
                    sk = catalog.clip_skeleton(r["skeleton_id"], g)
                except (CatalogError, KeyError) as e:
                    report.problems.append(f"{cid}: {e}")
                    continue
                m = Motion(sk, np.asarray(data), float(g.attrs["frame_time"]))
                if motion_digest(m) != r["digest"]:
                    report.problems.append(f"{cid}: digest mismatch (data in {shard} changed)")
    orphans, temps = catalog.cleanup_candidates()
    report.orphans = [str(p.relative_to(catalog.root)) for p in [*orphans, *temps]]
    if repair and report.orphans:
        with catalog.writer():
            # Re-list under the lock: a writer may have committed meanwhile.
            orphans, temps = catalog.cleanup_candidates()
            for p in [*orphans, *temps]:
                p.unlink(missing_ok=True)
                report.removed.append(str(p.relative_to(catalog.root)))
        report.orphans = [o for o in report.orphans if o not in report.removed]
    return report
