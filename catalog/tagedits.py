"""Tag-edit records: tags added to and removed from clips after their rows were committed.

Rows are never rewritten, so `mana tag` records each edit — a clip id and digest, the tags
added and removed, who and what made it (``user``, ``via``, an optional ``note``) and when —
in ``tag_edits/tag_edits-<batch>.parquet``, committed like the other record kinds
(catalog/records.py: an empty index part's rename commits the file whose SHA-256 its shard
holds as ``tag_edits_sha256``). The clip view (``Catalog.clips``) applies a clip's edits in
the order they were made (``created_at``): a removal drops the tag wherever it came from (the
row, a derivation record, an earlier edit); an addition appends it once. The clip's data and
id never change.
"""

from __future__ import annotations

import getpass
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from .creation import utc_now
from .errors import CatalogError
from .records import RecordFiles, clip_problems
from .schema import TAG_EDIT_SCHEMA

if TYPE_CHECKING:
    from .store import Catalog

FOLDER = "tag_edits"
DIGEST_ATTR = "tag_edits_sha256"
MAX_NOTE = 1000  # characters of a --note


class TagEditFiles(RecordFiles):
    """The tag-edit record files of a catalog (``CAT/tag_edits/``)."""

    def __init__(self, root: Path):
        super().__init__(root, FOLDER, DIGEST_ATTR, TAG_EDIT_SCHEMA, "a tag-edit record file")


def current_user() -> str:
    """Who edits: ``$USER``, else ``$LOGNAME``, else the login name, else "unknown"."""
    for name in ("USER", "LOGNAME"):
        if os.environ.get(name):
            return os.environ[name]
    try:
        return getpass.getuser()
    except (OSError, KeyError):
        return "unknown"


def make_edits(
    catalog: Catalog,
    clip_ids: Iterable[str],
    add: Sequence[str] = (),
    remove: Sequence[str] = (),
    note: str | None = None,
    via: str = "mana tag",
) -> list[dict]:
    """One tag-edit record per clip (ids or unique prefixes, each once), its tags checked as
    ingest checks them (``check_tag``). Raises CatalogError (one line) for a bad tag, a tag both
    added and removed, an unknown clip, or no tag to add or remove."""
    from .ingest import check_tag  # ingest imports the store, which imports this module

    add = list(dict.fromkeys(check_tag(t) for t in add))
    remove = list(dict.fromkeys(check_tag(t) for t in remove))
    if not add and not remove:
        raise CatalogError("nothing to do: give --add KEY:VALUE or --remove KEY:VALUE")
    both = set(add) & set(remove)
    if both:
        raise CatalogError(f"tag {sorted(both)[0]!r} is both added and removed")
    if note is not None and (len(note) > MAX_NOTE or "\n" in note or "\r" in note):
        raise CatalogError(f"--note must be one line of at most {MAX_NOTE} characters")
    ids = list(dict.fromkeys(catalog.resolve(c) for c in clip_ids))
    digests = dict(zip(*catalog.table().select(["clip_id", "digest"]).to_pydict().values(), strict=True))
    now, user = utc_now(), current_user()
    return [
        {"clip_id": c, "digest": digests[c], "added": add, "removed": remove, "user": user, "via": via,
         "note": note, "created_at": now}
        for c in ids
    ]  # fmt: skip


def commit_edits(catalog: Catalog, records: list[dict]) -> None:
    """Commit tag-edit records in one batch (a shard of no clips, an index part of no rows)."""
    if records:
        catalog.commit([], extra=[(catalog.tag_edit_files, records)])


def in_order(records: pa.Table) -> pa.Table:
    """Records in the order they were made (``created_at``; commits are serial), file order
    breaking ties."""
    if records.num_rows < 2:
        return records
    order = np.argsort(records.column("created_at").cast(pa.int64()).to_numpy(), kind="stable")
    return records.take(pa.array(order))


def check_records(index: pa.Table, records: pa.Table, folder: str = FOLDER) -> tuple[np.ndarray, list[tuple[str, str]]]:
    """Which records belong (a mask), and (its file, a line) for each that does not: it names
    a clip the index does not hold or holds with another digest, or a tag that is not
    KEY:VALUE. ``folder``: the kind's folder, to name the file."""
    n = records.num_rows
    ok = np.ones(n, dtype=bool)
    if not n:
        return ok, []
    clips = clip_problems(index, records)
    tags = _tag_columns(records)
    why = []
    for i, r in enumerate(records.select(["clip_id", "batch"]).to_pylist()):
        where = f"{folder}/{folder}-{r['batch']}.parquet"
        bad = [t for t in tags[i] if not _is_tag(t)]
        if clips[i] is not None:
            problem = clips[i]
        elif bad:
            problem = f"{r['clip_id']}: tag {bad[0][:80]!r} is not KEY:VALUE"
        else:
            continue
        ok[i] = False
        why.append((where, f"{where}: record {problem}"))
    return ok, why


def _tag_columns(records: pa.Table) -> list[list[str]]:
    if "added" in records.column_names:
        return [a + r for a, r in zip(records.column("added").to_pylist(), records.column("removed").to_pylist(),
                                      strict=True)]  # fmt: skip
    return [[t] for t in records.column("tag").to_pylist()]


def _is_tag(tag: str) -> bool:
    from .ingest import check_tag

    try:
        check_tag(tag)
    except CatalogError:
        return False
    return True


def applied(table: pa.Table, records: pa.Table) -> pa.Table:
    """The clips table with each edited clip's ``tags`` after its edits, in order
    (``records`` must belong: ``check_records``)."""
    if not records.num_rows:
        return table
    records = in_order(records)
    ids = table.column("clip_id")
    rows = pc.index_in(records.column("clip_id"), value_set=ids).to_numpy(zero_copy_only=False)
    edited = np.unique(rows)
    tags_col = table.column("tags").combine_chunks()
    tags = dict(zip(edited.tolist(), tags_col.take(pa.array(edited)).to_pylist(), strict=True))
    for row, add, remove in zip(rows.tolist(), records.column("added").to_pylist(),
                                records.column("removed").to_pylist(), strict=True):  # fmt: skip
        gone = set(remove)
        kept = [t for t in tags[row] if t not in gone]
        tags[row] = kept + [t for t in add if t not in kept]
    new = pa.array([tags[r] for r in edited.tolist()], type=tags_col.type)
    where = np.arange(table.num_rows)
    where[edited] = table.num_rows + np.arange(len(edited))
    merged = pa.concat_arrays([tags_col, new]).take(pa.array(where))
    i = table.schema.get_field_index("tags")
    return table.set_column(i, table.schema.field("tags"), merged)


def history(records: pa.Table, clip_id: str) -> list[dict]:
    """A clip's tag edits, oldest first: ``added``, ``removed``, ``user``, ``via``, ``note``,
    ``created_at`` (ISO text), ``batch``."""
    mine = in_order(records.filter(pc.equal(records.column("clip_id"), clip_id)))
    out = []
    for r in mine.to_pylist():
        out.append({k: r[k] for k in ("added", "removed", "user", "via", "note", "batch")}
                   | {"created_at": r["created_at"].isoformat()})  # fmt: skip
    return out


def describe_edit(e: dict) -> str:
    """One line for an edit: "+a -b by USER (via) at TIME: note"."""
    change = " ".join([*(f"+{t}" for t in e["added"]), *(f"-{t}" for t in e["removed"])])
    note = f": {e['note']}" if e.get("note") else ""
    return f"{change} by {e['user']} ({e['via']}) at {e['created_at'][:19]}{note}"
