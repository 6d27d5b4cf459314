"""The run's report: one folder that opens offline from ``file://`` — a summary line and a
filterable, sortable table of targets with warnings on suspect numbers first, then a 3D player
showing A, A', B and B' of the selected target side by side on one timeline, the DOF curves of
the paper's Fig. 4 for a chosen channel, and the recipe's parameters, collapsed (the page
itself: ``_report_page``).

Nothing is fetched from a network: the CSS and JavaScript are inline, and the motion data is
in the folder::

    REPORT/index.html        the page: the table as one JSON array, the example pairs' clips
    REPORT/clips/00000.js    the clips of targets 0 .. TARGETS_PER_FILE - 1, and so on

Why it opens fast with 10,000 targets: the page holds only the table (rendered ``PAGE_ROWS``
rows at a time) and the examples; a target's B and B' are in its clip file, loaded — as a
``<script src>``, since Chromium refuses ``fetch`` of local files — when one of its targets is
shown, and only that target's clips are decoded. Each clip is kept at no more than
``max_fps`` frames per second, positions relative to the root's first ground position are
quantised (about 0.1 cm for a human-size skeleton in cm: 1/1500 of the body height) to int16,
differenced frame to frame, deflated, and base64-coded; the browser reverses that with its
built-in ``DecompressionStream``. The curves come from a compact block per clip: every BVH
channel resampled to ``CURVE_SAMPLES`` points of normalised time (``encode_curves``).

The example pairs A, A' are the same for every target, so they are in the page once, not per
target.
"""

from __future__ import annotations

import base64
import dataclasses
import json
import math
import os
import re
import shutil
import zlib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from catalog.files import (
    PathRefused,
    check_output,
    folder_target,
    open_nofollow,
    publish_folder,
    staged_folder,
    temp_path,
)
from engine import flags
from engine.flags import FIT_RESIDUAL_WARN, JOINT_CHANGE_WARN, LENGTH_RATIO_WARN
from engine.kinematics import vertical_extent
from engine.motion import GROUND, ROTATION_CHANNELS, UP, Motion, from_ground

from ._figure import SIDE_COLOURS, Camera, Stick, VizError, forward_direction, forward_of_points
from ._report_page import legend_of, page, state_of, status_counts

# A target's keys that are not table columns: its clips, the player's heading for it, and the
# example pair the player shows with it first (the one that counted most in its fit).
RESERVED = ("b", "b_prime", "title", "pair", "weights")

# Curves of Fig. 4 are drawn from this many points of each clip's normalised time.
CURVE_SAMPLES = 101
# Each channel is quantised to this many steps of its own range: under a pixel of the curve
# panel's 180-pixel plot (8 bits: the curve block is half the size of 12 bits' at 101 points).
CURVE_LEVELS = 255

# Where a number makes a result suspect: engine/flags.py, the one definition the catalog's
# ``warnings`` column and the runs' counts use too (the legend on the page states them).


def warnings_of(row: dict) -> list[str]:
    """One short line per number of a target's row that says its result is suspect
    (``engine.flags.warnings``)."""
    return [line for _, line in flags.warnings(row)]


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
    vertical = p[..., UP]
    height = vertical_extent(p) or 1.0
    floor = float(np.median(vertical.min(axis=1)))
    origin = from_ground(p[0, clip.root, GROUND])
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


@dataclass(frozen=True)
class EncodedCurves:
    """A clip's channels for the curve panel: ``channels`` names (``JOINT.CHANNEL``) and the
    data block's text, base64 of deflated [lo float32 (C,), hi float32 (C,), uint8 (C, S)]:
    each channel's steps of ``(hi - lo) / CURVE_LEVELS`` above lo, as differences modulo 256
    along its S = ``samples`` points (the first from 0)."""

    channels: tuple[str, ...]
    samples: int
    data: str


def encode_curves(motion: Motion, samples: int = CURVE_SAMPLES) -> EncodedCurves:
    """Every BVH channel of ``motion`` (as ``engine.motion.channel_curve`` gives it: rotations
    unwrapped, degrees; positions in skeleton units) at ``samples`` evenly spaced points of
    normalised time,
    frame 0 to the last (linear interpolation), quantised per channel to 1/``CURVE_LEVELS``
    of its range."""
    sk = motion.skeleton
    specs = tuple(f"{name}.{ch}" for name, chs in zip(sk.names, sk.channels, strict=True) for ch in chs)
    # What channel_curve gives each channel, for all of them at once (a call per channel costs
    # more than the rest of the encoding): the channels in BVH order, rotations unwrapped.
    values = np.array(motion.channels, dtype=np.float64)
    rot = np.array([spec.rpartition(".")[2] in ROTATION_CHANNELS for spec in specs], dtype=bool)
    if values.shape[1] != len(specs) or values.shape[0] < 1:
        raise VizError(f"report: {motion.name or 'a clip'} has {values.shape} channels for {len(specs)} names")
    values[:, rot] = np.unwrap(values[:, rot], period=360.0, axis=0)
    n = values.shape[0]
    t = np.linspace(0.0, n - 1, samples)
    i0 = np.minimum(np.floor(t).astype(np.int64), max(n - 2, 0))
    i1 = np.minimum(i0 + 1, n - 1)
    f = (t - i0)[:, None]
    res = values[i0] * (1 - f) + values[i1] * f  # (samples, channels)
    res = np.where(np.isfinite(res), res, 0.0)
    lo, hi = res.min(axis=0).astype(np.float32), res.max(axis=0).astype(np.float32)
    span = np.where(hi > lo, hi.astype(np.float64) - lo, 1.0)
    q = np.clip(np.round((res - lo) / span * CURVE_LEVELS), 0, CURVE_LEVELS).astype(np.int32).T
    # Differences along time (wrapping, as bytes): smooth curves give small numbers, which
    # deflate better than the values.
    d = (np.diff(q, axis=1, prepend=0) & 0xFF).astype(np.uint8)
    raw = lo.astype("<f4").tobytes() + hi.astype("<f4").tobytes() + d.tobytes()
    # Level 6: level 9 takes three times as long for blocks 0.3% smaller.
    return EncodedCurves(specs, samples, base64.b64encode(zlib.compress(raw, 6)).decode("ascii"))


def _yaw_of(forward: np.ndarray) -> float:
    """The player's camera yaw (radians about +Y) for the previews' three-quarter view."""
    v = Camera.three_quarter(forward).toward_viewer
    x, z = v[GROUND]
    return float(np.arctan2(x, z))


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
    curves: EncodedCurves | None = None


def encode_target(
    b: Motion | PlayerClip | None, b_prime: Motion | PlayerClip | None, max_fps: float = 15.0
) -> dict[str, EncodedClip | None]:
    """A target's B and B' encoded for the player, ``{"b": ..., "bp": ...}`` (None where absent),
    with their curve blocks where they are Motions (a PlayerClip has no channels).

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
        curves = encode_curves(src) if isinstance(src, Motion) else None
        out[role] = dataclasses.replace(encode_player(src, max_fps, yaw), curves=curves)
    return out


def encode_player(src: Motion | PlayerClip, max_fps: float = 15.0, yaw: float | None = None) -> EncodedClip:
    """One clip encoded for the player alone, without a curve block (the catalog browser has no
    curve panel, and the curves cost as much as the positions)."""
    meta, data, clip = _encode_source(src, max_fps, yaw)
    sides = clip.sides if clip.sides is not None else np.zeros(len(clip.parents), dtype=np.int64)
    return EncodedClip(meta, data, tuple(int(x) for x in clip.parents), tuple(int(x) for x in sides))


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
    m = src.decimate(step) if cut else src
    clip = PlayerClip.from_motion(m)
    meta, data = encode_clip(clip, "", max_fps, _yaw_of(forward_direction(m)) if yaw is None else yaw)
    if cut:  # encode_clip saw the cut clip: describe the captured one
        meta |= {"fps": src.fps / step, "step": step, "source_frames": src.n_frames, "source_fps": float(src.fps)}
    return meta, data, clip


# The report's folder: the page, and the targets' clips in files of ``TARGETS_PER_FILE``
# consecutive targets, each loaded when one of its targets is shown.
INDEX = "index.html"
CLIP_DIR = "clips"
CLIP_FILE = "{:05d}.js"
_CLIP_FILE = re.compile(r"\d{5}\.js")
# ~1.7 MB a file at the bench's 33 KiB a target, loaded and parsed in a fraction of a second
# (bench/RESULTS.md, "HTML report at 10,000 targets"); 10,000 targets are 200 files.
TARGETS_PER_FILE = 50
# Rows the table draws at a time: drawing 1,000 rows took ~170 ms (bench/RESULTS.md, "HTML
# report"), so 10,000 at once would take most of the page's time to open.
PAGE_ROWS = 100


def _is_report_folder(path: Path) -> bool:
    """Whether ``path`` is a folder a report may replace: empty, or a report mana wrote (only
    ``index.html`` and ``clips/`` of clip files)."""
    names = {p.name for p in path.iterdir()}
    if not names <= {INDEX, CLIP_DIR}:
        return False
    clips = path / CLIP_DIR
    return not clips.exists() or (
        clips.is_dir() and not clips.is_symlink() and all(_CLIP_FILE.fullmatch(p.name) for p in clips.iterdir())
    )


def check_report_output(path: str | Path, *, in_catalog: bool = False) -> Path:
    """Check the folder a report is to be written to, before any work is done for it: as
    ``check_output(folder=True)`` (without the catalog check when ``in_catalog``: the catalog
    writes its own reports), and, if it exists, empty or a report mana wrote (which the new one
    replaces whole). Returns the folder a write lands on."""
    final = folder_target(path) if in_catalog else check_output(path, folder=True)
    if final.is_dir() and not _is_report_folder(final):
        raise PathRefused(
            f"{path}: is a folder with files of its own, not a report; give a new or empty folder "
            f"(a report is a folder: {INDEX} and {CLIP_DIR}/)"
        )
    return final


class ReportWriter:
    """Writes the report one target at a time, so that memory stays that of one clip file's
    targets whatever the number of targets: the report is a folder, ``index.html`` (the table,
    the summary, the examples' clips) and ``clips/NNNNN.js`` (the clips of ``targets_per_file``
    consecutive targets), built in a hidden temporary folder beside ``path`` (a clip file as
    soon as it is full) and renamed into place by ``close``: a run killed on the way leaves
    that temporary folder (``fsck`` lists it), never a report that looks whole.

    ``path`` is the report's folder: nothing, an empty folder, or an earlier report (replaced).
    Parameters are those of ``write_report``; use as a context manager or call ``close``.
    """

    def __init__(
        self,
        path: str | Path,
        title: str,
        recipe: dict,
        examples: Sequence[tuple[str, str]],
        *,
        example_clips: Sequence[tuple[Motion | PlayerClip | None, Motion | PlayerClip | None]] = (),
        max_fps: float = 15.0,
        canvas_px: tuple[int, int] = (1320, 360),
        hidden_columns: Sequence[str] = (),
        targets_per_file: int = TARGETS_PER_FILE,
    ):
        self.hidden_columns = list(hidden_columns)
        self.title, self.recipe, self.examples = title, recipe, list(examples)
        self.max_fps, self.canvas_px, self.per_file = max_fps, canvas_px, max(1, int(targets_per_file))
        check_report_output(path, in_catalog=True)
        self.path, self._staged = staged_folder(path, ".report")
        (self._staged / CLIP_DIR).mkdir()
        self._targets: list[dict] = []
        self._players: list[dict] = []
        self._chunk: list[dict] = []  # the clips of the targets since the last clip file
        self._files = 0
        self._skeletons: list[dict] = []
        self._skeleton_index: dict[tuple, int] = {}
        self._channel_sets: list[list[str]] = []
        self._channel_index: dict[tuple[str, ...], int] = {}
        # The example pairs are the same for every target: in the page, once.
        self._examples: list[dict] = []
        try:
            for k, (a, ap) in enumerate(example_clips):
                enc = encode_target(a, ap, max_fps)
                label = self.examples[k] if k < len(self.examples) else ("A", "A'")
                self._examples.append(
                    {
                        "label": f"{label[0]} : {label[1]}",
                        "a": self._clip(enc.get("b"), f"e{k}a"),
                        "ap": self._clip(enc.get("bp"), f"e{k}ap"),
                    }
                )
        except BaseException:
            self.abort()
            raise

    def _clip(self, clip: EncodedClip | None, cid: str) -> dict | None:
        """A clip as the page reads it: the player's metadata with its data block (and curve
        block), its stick figure and channel names as indices into the page's shared lists."""
        if clip is None:
            return None
        sk_key = (clip.parents, clip.sides)
        if sk_key not in self._skeleton_index:
            self._skeleton_index[sk_key] = len(self._skeletons)
            self._skeletons.append({"parents": list(clip.parents), "sides": list(clip.sides)})
        meta = {**clip.meta, "id": cid, "skeleton": self._skeleton_index[sk_key], "data": clip.data}
        if clip.curves is not None:
            names = clip.curves.channels
            if names not in self._channel_index:
                self._channel_index[names] = len(self._channel_sets)
                self._channel_sets.append(list(names))
            meta["curves"] = {"id": f"q{cid}", "channels": self._channel_index[names], "samples": clip.curves.samples,
                              "levels": CURVE_LEVELS, "data": clip.curves.data}  # fmt: skip
        return meta

    def add(self, target: dict, encoded: dict[str, EncodedClip | None] | None = None) -> None:
        """One target: ``"b"`` and ``"b_prime"`` Motions or PlayerClips (or None), every other
        key a table column (see ``write_report``). ``encoded``: the clips already encoded by
        ``encode_target`` (where B and B' were computed), instead of ``"b"`` and ``"b_prime"``.
        A ``"warnings"`` column is added: ``warnings_of`` the row."""
        if encoded is None:
            encoded = encode_target(target.get("b"), target.get("b_prime"), self.max_fps)
        i = len(self._players)
        self._chunk.append({role: self._clip(encoded.get(role), f"c{i}{role}") for role in ("b", "bp")})
        row = {k: v for k, v in target.items() if k not in RESERVED}
        warn = warnings_of(row)
        title = str(target.get("title") or target.get("target") or f"target {i + 1}")
        entry: dict[str, Any] = {"title": title, "warn": warn, "state": state_of(row.get("status"), warn)}
        if isinstance(target.get("pair"), int):
            entry["pair"] = target["pair"]
        if isinstance(target.get("weights"), list):
            entry["weights"] = [float(w) for w in target["weights"]]
        self._players.append(entry)
        self._targets.append(row | {"warnings": "; ".join(warn)})
        if len(self._chunk) == self.per_file:
            self._flush()

    def _flush(self) -> None:
        """The clip file of the targets added since the last: ``manaReportClips(k, [...])``, the
        k-th file's targets in order, each ``{"b": clip, "bp": clip}``."""
        if not self._chunk:
            return
        path = self._staged / CLIP_DIR / CLIP_FILE.format(self._files)
        fd = open_nofollow(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(f"manaReportClips({self._files}, {_script_json(self._chunk)});\n")
        self._files += 1
        self._chunk = []

    def close(self) -> Path:
        """Write the last clip file and the page, and put the folder in place; the page's path."""
        try:
            self._flush()
            fd = open_nofollow(self._staged / INDEX, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
            with os.fdopen(fd, "w", encoding="utf-8") as out:
                self._write_page(out)
            check_report_output(self.path, in_catalog=True)  # nothing of someone else's put there meanwhile
            publish_folder(self._staged, self.path, temp_path(self.path, ".report"))
        except BaseException:
            self.abort()
            raise
        return self.page

    @property
    def page(self) -> Path:
        """The report's page, ``index.html`` in its folder (there once ``close`` has run)."""
        return self.path / INDEX

    def _write_page(self, out) -> None:
        columns: list[str] = []
        for t in self._targets:
            for k in t:
                if k not in columns:
                    columns.append(k)
        page_meta = {
            "columns": columns,
            "rows": [[_cell(t.get(k)) for k in columns] for t in self._targets],
            "targets": self._players,
            "examples": self._examples,
            "hidden": [c for c in self.hidden_columns if c in columns],
            "skeletons": self._skeletons,
            "channel_sets": self._channel_sets,
            "colours": list(SIDE_COLOURS),
            "per_file": self.per_file,
            "files": self._files,
            "page_rows": PAGE_ROWS,
        }
        # The inputs' verdicts (an example pair left out as unfit) go in the summary too: a
        # curator reading the page should not have to find them in a column.
        verdicts: dict[str, int] = {}
        for t in self._targets:
            if t.get("verdict"):
                verdicts[str(t["verdict"])] = verdicts.get(str(t["verdict"]), 0) + 1
        n_warn = sum(1 for p in self._players if p["warn"])
        legend = legend_of(FIT_RESIDUAL_WARN, LENGTH_RATIO_WARN, JOINT_CHANGE_WARN)
        statuses = status_counts([t.get("status") for t in self._targets])
        head, tail = page(self.title, self.recipe, self.examples, len(self._players), self.canvas_px, legend,
                          statuses, verdicts, n_warn)
        out.write(head)
        # The data after the markup: the script below runs once the page is parsed.
        out.write(f'<script type="application/json" id="mana-meta">{_script_json(page_meta)}</script>\n')
        out.write(tail)

    def abort(self) -> None:
        shutil.rmtree(self._staged, ignore_errors=True)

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
    example_clips: Sequence[tuple[Motion | PlayerClip | None, Motion | PlayerClip | None]] = (),
    max_fps: float = 15.0,
    canvas_px: tuple[int, int] = (1320, 360),
    hidden_columns: Sequence[str] = (),
    targets_per_file: int = TARGETS_PER_FILE,
) -> Path:
    """Write the report, a folder (see the module's docstring).

    Parameters
    ----------
    path : the report's folder: nothing yet, an empty folder, or a report written before
    title : str
    recipe : dict
        Shown as a key/value table and as JSON.
    examples : sequence of (label_a, label_a_prime)
        The example pair(s).
    example_clips : sequence of (A, A'), Motions or PlayerClips
        The example pairs' clips, shown in the player next to each target's B and B' (the
        first pair unless another is chosen on the page); encoded once for the page.
    targets : iterable of dict
        One per target, consumed one at a time (a generator keeps memory to one target's
        clips). ``"b"`` and ``"b_prime"`` are Motions or PlayerClips (``"b_prime"`` may be
        None, e.g. for a failed target); every other key is a table column, in the order keys
        first appear (JSON scalars as they are, other values as JSON text). ``"title"``, if
        present, is the player's heading for that target; ``"pair"``, if present, the number of
        the example pair the player shows with it first (the one that counted most in its fit),
        ``"weights"`` each pair's weight in its fit (the example-pair menu shows them).
    max_fps : float
        Frame rate cap of the embedded clips.
    canvas_px : (width, height)
        The player canvas, in CSS pixels at its natural size.
    hidden_columns : sequence of str
        Columns hidden at first (the page's columns menu shows them).
    targets_per_file : int
        Targets whose clips share a clip file (loaded together when one of them is shown).

    Returns
    -------
    Path
        The report's page, ``path/index.html``.
    """
    opts = {"example_clips": example_clips, "max_fps": max_fps, "canvas_px": canvas_px,
            "hidden_columns": hidden_columns, "targets_per_file": targets_per_file}  # fmt: skip
    w = ReportWriter(path, title, recipe, examples, **opts)
    with w:
        for t in targets:
            w.add(t)
    return w.page
