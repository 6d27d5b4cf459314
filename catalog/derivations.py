"""Derivation records: one clip, many derivations (catalog/README.md, "Derivation records").

Two recipes (or two runs) that make an identical B' make one clip: its id is its content. The
index keeps the row of the first; rows are never rewritten, so each later derivation — its
recipe, tags, derivation key and lineage — is a *derivation record*, written by the same commit
that would have added the row: ``derivations/derivations-<batch>.parquet``, its SHA-256 on the
batch's shard (``derivations_sha256``) beside the index part's, and committed by the rename of
the batch's index part like everything else the commit writes (an empty part when the batch
holds no new clip). A reader sees a record only once its part is committed and accepted.

The analysts' view of the index (``merged``, ``Catalog.clips``) is its rows with, per clip, the
tags of all its derivations and ``recipes``, every recipe that made it.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from .records import RecordFiles, batch_of, clip_problems, to_bytes
from .schema import DERIVATION_FIELDS, DERIVATION_SCHEMA

__all__ = ["DerivationFiles", "batch_of", "check_records", "merged", "new_records", "to_bytes"]

if TYPE_CHECKING:
    from .identity import StagedClip

FOLDER = "derivations"
DIGEST_ATTR = "derivations_sha256"  # on a shard's root: the SHA-256 of its batch's derivation records
RECIPES = pa.field(
    "recipes", pa.list_(pa.string()), metadata={"description": "every recipe that made the clip, the row's first"}
)

log = logging.getLogger("mana.catalog")


def file_name(batch: str) -> str:
    """The derivation records of one commit: ``derivations-<batch>.parquet``."""
    return f"{FOLDER}-{batch}.parquet"


def new_records(staged: list[StagedClip], fresh: list[StagedClip], known: set[str], batch: str) -> list[dict]:
    """The derivation records a commit adds: one per staged B' whose clip is already in the
    index (or added by an earlier clip of this batch) and whose derivation key no row or record
    holds yet (``known``). A key is recorded once, so a rerun adds nothing."""
    keys = set(known) | {s.derivation["derivation_key"] for s in fresh if s.derivation}
    rows = {id(s) for s in fresh}
    out = []
    for s in staged:
        if s.derivation is None or id(s) in rows or s.derivation["derivation_key"] in keys:
            continue
        keys.add(s.derivation["derivation_key"])
        out.append({**{k: s.derivation.get(k) for k in DERIVATION_FIELDS}, "batch": batch})
    return out


class DerivationFiles(RecordFiles):
    """The derivation-record files of a catalog (``CAT/derivations/``)."""

    def __init__(self, root: Path):
        super().__init__(root, FOLDER, DIGEST_ATTR, DERIVATION_SCHEMA, "a derivation-record file")


def check_records(index: pa.Table, records: pa.Table) -> tuple[np.ndarray, list[tuple[str, str]]]:
    """Which records belong (a mask), and (its file, a line) for each that does not: it names a clip the
    index does not hold or holds with another digest, or a derivation key a row or an earlier
    record already holds (a key is recorded once: catalog/README.md, "Derivation records")."""
    n = records.num_rows
    ok = np.ones(n, dtype=bool)
    if not n:
        return ok, []
    clips = clip_problems(index, records)
    row_keys = pc.is_in(records.column("derivation_key"), value_set=index.column("derivation_key")).to_pylist()
    seen: set[str] = set()
    why = []
    for i, r in enumerate(records.select(["derivation_key", "recipe", "batch"]).to_pylist()):
        key, where = r["derivation_key"][:12], file_name(r["batch"])
        what = f"derivations/{where}: derivation record {key} (recipe {r['recipe']})"
        if clips[i] is not None:
            problem = clips[i]
        elif row_keys[i] or r["derivation_key"] in seen:
            problem = "repeats a derivation key the catalog already holds"
        else:
            seen.add(r["derivation_key"])
            continue
        ok[i] = False
        why.append((f"derivations/{where}", f"{what} {problem}"))
    return ok, why


def merged(index: pa.Table, records: pa.Table) -> pa.Table:
    """The index as analysts query it: every row, its ``tags`` joined by the tags of its
    derivation records (after its own, in commit order, each once), and a ``recipes`` column:
    the row's recipe, then its records'. ``records`` must belong (``check_records``)."""
    n = index.num_rows
    recipe = index.column("recipe").combine_chunks()
    own = np.flatnonzero(pc.is_valid(recipe).to_numpy(zero_copy_only=False))
    rec_at = pc.index_in(records.column("clip_id"), value_set=index.column("clip_id")).to_numpy(zero_copy_only=False)
    recipes = _lists(
        n,
        [(own, recipe.take(pa.array(own))), (rec_at, records.column("recipe").combine_chunks())],
    )
    table = index.append_column(RECIPES, recipes)
    if not records.num_rows:
        return table
    tags = index.column("tags").combine_chunks()
    rec_tags = records.column("tags").combine_chunks()
    owners = [
        (pc.list_parent_indices(tags).to_numpy(), pc.list_flatten(tags)),
        (np.repeat(rec_at, pc.list_value_length(rec_tags).to_numpy(zero_copy_only=False)), pc.list_flatten(rec_tags)),
    ]
    return table.set_column(table.schema.get_field_index("tags"), table.schema.field("tags"), _lists(n, owners))


def _lists(n: int, parts: list[tuple[np.ndarray, pa.Array]]) -> pa.ListArray:
    """A list per row 0..n-1 of the (row, value) pairs of ``parts``, in their order, each
    value once per row."""
    owner = np.concatenate([np.asarray(o, dtype=np.int64) for o, _ in parts])
    values = pa.concat_arrays([v.cast(pa.string()) for _, v in parts])
    order = np.argsort(owner, kind="stable")
    owner, values = owner[order], values.take(pa.array(order))
    codes = pc.dictionary_encode(values).indices.to_numpy(zero_copy_only=False).astype(np.int64)
    _, first = np.unique(owner * (int(codes.max(initial=0)) + 1) + codes, return_index=True)
    keep = np.sort(first)
    offsets = np.concatenate([[0], np.cumsum(np.bincount(owner[keep], minlength=n))]).astype(np.int32)
    return pa.ListArray.from_arrays(pa.array(offsets), values.take(pa.array(keep)))
