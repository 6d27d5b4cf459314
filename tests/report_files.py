"""What a report folder holds, read back as the page reads it: its ``mana-meta`` JSON and its
targets' clips from ``clips/*.js`` (viz/report.py)."""

from __future__ import annotations

import json
import re
from pathlib import Path

_CALL = re.compile(r"manaReportClips\((\d+), (.*)\);\n\Z", re.S)


def page_meta(page: Path) -> dict:
    """The page's data: columns, rows, targets, examples, skeletons …"""
    return json.loads(re.search(r'id="mana-meta">(.*?)</script>', page.read_text(), re.S).group(1))


def target_clips(page: Path) -> list[dict]:
    """Each target's ``{"b": clip, "bp": clip}`` from the clip files next to ``page``, in order."""
    out: list[dict] = []
    for k, path in enumerate(sorted((page.parent / "clips").glob("*.js"))):
        m = _CALL.fullmatch(path.read_text())
        assert m is not None and int(m.group(1)) == k and path.name == f"{k:05d}.js", path
        out += json.loads(m.group(2))
    return out
