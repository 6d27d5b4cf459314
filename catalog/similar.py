"""Nearest clips by motion descriptor (``mana similar``; a stable entry point for browsers).

``neighbours(catalog, clip_id, k, by)`` is the public function: the k clips nearest a clip by
its content or its style, with distances. For many queries over one state of the catalog,
build a ``Space`` once (``Space.of(catalog.clips())``) and call ``Space.query``. ``neighbours``
takes the space of a big catalog from its cache (``Space.cached``, catalog/spacecache.py), so a
new process does not prepare it again.

Candidates are the clips with a sound descriptor of the current version and the query's
skeleton id (descriptors of two layouts do not compare). Each part is scaled over all of them
(``engine.descriptor.part_points``: blocks z-scored and weighted; the style part centred by
content group, a clip's ``content:`` tag); ``tags`` narrows the clips returned, not the scale.
Distances are Euclidean in those units; the clip itself is never its own neighbour.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from engine.descriptor import distances2, part_points

from .descriptors import matrix
from .errors import CatalogError
from .query import has_tag
from .spacecache import Prepared, SpaceFiles, state_key
from .store import Catalog

BY = ("content", "style")


@dataclass(frozen=True)
class Neighbour:
    """One clip near the query: its id, name, distance (descriptor units) and tags."""

    clip_id: str
    name: str | None
    distance: float
    tags: list[str]


@dataclass(frozen=True)
class Space:
    """The described clips of one skeleton as points, per part (``by``), ready for queries.

    Attributes
    ----------
    clips : the clips table (``Catalog.clips``) restricted to the described clips, in order
    points : by part, (len(clips), d) float64
    norms2 : by part, (len(clips),) each point's squared length
    ids : (len(clips),) the clip ids, for lookups
    """

    clips: pa.Table
    points: dict[str, np.ndarray]
    norms2: dict[str, np.ndarray]
    ids: dict[str, int]

    @classmethod
    def of(cls, clips: pa.Table, skeleton_id: str | None = None, parts: tuple[str, ...] = BY) -> Space:
        """The clips of ``clips`` (with ``skeleton_id``, if given) that have a sound descriptor,
        as points of each part of ``parts``."""
        x, sound = matrix(clips)
        keep = sound
        if skeleton_id is not None:
            keep = keep & np.asarray(pc.equal(clips.column("skeleton_id"), skeleton_id).to_numpy(zero_copy_only=False))
        table = clips.filter(pa.array(keep))
        groups = content_groups(table)
        points = {by: part_points(x[keep], by, groups) for by in parts}
        norms2 = {by: np.einsum("nd,nd->n", p, p) for by, p in points.items()}
        return cls(table, points, norms2, _ids(table))

    @classmethod
    def cached(cls, catalog: Catalog, skeleton_id: str | None, by: str) -> Space:
        """``Space.of(catalog.clips(), skeleton_id, (by,))``, read from the catalog's cache when
        it holds this state's (catalog/spacecache.py), else prepared and, for a space of at
        least ``catalog.snapshot_rows`` clips, kept there."""
        clips = catalog.clips()
        key = state_key(catalog, skeleton_id, by)
        files = SpaceFiles(catalog.cache_dir)
        hit = files.read(key)
        if hit is not None:
            # Space.of keeps the clips in the table's order: the same rows, by id, or not this
            # index's space after all (the key says it is), and it is prepared anew.
            mask = pc.is_in(clips.column("clip_id"), value_set=hit.ids)
            table = clips if pc.all(mask).as_py() else clips.filter(mask)
            if table.column("clip_id").combine_chunks().equals(hit.ids):
                return cls(table, {by: hit.points}, {by: hit.norms2}, _ids(table))
        space = cls.of(clips, skeleton_id, (by,))
        if space.clips.num_rows >= catalog.snapshot_rows:
            prepared = Prepared(space.clips.column("clip_id").combine_chunks(), space.points[by], space.norms2[by])
            files.write(key, skeleton_id, by, prepared)
        return space

    def query(self, clip_id: str, k: int, by: str = "content", tags: tuple[str, ...] = ()) -> list[Neighbour]:
        """The k clips nearest ``clip_id`` (one of this space's) by ``by``, nearest first, among
        those with every tag of ``tags``; fewer when fewer qualify."""
        if by not in BY:
            raise CatalogError(f"--by must be one of {', '.join(BY)}, not {by!r}")
        if by not in self.points:
            raise CatalogError(f"this space was prepared without its {by} points")
        if k < 1:
            raise CatalogError(f"k must be at least 1, not {k}")
        at = self.ids.get(clip_id, -1)
        if at < 0:
            raise CatalogError(f"{clip_id}: has no descriptor; `mana fsck --repair` computes the missing ones")
        pts = self.points[by]
        d2 = distances2(pts, pts[at], self.norms2[by])
        for t in tags:
            d2[~has_tag(self.clips.column("tags"), t, len(pts))] = np.inf
        d2[at] = np.inf
        k = min(k, int(np.isfinite(d2).sum()))
        if k == 0:
            return []
        part = np.argpartition(d2, k - 1)[:k] if k < len(d2) else np.arange(len(d2))
        order = part[np.lexsort((part, d2[part]))]
        d = np.sqrt(d2[order])
        rows = self.clips.select(["clip_id", "name", "tags"]).take(pa.array(order)).to_pylist()
        return [Neighbour(r["clip_id"], r["name"], float(x), r["tags"]) for r, x in zip(rows, d, strict=True)]


def _ids(table: pa.Table) -> dict[str, int]:
    return {cid: i for i, cid in enumerate(table.column("clip_id").to_pylist())}


def content_groups(clips: pa.Table) -> np.ndarray:
    """Each clip's content group (n,): the value of its first ``content:`` tag, "" without one."""
    out = np.full(clips.num_rows, "", dtype=object)
    tags = clips.column("tags").combine_chunks()
    flat = pc.list_flatten(tags)
    owner = pc.list_parent_indices(tags).to_numpy(zero_copy_only=False)
    is_content = pc.starts_with(flat, "content:").to_numpy(zero_copy_only=False)
    values = np.asarray(flat.to_numpy(zero_copy_only=False), dtype=object)
    first = np.unique(owner[is_content], return_index=True)[1]
    out[owner[is_content][first]] = [v[len("content:") :] for v in values[is_content][first]]
    return out


def neighbours(
    catalog: Catalog, clip_id: str, k: int = 10, by: str = "content", tags: tuple[str, ...] = ()
) -> list[Neighbour]:
    """The k clips of ``catalog`` nearest ``clip_id`` (an id or a unique prefix) by ``by``
    ("content" or "style"), nearest first, with distances; among clips with every tag of
    ``tags``. Raises CatalogError (one line) for an unknown clip, a clip without descriptor,
    k < 1 or another ``by``."""
    cid = catalog.resolve(clip_id)
    clips = catalog.clips()
    sid = clips.column("skeleton_id")[pc.index(clips.column("clip_id"), cid).as_py()].as_py()
    return Space.cached(catalog, sid, by).query(cid, k, by, tuple(tags))
