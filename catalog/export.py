"""Export clips as BVH files."""

from __future__ import annotations

import os
import re
from pathlib import Path

from engine.bvh import write_bvh

from .store import Catalog


def export_name(row: dict) -> str:
    """``{source stem}__{clip id}.bvh`` for captured clips, ``{recipe}-{B's stem}__{clip id}.bvh``
    for derived ones."""
    if row["kind"] == "captured" and row["source"]:
        stem = Path(row["source"]).stem
    else:
        stem = row["recipe"] or "derived"
    return f"{re.sub(r'[^A-Za-z0-9._-]+', '_', stem)}__{row['clip_id']}.bvh"


def export(catalog: Catalog, clip_ids: list[str], out_dir: str | os.PathLike[str]) -> list[Path]:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for ref in clip_ids:
        row = catalog.row(ref)
        path = out / export_name(row)
        write_bvh(catalog.read_motion(row["clip_id"]), path)
        written.append(path)
    return written
