"""Analysts' queries over the index: by tags, kind and recipe; SQL through DuckDB; lineage."""

from __future__ import annotations

from collections.abc import Iterable
from typing import TYPE_CHECKING

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from .store import Catalog, CatalogError

if TYPE_CHECKING:  # pandas loads with the first DataFrame made (Table.to_pandas): enrich workers make none
    import pandas as pd


def _has_tag(tags: pa.ChunkedArray, tag: str, n: int) -> np.ndarray:
    """Rows whose tag list contains ``tag``, vectorised over the flattened lists."""
    flat = pc.list_flatten(tags)
    owner = pc.list_parent_indices(tags)
    hit = pc.filter(owner, pc.equal(flat, tag)).to_numpy()
    mask = np.zeros(n, dtype=bool)
    mask[hit] = True
    return mask


def select(
    table: pa.Table,
    tags_all: Iterable[str] = (),
    tags_any: Iterable[str] = (),
    kind: str | None = None,
    recipe: str | None = None,
) -> pa.Table:
    """Rows with every tag of ``tags_all``, at least one of ``tags_any`` (if given), the kind
    and the recipe."""
    n = table.num_rows
    mask = np.ones(n, dtype=bool)
    tags = table.column("tags")
    for t in tags_all:
        mask &= _has_tag(tags, t, n)
    any_list = list(tags_any)
    if any_list:
        some = np.zeros(n, dtype=bool)
        for t in any_list:
            some |= _has_tag(tags, t, n)
        mask &= some
    if kind is not None:
        if kind not in ("captured", "derived"):
            raise CatalogError(f"kind must be 'captured' or 'derived', not {kind!r}")
        mask &= np.asarray(pc.equal(table.column("kind"), kind).to_numpy(zero_copy_only=False))
    if recipe is not None:
        mask &= np.asarray(pc.fill_null(pc.equal(table.column("recipe"), recipe), False).to_numpy(zero_copy_only=False))
    return table.filter(pa.array(mask))


def query(
    catalog: Catalog,
    tags_all: Iterable[str] = (),
    tags_any: Iterable[str] = (),
    kind: str | None = None,
    recipe: str | None = None,
    where: str | None = None,
) -> pd.DataFrame:
    """Matching clips as a DataFrame, one row per clip, all index columns.

    ``where`` is an SQL condition on the index columns (``"foot_slide_after < 0.5"``), run by DuckDB.
    """
    table = select(catalog.table(), tags_all, tags_any, kind, recipe)
    if where:
        return _duckdb(table, f"SELECT * FROM clips WHERE {where}")
    return table.to_pandas()


def _duckdb(table: pa.Table, statement: str) -> pd.DataFrame:
    import duckdb

    con = duckdb.connect()
    try:
        con.register("clips", table)
        return con.execute(statement).df()
    except duckdb.Error as e:
        raise CatalogError(f"SQL error: {str(e).splitlines()[0]}") from None
    finally:
        con.close()


def sql(catalog: Catalog, statement: str) -> pd.DataFrame:
    """Run SQL over the index with DuckDB; the table is called ``clips`` (tags: a list column)."""
    return _duckdb(catalog.table(), statement)


def lineage(catalog: Catalog, clip_id: str) -> dict:
    """The clip and, recursively, its parents: ``{"clip_id", "kind", "recipe", "role",
    "parents": [...]}``. Parents missing from the catalog are marked ``"missing": True``."""
    ids = catalog.ids()

    def node(cid: str, role: str | None, depth: int) -> dict:
        if cid not in ids:
            return {"clip_id": cid, "role": role, "missing": True, "parents": []}
        row = catalog.row(cid)
        out = {
            "clip_id": cid,
            "role": role,
            "kind": row["kind"],
            "recipe": row["recipe"],
            "source": row["source"],
            "parents": [],
        }
        if depth < 64:  # content ids cannot form cycles; the bound is only a guard
            out["parents"] = [
                {**node(p["clip_id"], p["role"], depth + 1), "pair": p["pair"]} for p in row["parents"] or []
            ]
        return out

    return node(catalog.resolve(clip_id), None, 0)
