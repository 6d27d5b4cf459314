"""Filmstrip previews of stick figures: a PNG grid (one row per clip) or an animated GIF.

Every panel uses one fixed orthographic camera (``Camera.three_quarter`` of B's facing
direction when the clips are A, A', B, B'; of the last clip otherwise), one scale (pixels per skeleton unit)
and one floor height, so poses, heights and strides compare across rows. Each panel is
centred horizontally on its own root's screen position at that moment, so a figure that
travels stays in view; the tick marks on the floor are fixed in the world and scroll under
it, which shows the travel. Columns are matched moments in normalised time: column k of N
shows frame round(k / (N - 1) · (frames - 1)) of every clip, whatever its length or rate.
"""

from __future__ import annotations

import textwrap
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from catalog.files import atomic_output
from engine.kinematics import body_height
from engine.motion import UP, Motion

from ._figure import SIDE_COLOURS, Camera, Stick, VizError, floor_height, forward_direction

BACKGROUND = "#ffffff"
FLOOR_LINE = "#7a7a7a"
FLOOR_FILL = "#ececec"
TEXT = "#222222"
DPI = 100


@dataclass
class PreviewLayout:
    """Where things landed in a preview image, so callers (and tests) can map world to pixels.

    Attributes
    ----------
    size : (width, height)
        Image size in pixels.
    panels : dict of (row, col) → (x0, y0, x1, y1)
        Each panel's pixel box, origin at the image's top left, x1/y1 exclusive.
    frames : list of list of int
        The frame shown in each panel, per row (for a GIF: the frames of the GIF's first image).
    camera : Camera
    px_per_unit : float
        Pixels per skeleton unit, the same in x and y and in every panel.
    floor : float
        World height of the drawn floor.
    centres : dict of (row, col) → float
        The world screen-x shown at each panel's horizontal centre (that frame's root).
    n_images : int
        1 for a PNG; the number of GIF frames.
    marker_px : float
        Diameter of the joint dots: a figure's drawn extent is its FK extent times
        ``px_per_unit`` plus this.
    """

    size: tuple[int, int]
    panels: dict[tuple[int, int], tuple[int, int, int, int]]
    frames: list[list[int]]
    camera: Camera
    px_per_unit: float
    floor: float
    centres: dict[tuple[int, int], float] = field(default_factory=dict)
    n_images: int = 1
    marker_px: float = 0.0

    def to_pixels(self, row: int, col: int, points: np.ndarray) -> np.ndarray:
        """Pixel (x, y) of world points (..., 3) in a panel, image origin top left."""
        x0, y0, x1, y1 = self.panels[(row, col)]
        sx = self.camera.screen_x(points) - self.centres[(row, col)]
        py = (np.asarray(points)[..., UP] - self.floor) * self.px_per_unit
        return np.stack([(x0 + x1) / 2 + sx * self.px_per_unit, y1 - FLOOR_MARGIN_PX - py], axis=-1)


# Pixels of each panel below the floor line (a strip of ground), and the sizes of the frame.
FLOOR_MARGIN_PX = 22
HEADER_PX = 30
LABEL_PX = 120
TITLE_PX = 0


def marker_px(line_px: float) -> float:
    """Joint dot diameter for a bone width, pixels: a little wider than the bones, so joints show."""
    return 1.6 * line_px


def _fit(text: str, width_px: float, fontsize: float, lines: int) -> str:
    """Wrap ``text`` to a width in pixels, at most ``lines`` lines, the last ending in "…" if cut.

    File names have no spaces to wrap at, so long words break anywhere. The width per
    character is DejaVu Sans' average, about 0.56 em.
    """
    per_line = max(4, int(width_px / (0.56 * fontsize * DPI / 72)))
    out: list[str] = []
    for para in text.splitlines() or [""]:
        out += textwrap.wrap(para, per_line, break_long_words=True, break_on_hyphens=False) or [""]
    if len(out) > lines:
        out = out[:lines]
        out[-1] = out[-1][: per_line - 1] + "…"
    return "\n".join(out)


def _moments(n_frames: int, n: int) -> list[int]:
    return [int(round(k / max(n - 1, 1) * (n_frames - 1))) for k in range(n)]


class _Panel:
    """One axes drawing one figure; artists are made once and updated per image (GIF speed)."""

    def __init__(
        self,
        fig: Figure,
        box: tuple[int, int, int, int],
        size: tuple[int, int],
        motion: Motion,
        camera: Camera,
        ppu: float,
        floor: float,
        tick: float,
        line_px: float,
    ):
        x0, y0, x1, y1 = box
        w, h = size
        self.ax = fig.add_axes((x0 / w, 1 - y1 / h, (x1 - x0) / w, (y1 - y0) / h))
        self.ax.set_axis_off()
        self.width_u = (x1 - x0) / ppu
        self.height_u = (y1 - y0) / ppu
        self.below_u = FLOOR_MARGIN_PX / ppu
        self.floor, self.tick, self.camera = floor, tick, camera
        stick = Stick.of(motion)
        self.points, self.root, self.bones = stick.points, stick.root, stick.bones
        sides = stick.sides
        self.bone_colours = np.array([SIDE_COLOURS[s] for s in sides[self.bones[:, 0]]])
        self.point_colours = np.array([SIDE_COLOURS[s] for s in sides])
        ax = self.ax
        # The ground: a filled strip under the floor line, with world-fixed ticks that scroll.
        self.ground = ax.axhspan(floor - 10 * self.below_u, floor, color=FLOOR_FILL, lw=0, zorder=0)
        ax.axhline(floor, color=FLOOR_LINE, lw=1.5, zorder=1)
        self.ticks = LineCollection([], colors=FLOOR_LINE, linewidths=1.0, zorder=1)
        ax.add_collection(self.ticks)
        self.lines = LineCollection([], linewidths=line_px * 72 / DPI, capstyle="round", zorder=3)
        ax.add_collection(self.lines)
        self.dots = ax.scatter([], [], s=(marker_px(line_px) * 72 / DPI) ** 2, zorder=4, linewidths=0)
        self.label = ax.text(0.03, 0.97, "", transform=ax.transAxes, ha="left", va="top", fontsize=7, color="#777777")
        for spine in ("left", "right", "top", "bottom"):
            ax.spines[spine].set_visible(False)
        ax.add_patch(Rectangle((0, 0), 1, 1, transform=ax.transAxes, fill=False, ec="#d0d0d0", lw=1, zorder=5))

    def show(self, frame: int, caption: str) -> float:
        """Draw ``frame``; returns the world screen-x at the panel's centre."""
        p = self.points[frame]
        sx = self.camera.screen_x(p)
        depth = self.camera.depth(p)
        centre = float(sx[self.root])
        self.ax.set_xlim(centre - self.width_u / 2, centre + self.width_u / 2)
        self.ax.set_ylim(self.floor - self.below_u, self.floor - self.below_u + self.height_u)
        # Far bones first, so the near limbs are drawn over them.
        bone_depth = depth[self.bones].mean(axis=1)
        order = np.argsort(bone_depth)
        b = self.bones[order]
        xy = np.stack([sx, p[:, UP]], axis=1)
        self.lines.set_segments(np.stack([xy[b[:, 0]], xy[b[:, 1]]], axis=1))
        self.lines.set_color(self.bone_colours[order])
        self.dots.set_offsets(xy)
        self.dots.set_facecolor(self.point_colours)
        first = np.floor((centre - self.width_u / 2) / self.tick) * self.tick
        xs = np.arange(first, centre + self.width_u / 2 + self.tick, self.tick)
        lean, drop = self.tick * 0.35, self.below_u * 0.6
        self.ticks.set_segments([[(x, self.floor), (x - lean, self.floor - drop)] for x in xs])
        self.label.set_text(caption)
        return centre


def _scale(motions: list[Motion], camera: Camera, floor: float, panel: tuple[int, int], margin: float = 0.06) -> float:
    """Pixels per unit so that every frame of every clip fits its panel, root-centred."""
    pw, ph = panel
    need_w, need_h = 1e-9, 1e-9
    for m in motions:
        stick = Stick.of(m)
        p, root = stick.points, stick.root
        sx = camera.screen_x(p)
        need_w = max(need_w, 2 * float(np.abs(sx - sx[:, root : root + 1]).max()))
        need_h = max(need_h, float(p[..., UP].max() - floor))
    usable_h = (ph - FLOOR_MARGIN_PX) * (1 - margin)
    usable_w = pw * (1 - 2 * margin)
    return min(usable_w / need_w, usable_h / need_h)


def default_camera(motions: list[Motion]) -> Camera:
    """The three-quarter view of B's facing: the third of four clips (A, A', B, B'), else the last."""
    return Camera.three_quarter(forward_direction(motions[2] if len(motions) == 4 else motions[-1]))


def _setup(
    motions: list[Motion], labels: list[str] | None, camera: Camera | None
) -> tuple[list[Motion], list[str], Camera, float, float]:
    if not motions:
        raise VizError("preview: no motions")
    labels = list(labels) if labels is not None else [m.name or f"clip {i}" for i, m in enumerate(motions)]
    if len(labels) != len(motions):
        raise VizError(f"preview: {len(labels)} labels for {len(motions)} motions")
    camera = camera or default_camera(motions)
    floor = floor_height(motions)
    tick = 0.25 * float(np.median([body_height(m) for m in motions]))
    return motions, labels, camera, floor, tick


def preview(
    motions: list[Motion],
    labels: list[str] | None,
    out_path: str | Path,
    *,
    moments: int = 6,
    panel_px: tuple[int, int] = (170, 230),
    camera: Camera | None = None,
    fps: float = 30.0,
    max_images: int = 300,
) -> PreviewLayout:
    """Write a filmstrip PNG (one row per motion, ``moments`` columns) or, for ``.gif``, an animation.

    Parameters
    ----------
    motions : list of Motion
        Usually A, A', B, B'. Any topology, any frame rate, any length.
    labels : list of str, optional
        One per motion (row labels / panel titles); the motions' names if None.
    out_path : path ending in .png or .gif
    moments : int
        PNG: columns, matched moments in normalised time (first and last frame included).
    panel_px : (width, height)
        Pixel size of one panel. A PNG is ``LABEL_PX + moments·width`` by
        ``HEADER_PX + rows·height``; a GIF image is ``len(motions)·width`` by ``HEADER_PX + height``.
    camera : Camera, optional
        Defaults to ``default_camera(motions)``: B's three-quarter view.
    fps : float
        GIF: display rate. Every motion is shown at the same normalised time in each image,
        over the longest clip's duration, so shorter clips play slower (they all end together).
    max_images : int
        GIF: at most this many images (the rate drops for very long clips).

    Returns
    -------
    PreviewLayout
    """
    out_path = Path(out_path)
    kind = out_path.suffix.lower()
    if kind not in (".png", ".gif"):
        raise VizError(f"{out_path}: preview writes .png or .gif, not {kind or 'no extension'!r}")
    motions, labels, camera, floor, tick = _setup(list(motions), labels, camera)
    ppu = _scale(motions, camera, floor, panel_px)
    line_px = float(np.clip(panel_px[1] / 80, 1.8, 4.0))
    if kind == ".png":
        return _png(motions, labels, out_path, moments, panel_px, camera, ppu, floor, tick, line_px)
    return _gif(motions, labels, out_path, panel_px, camera, ppu, floor, tick, line_px, fps, max_images)


def _png(motions, labels, out_path, moments, panel_px, camera, ppu, floor, tick, line_px) -> PreviewLayout:
    pw, ph = panel_px
    w, h = LABEL_PX + moments * pw, HEADER_PX + len(motions) * ph
    fig = Figure(figsize=(w / DPI, h / DPI), dpi=DPI, facecolor=BACKGROUND)
    layout = PreviewLayout((w, h), {}, [], camera, ppu, floor, marker_px=marker_px(line_px))
    for k in range(moments):
        t = k / max(moments - 1, 1)
        fig.text(
            (LABEL_PX + (k + 0.5) * pw) / w,
            1 - HEADER_PX / 2 / h,
            f"t = {t:.2f}",
            ha="center",
            va="center",
            fontsize=9,
            color=TEXT,
        )
    for r, (m, label) in enumerate(zip(motions, labels, strict=True)):
        frames = _moments(m.n_frames, moments)
        layout.frames.append(frames)
        y0 = HEADER_PX + r * ph
        fig.text(
            8 / w,
            1 - (y0 + ph / 2) / h,
            _fit(label, LABEL_PX - 12, 8, lines=4) + f"\n{m.n_frames} frames\n{m.fps:.4g} fps",
            ha="left",
            va="center",
            fontsize=8,
            color=TEXT,
        )
        for c, f in enumerate(frames):
            box = (LABEL_PX + c * pw, y0, LABEL_PX + (c + 1) * pw, y0 + ph)
            panel = _Panel(fig, box, (w, h), m, camera, ppu, floor, tick, line_px)
            layout.panels[(r, c)] = box
            layout.centres[(r, c)] = panel.show(f, f"frame {f}")
    with atomic_output(out_path, binary=True) as f:
        fig.savefig(f, format="png", dpi=DPI, facecolor=BACKGROUND)
    return layout


def _gif(motions, labels, out_path, panel_px, camera, ppu, floor, tick, line_px, fps, max_images) -> PreviewLayout:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from PIL import Image

    pw, ph = panel_px
    w, h = len(motions) * pw, HEADER_PX + ph
    fig = Figure(figsize=(w / DPI, h / DPI), dpi=DPI, facecolor=BACKGROUND)
    canvas = FigureCanvasAgg(fig)
    duration = max((m.n_frames - 1) * m.frame_time for m in motions)
    n_images = int(np.clip(round(duration * fps) + 1, 2, max_images))
    layout = PreviewLayout((w, h), {}, [], camera, ppu, floor, n_images=n_images, marker_px=marker_px(line_px))
    panels = []
    for c, (m, label) in enumerate(zip(motions, labels, strict=True)):
        box = (c * pw, HEADER_PX, (c + 1) * pw, HEADER_PX + ph)
        layout.panels[(0, c)] = box
        panels.append(_Panel(fig, box, (w, h), m, camera, ppu, floor, tick, line_px))
        head = _fit(label, pw - 10, 8, lines=2)
        fig.text((c + 0.5) * pw / w, 1 - HEADER_PX / 2 / h, head, ha="center", va="center", fontsize=8, color=TEXT)
    images = []
    for i in range(n_images):
        u = i / (n_images - 1)
        for c, (m, panel) in enumerate(zip(motions, panels, strict=True)):
            f = int(round(u * (m.n_frames - 1)))
            centre = panel.show(f, f"frame {f}")
            if i == 0:
                layout.frames.append([f])
                layout.centres[(0, c)] = centre
        canvas.draw()
        images.append(Image.fromarray(np.asarray(canvas.buffer_rgba())[..., :3].copy()))
    # One palette for every image: per-image palettes make the floor and bones flicker.
    palette = images[0].quantize(colors=64, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    frames = [im.quantize(palette=palette, dither=Image.Dither.NONE) for im in images]
    delay_ms = duration / (n_images - 1) * 1000
    with atomic_output(out_path, binary=True) as f:
        frames[0].save(
            f, format="GIF", save_all=True, append_images=frames[1:], duration=delay_ms, loop=0, optimize=False
        )
    return layout
