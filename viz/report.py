"""One self-contained HTML file: the recipe, the example pairs, a sortable table of targets, and
an in-page 3D player showing B and B' of the selected target.

Nothing is fetched: the CSS, the JavaScript and the motion data are all inline, so the file
can be mailed, archived or opened from a catalog folder as it is.

Why it opens fast with a thousand targets: the page holds the table as one JSON array, and
each clip's positions as its own ``<script type="application/x-mana-clip">`` block, which the
browser's HTML parser skips over as plain text and the JavaScript engine never parses. Only
the selected target's two blocks are decoded, when it is shown (one shared player canvas).
Each clip is kept at no more than ``max_fps`` frames per second, positions relative to the
root's first ground position are quantised (about 0.1 cm for a human-size skeleton in cm:
1/1500 of the body height) to int16, differenced frame to frame, deflated, and base64-coded;
the browser reverses that with its built-in ``DecompressionStream``.
"""

from __future__ import annotations

import base64
import html
import json
import math
import os
import shutil
import zlib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from engine.motion import Motion

from ._figure import SIDE_COLOURS, Camera, Stick, VizError, forward_direction, forward_of_points
from ._report_assets import CSS, JS

RESERVED = ("b", "b_prime")


@dataclass(frozen=True, eq=False)
class PlayerClip:
    """Precomputed positions for the player, when there is no Motion at hand.

    Attributes
    ----------
    positions : ndarray, (frames, points, 3)
        World positions, Y up.
    parents : ndarray of int, (points,)
        Parent of each point, -1 for the root.
    fps : float
    name : str
    sides : ndarray of int, (points,), optional
        0 centre, 1 left, 2 right (colours); all centre if None.
    root : int
        The point the camera follows.
    """

    positions: np.ndarray
    parents: np.ndarray
    fps: float
    name: str = ""
    sides: np.ndarray | None = None
    root: int = 0

    @classmethod
    def from_motion(cls, motion: Motion) -> PlayerClip:
        """The drawable points of a Motion (the travelling root and below, see ``Stick``)."""
        s = Stick.of(motion)
        return cls(s.points, s.parents, motion.fps, motion.name, s.sides, s.root)


def _as_clip(x: Motion | PlayerClip | None) -> PlayerClip | None:
    if x is None or isinstance(x, PlayerClip):
        return x
    if isinstance(x, Motion):
        return PlayerClip.from_motion(x)
    raise VizError(f"report: a target's 'b' / 'b_prime' must be a Motion or a PlayerClip, not {type(x).__name__}")


def encode_clip(clip: PlayerClip, clip_id: str, max_fps: float = 15.0, yaw: float | None = None) -> tuple[dict, str]:
    """The player's metadata for a clip and its data block (base64 of deflated int16 deltas).

    Parameters
    ----------
    clip : PlayerClip
    clip_id : str
        The id of the ``<script>`` block that will hold the data.
    max_fps : float
        Keep every k-th frame, k the smallest step that brings the rate to at most this.
    yaw : float, optional
        Starting camera yaw (radians about +Y); the clip's own three-quarter view if None.

    Returns
    -------
    meta : dict
        JSON-ready; the JavaScript player reads ``frames``, ``points``, ``fps``, ``quantum``,
        ``origin``, ``height``, ``floor``, ``root``, ``yaw`` …
    data : str
        Base64 text of ``zlib.compress`` of little-endian int16, frame-major (frames, points, 3),
        frame 0 as values and every later frame as the difference from the one before.
    """
    step = _step(clip.fps, max_fps)
    p = np.asarray(clip.positions, dtype=np.float64)[::step]
    if p.ndim != 3 or p.shape[-1] != 3 or p.shape[0] < 1:
        raise VizError(f"report: positions of {clip.name or 'a clip'} must be (frames, points, 3), not {p.shape}")
    vertical = p[..., 1]
    height = float(np.mean(vertical.max(axis=1) - vertical.min(axis=1))) or 1.0
    floor = float(np.median(vertical.min(axis=1)))
    origin = np.array([p[0, clip.root, 0], 0.0, p[0, clip.root, 2]])
    rel = p - origin
    quantum = max(height / 1500.0, float(np.abs(rel).max()) / 32000.0)
    q = np.round(rel / quantum).astype(np.int32)
    d = np.diff(q, axis=0, prepend=np.zeros_like(q[:1]))
    raw = (d & 0xFFFF).astype("<u2").tobytes()
    # Level 1: a third of level 6's time on these deltas for a block 4% larger (measured on
    # the bench clips); an enrich worker encodes two clips per target.
    data = base64.b64encode(zlib.compress(raw, 1)).decode("ascii")
    if yaw is None:
        yaw = _yaw_of(forward_of_points(clip.positions, clip.root, height))
    meta = {
        "id": clip_id,
        "name": clip.name,
        "frames": int(p.shape[0]),
        "points": int(p.shape[1]),
        "fps": clip.fps / step,
        "step": step,
        "source_frames": int(np.asarray(clip.positions).shape[0]),
        "source_fps": float(clip.fps),
        "quantum": quantum,
        "origin": [round(float(x), 4) for x in origin],
        "height": round(height, 4),
        "floor": round(floor, 4),
        "root": int(clip.root),
        "yaw": round(yaw, 4),
    }
    return meta, data


def _yaw_of(forward: np.ndarray) -> float:
    """The player's camera yaw (radians about +Y) for the previews' three-quarter view."""
    v = Camera.three_quarter(forward).toward_viewer
    return float(np.arctan2(v[0], v[2]))


def _cell(v: Any) -> Any:
    """A table cell: JSON scalars as they are, NumPy scalars unwrapped, anything else as JSON text."""
    if isinstance(v, np.generic):
        v = v.item()
    if v is None or isinstance(v, (bool, int, str)):
        return v
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    return json.dumps(v, default=str, separators=(",", ":"))


def _script_json(obj: Any) -> str:
    # "<" escaped so that no "</script>" or "<!--" can end the block early; still valid JSON.
    return json.dumps(obj, separators=(",", ":"), default=str).replace("<", "\\u003c")


def _kv_rows(d: dict) -> str:
    out = []
    for k, v in d.items():
        text = v if isinstance(v, str) else json.dumps(v, default=str)
        out.append(f"<tr><td>{html.escape(str(k))}</td><td><code>{html.escape(text)}</code></td></tr>")
    return "\n".join(out)


def _step(fps: float, max_fps: float) -> int:
    # BVH frame times are rounded (0.0083333 s): 120.0005 fps over 15 is a step of 8, not 9.
    return max(1, math.ceil(fps / max_fps - 1e-3))


@dataclass(frozen=True)
class EncodedClip:
    """A clip ready for the page: the player's metadata, the data block's text, and its
    stick figure's topology (shared between clips in the page)."""

    meta: dict
    data: str
    parents: tuple[int, ...]
    sides: tuple[int, ...]


def encode_target(
    b: Motion | PlayerClip | None, b_prime: Motion | PlayerClip | None, max_fps: float = 15.0
) -> dict[str, EncodedClip | None]:
    """A target's B and B' encoded for the player, ``{"b": ..., "bp": ...}`` (None where absent).

    Plain data, so it can be computed where B and B' are in memory (an enrich worker, whose
    Motions already hold their forward kinematics) and shipped to the report's writer. B'
    starts from B's camera, so both views turn together.
    """
    out: dict[str, EncodedClip | None] = {"b": None, "bp": None}
    for role, src in (("b", b), ("bp", b_prime)):
        if src is None:
            continue
        yaw = out["b"].meta["yaw"] if role == "bp" and out["b"] is not None else None
        if role == "bp" and src is b and out["b"] is not None:
            out["bp"] = out["b"]
            continue
        meta, data, clip = _encode_source(src, max_fps, yaw)
        sides = clip.sides if clip.sides is not None else np.zeros(len(clip.parents), dtype=np.int64)
        out[role] = EncodedClip(meta, data, tuple(int(x) for x in clip.parents), tuple(int(x) for x in sides))
    return out


def _encode_source(src: Motion | PlayerClip, max_fps: float, yaw: float | None) -> tuple[dict, str, PlayerClip]:
    """Encode one clip. A Motion whose kinematics are already computed (memoised) is encoded
    from them; otherwise it is cut to the player's frame rate first, so that forward
    kinematics is not computed for frames the player drops."""
    if not isinstance(src, Motion):
        clip = _as_clip(src)
        meta, data = encode_clip(clip, "", max_fps, yaw)
        return meta, data, clip
    step = _step(src.fps, max_fps)
    cut = step > 1 and not src.has_derived("world")
    m = Motion(src.skeleton, src.channels[::step], src.frame_time * step, src.name) if cut else src
    clip = PlayerClip.from_motion(m)
    meta, data = encode_clip(clip, "", max_fps, _yaw_of(forward_direction(m)) if yaw is None else yaw)
    if cut:  # encode_clip saw the cut clip: describe the captured one
        meta |= {"fps": src.fps / step, "step": step, "source_frames": src.n_frames, "source_fps": float(src.fps)}
    return meta, data, clip


class ReportWriter:
    """Writes the HTML report one target at a time, so that memory stays that of one target's
    clips whatever the number of targets: each clip's data block goes to a temporary file at
    once, and only the table rows and the players' small metadata are kept. ``close`` writes
    the page (header, blocks, metadata, script) and renames it into place.

    Parameters are those of ``write_report``; use as a context manager or call ``close``.
    """

    def __init__(
        self,
        path: str | Path,
        title: str,
        recipe: dict,
        examples: Sequence[tuple[str, str]],
        *,
        max_fps: float = 15.0,
        canvas_px: tuple[int, int] = (1100, 430),
    ):
        self.path = Path(path)
        self.title, self.recipe, self.examples = title, recipe, list(examples)
        self.max_fps, self.canvas_px = max_fps, canvas_px
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._blocks_path = self.path.with_name(f".{self.path.name}.blocks.tmp")
        self._blocks = open(self._blocks_path, "w", encoding="utf-8")
        self._targets: list[dict] = []
        self._players: list[dict] = []
        self._skeletons: list[dict] = []
        self._skeleton_index: dict[tuple, int] = {}

    def add(self, target: dict, encoded: dict[str, EncodedClip | None] | None = None) -> None:
        """One target: ``"b"`` and ``"b_prime"`` Motions or PlayerClips (or None), every other
        key a table column (see ``write_report``). ``encoded``: the clips already encoded by
        ``encode_target`` (where B and B' were computed), instead of ``"b"`` and ``"b_prime"``."""
        if encoded is None:
            encoded = encode_target(target.get("b"), target.get("b_prime"), self.max_fps)
        i = len(self._players)
        entry: dict[str, Any] = {"title": str(target.get("title") or target.get("target") or f"target {i + 1}")}
        for role in ("b", "bp"):
            clip = encoded.get(role)
            if clip is None:
                entry[role] = None
                continue
            sk_key = (clip.parents, clip.sides)
            if sk_key not in self._skeleton_index:
                self._skeleton_index[sk_key] = len(self._skeletons)
                self._skeletons.append({"parents": list(clip.parents), "sides": list(clip.sides)})
            cid = f"c{i}{role}"
            entry[role] = {**clip.meta, "id": cid, "skeleton": self._skeleton_index[sk_key]}
            self._blocks.write(f'<script type="application/x-mana-clip" id="{cid}">{clip.data}</script>\n')
        self._players.append(entry)
        self._targets.append({k: v for k, v in target.items() if k not in RESERVED})

    def close(self) -> Path:
        self._blocks.close()
        columns: list[str] = []
        for t in self._targets:
            for k in t:
                if k not in columns:
                    columns.append(k)
        page_meta = {
            "columns": columns,
            "rows": [[_cell(t.get(k)) for k in columns] for t in self._targets],
            "targets": self._players,
            "skeletons": self._skeletons,
            "colours": list(SIDE_COLOURS),
        }
        # The inputs' verdicts (an example pair left out as unfit) go above the table too: a
        # curator reading the page should not have to find them in a column.
        verdicts: dict[str, int] = {}
        for t in self._targets:
            if t.get("verdict"):
                verdicts[str(t["verdict"])] = verdicts.get(str(t["verdict"]), 0) + 1
        head, tail = _page(self.title, self.recipe, self.examples, len(self._players), self.canvas_px, verdicts)
        tmp = self.path.with_name(f".{self.path.name}.tmp")
        try:
            with open(tmp, "w", encoding="utf-8") as out, open(self._blocks_path, encoding="utf-8") as blocks:
                out.write(head)
                shutil.copyfileobj(blocks, out, 1 << 20)
                # The metadata after the blocks: the script below runs once the page is parsed.
                out.write(f'<script type="application/json" id="mana-meta">{_script_json(page_meta)}</script>\n')
                out.write(tail)
            os.replace(tmp, self.path)
        finally:
            tmp.unlink(missing_ok=True)
            self._blocks_path.unlink(missing_ok=True)
        return self.path

    def abort(self) -> None:
        self._blocks.close()
        self._blocks_path.unlink(missing_ok=True)

    def __enter__(self) -> ReportWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def write_report(
    path: str | Path,
    title: str,
    recipe: dict,
    examples: Sequence[tuple[str, str]],
    targets: Iterable[dict],
    *,
    max_fps: float = 15.0,
    canvas_px: tuple[int, int] = (1100, 430),
) -> Path:
    """Write the HTML report.

    Parameters
    ----------
    path : path of the .html file
    title : str
    recipe : dict
        Shown as a key/value table and as JSON.
    examples : sequence of (label_a, label_a_prime)
        The example pair(s).
    targets : iterable of dict
        One per target, consumed one at a time (a generator keeps memory to one target's
        clips). ``"b"`` and ``"b_prime"`` are Motions or PlayerClips (``"b_prime"`` may be
        None, e.g. for a failed target); every other key is a table column, in the order keys
        first appear (JSON scalars as they are, other values as JSON text). ``"title"``, if
        present, is the player's heading for that target.
    max_fps : float
        Frame rate cap of the embedded clips.
    canvas_px : (width, height)
        The player canvas, in CSS pixels at its natural size.

    Returns
    -------
    Path
    """
    with ReportWriter(path, title, recipe, examples, max_fps=max_fps, canvas_px=canvas_px) as w:
        for t in targets:
            w.add(t)
    return w.path


def _page(
    title: str,
    recipe: dict,
    examples: Sequence[tuple[str, str]],
    n_targets: int,
    canvas_px: tuple[int, int],
    verdicts: dict[str, int] | None = None,
) -> tuple[str, str]:
    """The page before the clips' data blocks, and after them. ``verdicts``: each distinct
    verdict of the targets (an unfit input) and how many targets it concerns."""
    shown = list((verdicts or {}).items())
    warnings_html = "\n".join(
        f'<p class="warn" style="color:#a40">&#9888; {n} target(s): {html.escape(v)}</p>' for v, n in shown[:5]
    )
    if len(shown) > 5:
        more = f"and {len(shown) - 5} more verdicts: see the table"
        warnings_html += f'\n<p class="warn" style="color:#a40">&#9888; {more}</p>'
    examples_html = "\n".join(
        f"<li><b>A</b> {html.escape(str(a))} &nbsp;:&nbsp; <b>A&prime;</b> {html.escape(str(ap))}</li>"
        for a, ap in examples
    )
    when = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    w, h = canvas_px
    head = f"""<!doctype html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{html.escape(title)}</title>
<style>{CSS}</style>
</head>
<body>
<header>
<h1>{html.escape(title)}</h1>
<p class="sub">{n_targets} target(s) · written {when} · self-contained: opens offline</p>
</header>
<section id="recipe">
<h2>Recipe</h2>
<table class="kv">
{_kv_rows(recipe)}
</table>
<details><summary>recipe as JSON</summary><pre>{html.escape(json.dumps(recipe, indent=2, default=str))}</pre></details>
<h2>Example pair{"s" if len(examples) != 1 else ""}</h2>
<ul class="examples">
{examples_html}
</ul>
{warnings_html}
</section>
<section id="player">
<div class="controls"><span id="ptitle"></span>
<span class="hint">drag to orbit · wheel to zoom · click a row below to show it</span></div>
<canvas id="view" width="{w}" height="{h}"></canvas>
<div class="controls">
<button id="play" type="button">Play</button>
<input id="scrub" type="range" min="0" max="1000" value="0" aria-label="time">
<span id="clock"></span>
<label><input id="realtime" type="checkbox"> real time (else matched normalised time)</label>
<button id="resetview" type="button">reset view</button>
</div>
</section>
<section>
<h2>Targets ({n_targets})</h2>
<div class="tablewrap"><table id="targets"><thead></thead><tbody></tbody></table></div>
</section>
"""
    tail = f"""<script>{JS}</script>
</body>
</html>
"""
    return head, tail
