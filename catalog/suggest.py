"""Suggested tags: a ``content:`` or ``style:`` tag proposed for a clip lacking one, by the
labelled clips nearest it (``mana suggest-tags``; catalog/README.md, "Suggestion records").

The vote: the ``K`` nearest clips with a tag of the key, among the clips of the same skeleton
with a sound descriptor (``catalog.similar.Space``), by the descriptor part of the key (content
for ``content``, style for ``style``; every other key by content). Neighbour i at distance d_i
(d_1 the nearest) weighs w_i = (d_1 / d_i) ** POWER, so the nearest counts 1 and one twice as
far 1/16. The proposal is the value with the largest sum of weights (the nearer on a tie), and
its **confidence** is that sum over the sum of all K weights: in (0, 1], 1 when every neighbour
agrees. When the nearest is at distance 0 (a copy), only the neighbours at distance 0 vote.

Suggestions are kept apart from tags as *suggestion records*
(``suggestions/suggestions-<batch>.parquet``, committed like the other record kinds,
catalog/records.py). The clip view's ``suggested_tags`` (a list of ``{tag, confidence}``) holds
each clip's newest suggestion per key while the clip has no tag of that key; ``mana tag
--accept`` turns them into tags by tag-edit records (catalog/tagedits.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from engine.descriptor import distances2

from .creation import utc_now
from .errors import CatalogError
from .records import RecordFiles
from .schema import SUGGESTED_TAG, SUGGESTION_SCHEMA
from .tagedits import in_order

if TYPE_CHECKING:
    from .store import Catalog

FOLDER = "suggestions"
DIGEST_ATTR = "suggestions_sha256"
K = 5  # neighbours that vote (chosen on dataset-2: bench/bench_suggest.py)
POWER = 4  # of the weight (d_1 / d_i)
KEYS = ("content", "style")
ACCEPT_CONFIDENCE = 0.75  # `mana tag --accept`'s default: ≥ 98 % right on dataset-2 (bench/RESULTS.md)
SUGGESTED = pa.field(
    "suggested_tags",
    pa.list_(SUGGESTED_TAG),
    metadata={"description": "suggestion records: the newest per key the clip has no tag of, {tag, confidence}"},
)


class SuggestionFiles(RecordFiles):
    """The suggestion record files of a catalog (``CAT/suggestions/``)."""

    def __init__(self, root: Path):
        super().__init__(root, FOLDER, DIGEST_ATTR, SUGGESTION_SCHEMA, "a suggestion record file")


@dataclass(frozen=True)
class Vote:
    """A proposal for one clip: the value, its confidence and the clips that voted (indices)."""

    value: str
    confidence: float
    voters: np.ndarray


def values_of(tags: pa.ChunkedArray | pa.ListArray, key: str) -> np.ndarray:
    """Each row's value of its first ``key:`` tag, "" without one (n,)."""
    tags = tags.combine_chunks() if isinstance(tags, pa.ChunkedArray) else tags
    out = np.full(len(tags), "", dtype=object)
    flat = pc.list_flatten(tags)
    owner = pc.list_parent_indices(tags).to_numpy(zero_copy_only=False)
    hit = pc.starts_with(flat, f"{key}:").to_numpy(zero_copy_only=False)
    values = np.asarray(flat.to_numpy(zero_copy_only=False), dtype=object)
    first = np.unique(owner[hit], return_index=True)[1]
    out[owner[hit][first]] = [v[len(key) + 1 :] for v in values[hit][first]]
    return out


def vote(points: np.ndarray, labels: np.ndarray, at: int, k: int = K, norms2: np.ndarray | None = None) -> Vote | None:
    """The distance-weighted vote of the ``k`` points nearest ``points[at]`` whose label is not
    "" (the point itself never votes), or None when no other point is labelled."""
    d2 = distances2(points, points[at], norms2)
    d2[labels == ""] = np.inf
    d2[at] = np.inf
    k = min(k, int(np.isfinite(d2).sum()))
    if k == 0:
        return None
    near = np.argpartition(d2, k - 1)[:k] if k < len(d2) else np.arange(len(d2))
    near = near[np.lexsort((near, d2[near]))]
    d = np.sqrt(np.maximum(d2[near], 0.0))
    w = (d == 0).astype(float) if d[0] == 0 else (d[0] / d) ** POWER
    sums: dict[str, float] = {}
    for label, weight in zip(labels[near], w, strict=True):  # nearest first: it wins a tie
        sums[label] = sums.get(label, 0.0) + float(weight)
    best = max(sums, key=lambda v: sums[v])
    return Vote(best, sums[best] / float(w.sum()), near)


def by_part(key: str) -> str:
    """The descriptor part a key is voted by: style for ``style``, else content."""
    return "style" if key == "style" else "content"


def suggest(catalog: Catalog, key: str, min_confidence: float = 0.0) -> list[dict]:
    """A suggestion record for each described clip lacking a ``key:`` tag whose vote (by its
    skeleton's labelled clips) has at least ``min_confidence``: not yet committed."""
    from .similar import Space

    if not 0.0 <= min_confidence <= 1.0:
        raise CatalogError(f"--min-confidence must be in [0, 1], not {min_confidence}")
    clips = catalog.clips()
    now = utc_now()
    out = []
    for sid in pc.unique(clips.column("skeleton_id")).to_pylist():
        space = Space.of(clips, sid)
        labels = values_of(space.clips.column("tags"), key)
        if not (labels == "").any() or (labels != "").sum() == 0:
            continue
        by = by_part(key)
        pts, n2 = space.points[by], space.norms2[by]
        rows = space.clips.select(["clip_id", "digest"]).to_pylist()
        for at in np.flatnonzero(labels == ""):
            v = vote(pts, labels, int(at), K, n2)
            if v is None or v.confidence < min_confidence:
                continue
            out.append({"clip_id": rows[at]["clip_id"], "digest": rows[at]["digest"], "key": key,
                        "tag": f"{key}:{v.value}", "confidence": v.confidence,
                        "neighbours": [rows[j]["clip_id"] for j in v.voters], "created_at": now})  # fmt: skip
    return out


def commit_suggestions(catalog: Catalog, records: list[dict]) -> None:
    """Commit suggestion records in one batch."""
    if records:
        catalog.commit([], extra=[(catalog.suggestion_files, records)])


def joined(table: pa.Table, records: pa.Table) -> pa.Table:
    """The clips table with ``suggested_tags``: per clip, the newest suggestion of each key it
    has no tag of (``records`` must belong), in key order."""
    n = table.num_rows
    lists: list[list[dict] | None] = [[] for _ in range(n)]
    if records.num_rows:
        records = in_order(records)
        at = pc.index_in(records.column("clip_id"), value_set=table.column("clip_id")).to_numpy(zero_copy_only=False)
        newest: dict[tuple[int, str], dict] = {}
        for i, r in zip(at.tolist(), records.select(["key", "tag", "confidence"]).to_pylist(), strict=True):
            newest[(i, r["key"])] = r
        has = {key: values_of(table.column("tags"), key) for key in {k for _, k in newest}}
        for (i, key), r in sorted(newest.items()):
            if has[key][i] == "":
                lists[i].append({"tag": r["tag"], "confidence": r["confidence"]})
    return table.append_column(SUGGESTED, pa.array(lists, type=SUGGESTED.type))


def accepted_tags(clips: pa.Table, min_confidence: float) -> list[tuple[str, str, float]]:
    """(clip id, tag, confidence) for every suggested tag of ``clips`` (``Catalog.clips``
    rows) with at least ``min_confidence``."""
    if not 0.0 <= min_confidence <= 1.0:
        raise CatalogError(f"--min-confidence must be in [0, 1], not {min_confidence}")
    out = []
    for r in clips.select(["clip_id", "suggested_tags"]).to_pylist():
        out += [(r["clip_id"], s["tag"], s["confidence"]) for s in r["suggested_tags"] or []
                if s["confidence"] >= min_confidence]  # fmt: skip
    return out
