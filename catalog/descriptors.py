"""Each clip's motion descriptor (engine/descriptor.py) in the catalog.

A descriptor is computed when the clip is committed (ingest, and the commit of derived clips)
and stored in its index row (``descriptor``, ``descriptor_version``). Rows are never rewritten:
a clip whose row has none, or one of another version, gets a *descriptor record* from ``mana
fsck --repair`` (``descriptors/descriptors-<batch>.parquet``, committed like derivation records:
catalog/records.py). Readers (``Catalog.clips``) take a clip's row descriptor when it is of the
current version and sound, else its newest sound record of the current version.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from engine.descriptor import DESCRIPTOR_VERSION, LENGTH, describe
from engine.errors import EngineError
from engine.motion import Motion

from .creation import utc_now
from .records import RecordFiles
from .schema import DESCRIPTOR_RECORD_SCHEMA

if TYPE_CHECKING:
    from .store import Catalog

FOLDER = "descriptors"
DIGEST_ATTR = "descriptors_sha256"


class DescriptorFiles(RecordFiles):
    """The descriptor-record files of a catalog (``CAT/descriptors/``)."""

    def __init__(self, root: Path):
        super().__init__(root, FOLDER, DIGEST_ATTR, DESCRIPTOR_RECORD_SCHEMA, "a descriptor-record file")


def columns_of(m: Motion) -> dict:
    """The ``descriptor`` and ``descriptor_version`` of a clip's row: both None when the engine
    cannot describe it (a skeleton without a root that moves, a clip of one frame, ...)."""
    try:
        d = describe(m)
    except (EngineError, ValueError, FloatingPointError):
        return {"descriptor": None, "descriptor_version": None}
    if not np.isfinite(d).all():
        return {"descriptor": None, "descriptor_version": None}
    return {"descriptor": d.tolist(), "descriptor_version": DESCRIPTOR_VERSION}


def damage(values: pa.Array) -> np.ndarray:
    """Why each descriptor of a column is unusable ("" when it is sound): null is "missing",
    then "has N values, not LENGTH", "holds non-finite values". The column may have any list
    type (a part written by hand may not hold fixed-size lists)."""
    n = len(values)
    why = np.full(n, "", dtype=object)
    valid = pc.is_valid(values).to_numpy(zero_copy_only=False)
    why[~valid] = "missing"
    if not valid.any():
        return why
    lengths = pc.fill_null(pc.list_value_length(values), 0).to_numpy(zero_copy_only=False)
    wrong = valid & (lengths != LENGTH)
    why[wrong] = [f"has {k} values, not {LENGTH}" for k in lengths[wrong]]
    flat = pc.list_flatten(values).to_numpy(zero_copy_only=False)
    owner = pc.list_parent_indices(values).to_numpy(zero_copy_only=False)
    bad = np.zeros(n, dtype=bool)
    bad[owner[~np.isfinite(flat)]] = True
    why[valid & ~wrong & bad] = "holds non-finite values"
    return why


def belonging(index: pa.Table, records: pa.Table) -> pa.Table:
    """The records that name a clip of the index with its digest."""
    if not records.num_rows:
        return records
    at = pc.index_in(records.column("clip_id"), value_set=index.column("clip_id"))
    digests = index.column("digest").combine_chunks().take(at)
    ok = pc.fill_null(pc.equal(digests, records.column("digest")), False)
    return records.filter(ok)


def joined(table: pa.Table, records: pa.Table) -> pa.Table:
    """The clips' table with ``descriptor`` (and its version) taken from the newest sound
    record of the current version where the row's own is not sound and current."""
    if not records.num_rows:  # nothing to take (and a check of every row's values is not free)
        return table
    own_ok = (damage(table.column("descriptor").combine_chunks()) == "") & np.asarray(
        pc.fill_null(pc.equal(table.column("descriptor_version"), DESCRIPTOR_VERSION), False)
    )
    if own_ok.all():
        return table
    recs = records.filter(pc.equal(records.column("descriptor_version"), DESCRIPTOR_VERSION))
    recs = recs.filter(pa.array(damage(recs.column("descriptor").combine_chunks()) == ""))
    if not recs.num_rows:
        return table
    at = pc.index_in(recs.column("clip_id"), value_set=table.column("clip_id")).to_numpy(zero_copy_only=False)
    # The newest record of each clip: the last in commit order.
    source = np.full(table.num_rows, -1)
    source[at] = np.arange(len(at))
    use = (~own_ok) & (source >= 0)
    if not use.any():
        return table
    own = table.column("descriptor").combine_chunks()
    picked = pc.if_else(
        pa.array(use),
        recs.column("descriptor").combine_chunks().take(pa.array(np.where(use, source, 0))),
        own,
    )
    version = pc.if_else(pa.array(use), pa.scalar(DESCRIPTOR_VERSION), table.column("descriptor_version"))
    table = table.set_column(table.schema.get_field_index("descriptor"), table.schema.field("descriptor"), picked)
    i = table.schema.get_field_index("descriptor_version")
    return table.set_column(i, table.schema.field("descriptor_version"), version)


def matrix(clips: pa.Table) -> tuple[np.ndarray, np.ndarray]:
    """(descriptors (n, LENGTH) float32, sound (n,) bool) of a clips table (``Catalog.clips``):
    rows without a sound descriptor of the current version are zeros, not sound."""
    col = clips.column("descriptor").combine_chunks()
    sound = (damage(col) == "") & np.asarray(
        pc.fill_null(pc.equal(clips.column("descriptor_version"), DESCRIPTOR_VERSION), False)
    )
    x = np.zeros((clips.num_rows, LENGTH), dtype=np.float32)
    if sound.any():
        good = col.filter(pa.array(sound))
        x[sound] = pc.list_flatten(good).to_numpy(zero_copy_only=False).reshape(-1, LENGTH)
    return x, sound


def missing(catalog: Catalog) -> list[str]:
    """Clip ids without a sound descriptor of the current version, row or record."""
    clips = catalog.clips()
    _, sound = matrix(clips)
    return clips.column("clip_id").filter(pa.array(~sound)).to_pylist()


def compute_records(catalog: Catalog, clip_ids: list[str]) -> Iterator[dict | tuple[str, str]]:
    """A descriptor record per clip (or (clip id, why not) when its data cannot be read or
    described), reading one clip at a time."""
    rows = {r["clip_id"]: r["digest"] for r in catalog.table().select(["clip_id", "digest"]).to_pylist()}
    now = utc_now()
    for cid, m in zip(clip_ids, catalog.read_motions(clip_ids), strict=True):
        if not isinstance(m, Motion):
            yield cid, str(m)
            continue
        cols = columns_of(m)
        if cols["descriptor"] is None:
            yield cid, "the engine cannot describe it"
            continue
        yield {"clip_id": cid, "digest": rows[cid], **cols, "created_at": now}


def add_records(catalog: Catalog, records: list[dict]) -> None:
    """Commit descriptor records in one batch (a shard of no clips, a part of no rows)."""
    if records:
        catalog.commit([], extra=[(catalog.descriptor_files, records)])
