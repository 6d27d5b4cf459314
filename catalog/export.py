"""Export clips as BVH files."""

from __future__ import annotations

import os
import re
from pathlib import Path

from engine.bvh_write import format_bvh

from .describe import NAME_SEP, captured_name
from .files import atomic_output, check_output
from .store import Catalog

STEM_LIMIT = 120  # characters of the name kept in a file name: with the id and ".bvh", under 255 bytes


def safe_stem(name: str, limit: int = STEM_LIMIT) -> str:
    """``name`` as a safe file name stem: the arrow of derived names as ``--``, every run of
    characters other than ASCII letters, digits, ``.``, ``_`` and ``-`` as ``_`` (no path
    separator, no control or shell character survives), no leading ``.`` or ``-`` (a hidden
    file, an option), at most ``limit`` characters; "clip" if nothing is left."""
    stem = re.sub(r"[^A-Za-z0-9._-]+", "_", name.replace(NAME_SEP, "--"))
    return stem.lstrip(".-")[:limit] or "clip"


def export_name(row: dict) -> str:
    """``<name>__<clip id>.bvh``, the clip's readable name made safe (``safe_stem``): for a
    captured clip its source file's stem, for a derived one ``<B's name>--<recipe>``. A row
    from before names falls back to its source's stem, or its recipe."""
    name = row.get("name") or (captured_name(row["source"]) if row.get("source") else None)
    return f"{safe_stem(name or row.get('recipe') or 'derived')}__{row['clip_id']}.bvh"


def export(catalog: Catalog, clip_ids: list[str], out_dir: str | os.PathLike[str]) -> list[Path]:
    """Write each clip as ``out_dir/<export_name>``; the paths written.

    ``out_dir`` is checked as every output is (``catalog.files.check_output``): a folder or
    nothing yet, outside every mana catalog; each file in it is written atomically and only
    over a regular file.
    """
    out = Path(out_dir)
    check_output(out, folder=True)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for ref in clip_ids:
        row = catalog.row(ref)
        path = out / export_name(row)
        text = format_bvh(catalog.read_motion(row["clip_id"]))
        with atomic_output(path) as f:
            f.write(text)
        written.append(path)
    return written
