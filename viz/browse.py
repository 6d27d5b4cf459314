"""``mana browse``: one folder that shows a catalog (or a selection of it) in a browser, offline
from ``file://``: ``index.html`` and ``clips/pNNNNN.js``.

Why it opens fast with 100,000 clips: the page holds the index as columnar arrays (one JSON
array per column, categories and tags as codes into a vocabulary), and the script renders only
the visible page of rows; filters run over the arrays. The clips' positions are not in the
page: each file of ``clips/`` holds the player blocks of ``clips_per_file`` consecutive rows,
and is loaded (a ``<script src>``, since Chromium refuses ``fetch`` of local files) only
when one of its rows is opened. The blocks are the report's (``viz.report.encode_player``), and
the page draws them with the report's player (``_player_assets``).

Built from a pyarrow table with the columns of ``Catalog.clips()`` (``browse_index``), so a
synthetic table goes through the same code as a catalog's.
"""

from __future__ import annotations

import html
import math
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from catalog.files import atomic_output, check_output
from engine.motion import Motion

from ._browse_assets import BROWSE_CSS, BROWSE_JS
from ._figure import SIDE_COLOURS
from ._player_assets import PLAYER_JS
from ._report_css import CSS
from .report import _script_json, encode_player

PAGE_ROWS = 100  # rows the table shows at a time
CLIPS_PER_FILE = 20  # clips per data file: a few hundred kB at the player's 15 fps
CLIP_FILE = "p{:05d}.js"
# Columns of the table, in this order where the index has them; then any other numeric column.
TEXT = ("name", "clip_id", "kind", "recipe")
CATEGORIES = ("kind", "recipe")  # few distinct values: sent as codes into a list of levels
FIRST_NUMBERS = ("frames", "fps", "duration", "fit_residual", "length_ratio", "foot_slide_after",
                 "cleanup_max_joint_change", "contacts", "foot_slide_before", "foot_slide_total_after",
                 "penetration_after", "foot_slide_own_before", "foot_slide_own_after")  # fmt: skip
NOT_SHOWN = ("joints", "channels", "frame_time")  # numeric but not what a reader filters on
# Numbers the table shows; the others are in the opened clip's panel and the range filter, so
# that the table fits a 1,280 px window.
TABLE_NUMBERS = FIRST_NUMBERS[:7]
LISTS = ("warnings", "tags", "suggested_tags")  # suggested_tags: always a column, empty if absent
LAST_TEXT = ("verdict",)
SIGNIFICANT = 6  # digits of a float kept in the page (the index keeps them all)


def _numbers(col: pa.ChunkedArray) -> list[float | int | None]:
    """A numeric column as JSON numbers, floats to ``SIGNIFICANT`` digits, NaN/inf as null."""
    values = col.to_pylist()
    if pa.types.is_integer(col.type):
        return values
    out = [None if v is None or not math.isfinite(v) else float(f"{v:.{SIGNIFICANT}g}") for v in values]
    # 30 rather than 30.0: JSON has one number type, and 100,000 rows of fps are 200 kB less.
    return [int(v) if v is not None and v.is_integer() and abs(v) < 2**53 else v for v in out]


def _category(col: pa.ChunkedArray) -> dict:
    enc = pc.dictionary_encode(col.combine_chunks().cast(pa.string()))
    codes = enc.indices.fill_null(-1).to_numpy(zero_copy_only=False)
    return {"type": "cat", "levels": enc.dictionary.to_pylist(), "codes": codes.tolist()}


def _list_column(col: pa.ChunkedArray | None, n: int) -> dict:
    """A list-of-strings column as ``offsets`` into ``codes``, codes into ``vocab`` (sorted):
    row i holds ``codes[offsets[i]:offsets[i + 1]]``. Null, absent or all empty: every row
    empty (``offsets`` None). Suggested tags ({tag, confidence}) are shown as "tag 0.92"."""
    if col is None:  # offsets null: every row empty
        return {"type": "list", "vocab": [], "offsets": None, "codes": []}
    arr = col.combine_chunks()
    if pa.types.is_struct(arr.type.value_type):  # suggested tags: {tag, confidence}, shown "tag 0.92"
        items = pc.list_flatten(arr)
        text = pc.binary_join_element_wise(
            items.field("tag"), pc.round(items.field("confidence"), 2).cast(pa.string()), " "
        )
        arr = pa.ListArray.from_arrays(arr.offsets, text, mask=arr.is_null())
    arr = arr.cast(pa.list_(pa.string())).fill_null(pa.scalar([], pa.list_(pa.string())))
    flat = pc.list_flatten(arr)
    if len(flat) == 0:  # every row empty: as an absent column, no offsets to send
        return {"type": "list", "vocab": [], "offsets": None, "codes": []}
    vocab = sorted(set(flat.to_pylist()))
    codes = pc.index_in(flat, value_set=pa.array(vocab, pa.string())).to_numpy(zero_copy_only=False)
    lengths = pc.list_value_length(arr).to_numpy(zero_copy_only=False)
    offsets = np.concatenate([[0], np.cumsum(lengths)])
    return {"type": "list", "vocab": vocab, "offsets": offsets.tolist(), "codes": codes.tolist()}


ROLES = ("a", "a_prime", "b")  # a parent's role, sent as its index here (a quarter of a page's bytes)


def _role_code(role: str) -> int | str:
    return ROLES.index(role) if role in ROLES else role


def _has_values(col: pa.ChunkedArray) -> bool:
    return col.null_count < len(col)


def _links(pairs: Iterable[Sequence[Any]], row_of: Mapping[str, int]) -> list[list]:
    """Each link's clip as its row in the page when it is there, else its id (shown unlinked)."""
    return [[row_of.get(str(p[0]), str(p[0])), *p[1:]] for p in pairs]


def browse_index(
    table: pa.Table,
    similar: Mapping[str, Sequence[tuple[str, float]]] | None = None,
    *,
    clips_per_file: int = CLIPS_PER_FILE,
    positions: bool = True,
) -> dict:
    """The page's data for ``table`` (columns of ``Catalog.clips()``; ``clip_id`` required):
    ``columns`` in table order (text, category, number and list columns), ``parents`` (each
    derived row's A, A', B as ``[row or id, role, pair]``, the role an index into ``roles``)
    and ``similar`` (``[row or id, distance]`` from ``similar``: clip id -> nearest clips). ``positions``: whether clip
    files are written (False: the player says so instead of loading them)."""
    n = table.num_rows
    names = table.column_names
    ids = [str(x) for x in table.column("clip_id").to_pylist()]
    row_of = {cid: i for i, cid in enumerate(ids)}
    columns: list[dict] = []
    for name in TEXT:
        if name not in names or (name != "clip_id" and not _has_values(table.column(name))):
            continue
        col = table.column(name)
        entry = _category(col) if name in CATEGORIES else {"type": "text", "values": col.cast(pa.string()).to_pylist()}
        columns.append({"name": name, **entry})
    numeric = [c for c in FIRST_NUMBERS if c in names]
    numeric += [f.name for f in table.schema if f.name not in numeric and f.name not in NOT_SHOWN
                and (pa.types.is_integer(f.type) or pa.types.is_floating(f.type))]  # fmt: skip
    for name in numeric:
        if _has_values(table.column(name)):
            entry = {"name": name, "type": "num", "values": _numbers(table.column(name))}
            columns.append(entry | ({} if name in TABLE_NUMBERS else {"table": False}))
    for name in LISTS:
        if name in names or name == "suggested_tags":
            columns.append({"name": name, **_list_column(table.column(name) if name in names else None, n)})
    for name in LAST_TEXT:
        if name in names and pc.any(pc.greater(pc.utf8_length(table.column(name)), 0)).as_py():
            columns.append({"name": name, "type": "text", "values": table.column(name).to_pylist()})
    parents: dict[str, list] = {}
    if "parents" in names:
        for i, ps in enumerate(table.column("parents").to_pylist()):
            if ps:
                links = ((p["clip_id"], _role_code(p["role"]), p["pair"]) for p in ps)
                parents[str(i)] = _links(links, row_of)
    near: dict[str, list] = {}
    for cid, got in (similar or {}).items():
        if cid in row_of and got:
            near[str(row_of[cid])] = _links(((c, round(float(d), 6)) for c, d in got), row_of)
    return {"n": n, "page_rows": PAGE_ROWS, "clips_per_file": clips_per_file, "positions": positions,
            "columns": columns, "parents": parents, "roles": list(ROLES), "similar": near,
            "colours": list(SIDE_COLOURS)}  # fmt: skip


def page_html(index: dict, title: str) -> str:
    """``index.html``: the report's stylesheet and player, the browser's own, and the index."""
    summary = f"{index['n']:,} clip{'' if index['n'] == 1 else 's'}"
    return f"""<!doctype html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{html.escape(title)}</title>
<style>{CSS}{BROWSE_CSS}</style>
</head>
<body>
<header><h1>{html.escape(title)}</h1>
<p class="sub" id="summaryline">{summary} · opens offline · clips load when their row is opened</p></header>
<section id="results">
<div class="controls" id="filters">
<label>tag <input id="tagfilter" type="search" list="tagvocab" size="24"
 placeholder="every tag, e.g. style:elderly"></label>
<datalist id="tagvocab"></datalist>
<label>name <input id="namefilter" type="search" size="16"></label>
<label><select id="rangecol" aria-label="column"></select></label>
<input id="rangemin" type="number" step="any" placeholder="min" aria-label="min">
<input id="rangemax" type="number" step="any" placeholder="max" aria-label="max">
<button id="clear" type="button">clear</button>
<span id="nshown" class="hint"></span>
<span class="pager"><button id="prev" type="button">&larr;</button><span id="pageno" class="hint"></span>
<button id="next" type="button">&rarr;</button></span>
</div>
<div class="tablewrap"><table id="targets"><thead></thead><tbody></tbody></table></div>
</section>
<section id="clip" class="cols">
<div id="detail"><p class="hint">open a row to see the clip, its lineage and its neighbours</p></div>
<div id="player">
<div id="caps"></div>
<canvas id="view" width="640" height="360"></canvas>
<div class="controls"><button id="play" type="button">Play</button>
<input id="scrub" type="range" min="0" max="1000" value="0" aria-label="time"><span id="clock"></span></div>
</div>
</section>
<script type="application/json" id="mana-index">{_script_json(index)}</script>
<script>{PLAYER_JS}</script>
<script>{BROWSE_JS}</script>
</body>
</html>
"""


def clip_file(chunk: int, encoded: Mapping[int, Any]) -> str:
    """One data file: ``manaClips(chunk, {...})``, the rows' metadata and blocks by row number,
    with the stick figures' topology once per file."""
    skeletons: list[dict] = []
    seen: dict[tuple, int] = {}
    clips = {}
    for row, e in encoded.items():
        key = (e.parents, e.sides)
        if key not in seen:
            seen[key] = len(skeletons)
            skeletons.append({"parents": list(e.parents), "sides": list(e.sides)})
        clips[str(row)] = {**e.meta, "skeleton": seen[key], "data": e.data}
    return f"manaClips({chunk}, {_script_json({'skeletons': skeletons, 'clips': clips})});\n"


@dataclass(frozen=True)
class Browse:
    """What ``write_browse`` wrote: the page, how many clips, how many with positions."""

    index: Path
    clips: int
    with_positions: int
    files: int


def write_browse(
    out_dir: str | Path,
    table: pa.Table,
    read_motions: Callable[[list[str]], Iterable[Motion | Exception]] | None,
    *,
    similar: Mapping[str, Sequence[tuple[str, float]]] | None = None,
    title: str = "mana browse",
    clips_per_file: int = CLIPS_PER_FILE,
    max_fps: float = 15.0,
) -> Browse:
    """Write ``out_dir/index.html`` and, with ``read_motions`` (``Catalog.read_motions``), the
    clip files, one file's clips in memory at a time. A clip that cannot be read is left out
    of its file (its row says it has no positions). The page is written last, so it never
    names a file that is not there yet; clip files of an earlier, larger browse are removed.
    """
    out = check_output(out_dir, folder=True)
    clips_dir = out / "clips"
    ids = [str(x) for x in table.column("clip_id").to_pylist()]
    written, with_positions = set(), 0
    if read_motions is not None:
        for chunk, start in enumerate(range(0, len(ids), clips_per_file)):
            encoded = {}
            for row, m in enumerate(read_motions(ids[start : start + clips_per_file]), start):
                if isinstance(m, Motion) and m.n_frames > 0:
                    encoded[row] = encode_player(m, max_fps)
            with atomic_output(clips_dir / CLIP_FILE.format(chunk)) as f:
                f.write(clip_file(chunk, encoded))
            written.add(CLIP_FILE.format(chunk))
            with_positions += len(encoded)
    index = browse_index(table, similar, clips_per_file=clips_per_file, positions=read_motions is not None)
    with atomic_output(out / "index.html") as f:
        f.write(page_html(index, title))
    if clips_dir.is_dir():  # only the files this command names: anything else there is left alone
        for stale in clips_dir.iterdir():
            if re.fullmatch(r"p\d{5}\.js", stale.name) and stale.name not in written and stale.is_file():
                stale.unlink()
    return Browse(out / "index.html", len(ids), with_positions, len(written))


# Similar links cost a scan of the selection's clips per clip (bench/RESULTS.md, "Similar
# clips": ~20 ms per query at 100,000): beyond this many clips the page goes without them.
MAX_SIMILAR = 10_000


def catalog_neighbours(catalog, clip_ids: Sequence[str], k: int, by: str = "content") -> dict | None:
    """Each clip's ``k`` nearest clips as ``[(clip id, distance)]`` (``catalog.similar``: one
    ``Space`` per skeleton, built once), or None for more than ``MAX_SIMILAR`` clips."""
    from catalog.similar import Space

    if len(clip_ids) > MAX_SIMILAR:
        return None
    clips = catalog.clips()
    wanted = pa.array(list(clip_ids), pa.string())
    skeletons = clips.filter(pc.is_in(clips.column("clip_id"), value_set=wanted)).select(["clip_id", "skeleton_id"])
    spaces: dict[str, Space] = {}
    out: dict[str, list[tuple[str, float]]] = {}
    for cid, sid in zip(*(skeletons.column(c).to_pylist() for c in ("clip_id", "skeleton_id")), strict=True):
        space = spaces.get(sid) or spaces.setdefault(sid, Space.of(clips, sid))
        found = space.query(cid, k, by) if cid in space.ids else []
        out[cid] = [(n.clip_id, n.distance) for n in found]
    return out
