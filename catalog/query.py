"""Analysts' queries over the index: by tags, kind and recipe; SQL through DuckDB; lineage."""

from __future__ import annotations

import difflib
import math
import os
import re
from collections.abc import Iterable
from typing import TYPE_CHECKING

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from engine.errors import shown

from .errors import CatalogError
from .store import Catalog

if TYPE_CHECKING:  # pandas loads with the first DataFrame made (Table.to_pandas): enrich workers make none
    import pandas as pd


def has_tag(tags: pa.ChunkedArray, tag: str, n: int) -> np.ndarray:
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
    """Rows of ``Catalog.clips()`` with every tag of ``tags_all``, at least one of ``tags_any``
    (if given), the kind and the recipe: any of the clip's ``recipes``, the row's or a
    derivation record's (catalog/README.md, "Derivation records")."""
    n = table.num_rows
    mask = np.ones(n, dtype=bool)
    tags = table.column("tags")
    for t in tags_all:
        mask &= has_tag(tags, t, n)
    any_list = list(tags_any)
    if any_list:
        some = np.zeros(n, dtype=bool)
        for t in any_list:
            some |= has_tag(tags, t, n)
        mask &= some
    if kind is not None:
        if kind not in ("captured", "derived"):
            raise CatalogError(f"kind must be 'captured' or 'derived', not {kind!r}")
        mask &= np.asarray(pc.equal(table.column("kind"), kind).to_numpy(zero_copy_only=False))
    if recipe is not None:
        mask &= has_tag(table.column("recipes"), recipe, n)
    return table.filter(pa.array(mask))


def unknown_terms(table: pa.Table, tags: Iterable[str] = (), recipe: str | None = None) -> list[str]:
    """A one-line hint for each of ``tags`` no clip has and for a ``recipe`` no clip was made
    by, naming the closest ones the catalog has (``difflib``): a query for something nobody
    has is most likely a typo, and its empty answer alone would not say so. ``table`` is
    ``Catalog.clips()``."""
    known_tags = set(pc.unique(pc.list_flatten(table.column("tags"))).to_pylist()) if table.num_rows else set()
    recipes = pc.unique(pc.list_flatten(table.column("recipes"))).to_pylist() if table.num_rows else []
    hints = []
    asked = [("tag", t, known_tags) for t in dict.fromkeys(tags)]
    if recipe is not None:
        asked.append(("recipe", recipe, set(recipes)))
    for what, term, known in asked:
        if term in known:
            continue
        close = difflib.get_close_matches(term, sorted(known), n=3, cutoff=0.6)
        if close:
            hint = "did you mean " + ", ".join(repr(c) for c in close) + "?"
        elif not table.num_rows:
            hint = "the catalog is empty"
        elif not known:
            hint = "the catalog has no derived clips"
        else:
            hint = f"none is close ({len(known)} {what}s in the catalog)"
        verb = "has tag" if what == "tag" else "was made by recipe"
        hints.append(f"no clip {verb} {term!r}; {hint}")
    return hints


def query(
    catalog: Catalog,
    tags_all: Iterable[str] = (),
    tags_any: Iterable[str] = (),
    kind: str | None = None,
    recipe: str | None = None,
    where: str | None = None,
) -> pd.DataFrame:
    """Matching clips as a DataFrame, one row per clip, all index columns.

    ``where`` is one SQL expression on the index columns (``"foot_slide_after < 0.5"``), parsed
    by DuckDB as a single expression (never pasted into a statement) and run in the sandbox of
    :func:`sql`.
    """
    table = select(catalog.clips(), tags_all, tags_any, kind, recipe)
    if not where:
        return table.to_pandas()
    import duckdb

    try:
        condition = duckdb.SQLExpression(where)
    except duckdb.Error as e:
        raise CatalogError(f"--where is not one SQL expression: {_first_line(e)}") from None
    return _run(table, lambda con: con.table("clips").filter(condition))


# What an analyst's SQL may do: read the registered index table and nothing else. DuckDB's own
# settings shut every other door (files, network, ATTACH, COPY, EXPORT, extensions, Python
# objects found by name), and the locked configuration keeps a query from opening them again
# ("Securing DuckDB" in DuckDB's operations manual; README, "What `mana sql` and `--where` may
# do"). With external access off DuckDB still lets a query read its temporary directory (by
# default ./.tmp under the working directory), so there is none: nothing spills to disk, and a
# query beyond the memory limit fails instead. The local file system is disabled outright too,
# so no table function that forgets the external-access check can reach a file.
_SANDBOX = {
    "disabled_filesystems": "LocalFileSystem",
    "enable_external_access": False,
    "autoload_known_extensions": False,
    "autoinstall_known_extensions": False,
    "allow_community_extensions": False,
    "python_enable_replacements": False,
    "enable_progress_bar": False,  # a long query would draw one over stderr, pipe or not
    "lock_configuration": True,
}


def _first_line(e: Exception) -> str:
    text = str(e).strip()
    return text.splitlines()[0] if text else type(e).__name__


MEMORY_ENV = "MANA_SQL_MEMORY_LIMIT"
MEMORY_DEFAULT = "2GB"
_SIZE = re.compile(r"(\d+(?:\.\d+)?)\s*([KMGT]i?B|B)", re.IGNORECASE)


def memory_limit() -> str:
    """The memory a query may use: ``$MANA_SQL_MEMORY_LIMIT`` (``512MB``, ``2GB``, ``1.5GiB``)
    or 2GB. A value that is not such a size is a CatalogError naming the variable."""
    text = os.environ.get(MEMORY_ENV, "").strip() or MEMORY_DEFAULT
    m = _SIZE.fullmatch(text)
    if m is None or float(m.group(1)) <= 0:
        raise CatalogError(f"{MEMORY_ENV}={shown(text)} is not a size such as 512MB or 2GB")
    return f"{m.group(1)}{m.group(2)}"


def _connect():
    """A new in-memory DuckDB in the sandbox: no temporary directory (so nothing of the disk is
    readable, and nothing spills), ``memory_limit()``, then ``_SANDBOX``, locked last."""
    import duckdb

    con = duckdb.connect(config={"temp_directory": "", "memory_limit": memory_limit()})
    try:
        for name, value in _SANDBOX.items():  # in order: the lock last
            con.execute(f"SET {name} = ?", [value])
    except BaseException:
        con.close()
        raise
    return con


# Integer types wider than 64 bits: DuckDB's DataFrame makes them float64, losing digits.
_WIDE_INTS = ("HUGEINT", "UHUGEINT")


def _frame(rel) -> pd.DataFrame:
    """A relation as a DataFrame, its HUGEINT and UHUGEINT columns as exact Python ints (they
    travel as text, picked by position: names may repeat; the frame's names are DuckDB's own
    unique ones, ``b``, ``b_1``, as for any query)."""
    kinds = [str(t) for t in rel.types]
    if not any(k in _WIDE_INTS for k in kinds):
        return rel.df()
    import pandas as pd

    def text(i: int, name: str) -> str:
        quoted = '"' + name.replace('"', '""') + '"'
        return f"#{i + 1}::VARCHAR AS {quoted}"

    names = rel.columns
    columns = [text(i, names[i]) if k in _WIDE_INTS else f"#{i + 1}" for i, k in enumerate(kinds)]
    df = rel.project(", ".join(columns)).df()
    for i, k in enumerate(kinds):
        if k in _WIDE_INTS:
            df.isetitem(i, pd.Series([None if pd.isna(v) else int(v) for v in df.iloc[:, i]], dtype=object))
    return df


def _run(table: pa.Table, make, derivations: pa.Table | None = None) -> pd.DataFrame:
    """``make(con)`` (a relation) on a sandboxed in-memory DuckDB holding only ``table`` as
    ``clips`` (and ``derivations``, if given), as a DataFrame (``_frame``)."""
    import duckdb

    con = _connect()
    try:
        con.register("clips", table)
        if derivations is not None:
            con.register("derivations", derivations)
        return _frame(make(con))
    except duckdb.OutOfMemoryException:
        raise CatalogError(
            f"SQL: the query needs more than {MEMORY_ENV}={memory_limit()} of memory "
            "(narrow it, or raise the limit)"
        ) from None
    except duckdb.Error as e:
        raise CatalogError(f"SQL error: {_first_line(e)}") from None
    finally:
        con.close()


def _one_query(statement: str):
    """The one read-only query in ``statement`` (a ``duckdb.Statement``), or a CatalogError.

    Only queries pass: SELECT, WITH … SELECT, FROM …, VALUES, DESCRIBE, SUMMARIZE, SHOW (DuckDB
    parses all of them as SELECT). Anything else (COPY, ATTACH, INSTALL, LOAD, EXPORT, SET,
    PRAGMA, CREATE, INSERT, EXPLAIN, …) and more than one statement are refused before anything
    runs.
    """
    import duckdb

    try:
        parsed = duckdb.extract_statements(statement)
    except duckdb.Error as e:
        raise CatalogError(f"SQL error: {_first_line(e)}") from None
    if len(parsed) != 1:
        raise CatalogError(f"SQL: give exactly one statement, not {len(parsed)}")
    kind = parsed[0].type
    if kind != duckdb.StatementType.SELECT:
        raise CatalogError(f"SQL: only a query (SELECT, WITH … SELECT, DESCRIBE, SUMMARIZE) may run, not {kind.name}")
    return parsed[0]


def sql(catalog: Catalog, statement: str) -> pd.DataFrame:
    """Run one read-only query over the index with DuckDB: ``clips`` is ``Catalog.clips()``
    (tags: a list column; ``recipes``: every recipe that made the clip), ``derivations`` the
    derivation records (catalog/README.md, "Derivation records"). The query sees those tables
    and nothing else: see ``_SANDBOX``."""
    parsed = _one_query(statement)
    return _run(catalog.clips(), lambda con: con.sql(parsed), catalog.derivations())


def lineage(catalog: Catalog, clip_id: str) -> dict:
    """The clip and, recursively, its parents: ``{"clip_id", "name", "kind", "recipe", "role",
    "source", "parents": [...], "also_derived": [...]}``. Parents missing from the catalog are
    marked ``"missing": True``. ``also_derived``: the clip's derivation records, each
    ``{"recipe", "derivation_key", "flow_run_id", "flow_run_name", "created_at", "parents"}``
    — the same B' made again by another recipe or run, with its own parents. The clip's own
    node also has ``tag_history``: its tag edits, oldest first (``tagedits.history``). A
    derived clip's node has ``example_pairs``, from its provenance: each pair's number, A and
    A' (ids and names) and ``weight`` in its fit, heaviest first; its A and A' parents carry
    their pair's ``weight`` too."""
    ids = catalog.ids()
    later: dict[str, list[dict]] = {}
    for r in catalog.derivations().to_pylist():
        later.setdefault(r["clip_id"], []).append(r)

    def parents(rows: list[dict] | None, depth: int, weights: dict[int, float] | None = None) -> list[dict]:
        if depth >= 64:  # content ids cannot form cycles; the bound is only a guard
            return []
        out = []
        for p in rows or []:
            n = {**node(p["clip_id"], p["role"], depth + 1), "pair": p["pair"]}
            if weights and p["role"] in ("a", "a_prime") and p["pair"] in weights:
                n["weight"] = weights[p["pair"]]
            out.append(n)
        return out

    def node(cid: str, role: str | None, depth: int) -> dict:
        if cid not in ids:
            return {"clip_id": cid, "role": role, "missing": True, "parents": []}
        row = catalog.row(cid)
        pairs = _example_pairs(catalog, cid) if row["kind"] == "derived" else []
        weights = {p["pair"]: p["weight"] for p in pairs if "weight" in p}
        out = {
            "clip_id": cid,
            "name": row["name"],
            "role": role,
            "kind": row["kind"],
            "recipe": row["recipe"],
            "source": row["source"],
            "parents": parents(row["parents"], depth, weights),
            **({"example_pairs": pairs} if pairs else {}),
            "also_derived": [
                {
                    **{k: r[k] for k in ("recipe", "derivation_key", "flow_run_id", "flow_run_name")},
                    "created_at": r["created_at"].isoformat(),
                    "parents": parents(r["parents"], depth),
                }
                for r in later.get(cid, [])
            ],
        }
        return out

    from .tagedits import history

    cid = catalog.resolve(clip_id)
    return {**node(cid, None, 0), "tag_history": history(catalog.tag_edits(), cid)}


def _example_pairs(catalog: Catalog, clip_id: str) -> list[dict]:
    """A derived clip's example pairs with their weights, as its provenance holds them
    (``DerivedClip.example_pairs``); empty for a clip made before they were kept, or whose
    provenance cannot be read (``mana fsck`` names a damaged shard). The provenance is a file's
    content: only well-formed entries are taken."""
    try:
        prov = catalog.provenance(clip_id) or {}
    except CatalogError:
        return []
    raw = prov.get("example_pairs") if isinstance(prov, dict) else None
    out = []
    for p in raw if isinstance(raw, list) else []:
        if not (isinstance(p, dict) and isinstance(p.get("pair"), int) and not isinstance(p.get("pair"), bool)):
            continue
        entry = {k: p[k] for k in ("a", "a_prime", "a_name", "a_prime_name") if isinstance(p.get(k), str)}
        w = p.get("weight")
        if isinstance(w, int | float) and not isinstance(w, bool) and math.isfinite(w):
            entry["weight"] = float(w)
        out.append({"pair": p["pair"], **entry})
    return out
