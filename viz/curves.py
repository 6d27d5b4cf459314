"""The paper's Fig. 4 for one DOF: A, A', B, B' over normalised time, and a(t), b(t) below.

Two kinds of DOF name are accepted:

* a BVH channel, ``JOINT.CHANNEL`` (``Hips.Xrotation``): the top panel shows the raw channel
  values of each clip (rotations unwrapped, degrees); a(t), b(t) are those of the analogy DOF
  of the same joint and axis (``Spine.Xrotation`` → ``Spine.rx``; on the travelling root,
  ``Xrotation`` → ``root.tilt_x``, ``Yrotation`` → ``root.dheading``, ``Yposition`` →
  ``root.height`` …), named in the title;
* an analogy DOF, a name of ``result.layout.names`` (``Hips.rx``, ``root.height``): every
  curve is that DOF, in its own units (radians or skeleton units).

Every curve is drawn on its own clip's normalised time, i = 0 … frames - 1 → i / (frames - 1);
a(t) and b(t) live on B's timeline (the model is fitted there, before retiming).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from catalog.files import atomic_output
from engine.analogy import analogize
from engine.config import AnalogyConfig
from engine.diagnostics import AnalogyResult
from engine.errors import EngineError
from engine.motion import POSITION_CHANNELS, ROTATION_CHANNELS, Motion, channel_curve
from engine.represent import Layout, to_matrix

from ._figure import VizError
from .preview import DPI

CLIP_STYLE = {
    "A": {"color": "#8c8c8c", "ls": "--"},
    "A'": {"color": "#222222", "ls": "-"},
    "B": {"color": "#1f5fbf", "ls": "--"},
    "B'": {"color": "#d0452b", "ls": "-"},
}
A_COLOUR = "#6a3d9a"
B_COLOUR = "#1b7837"

# Which root DOF carries each BVH channel of the travelling root, per root mode.
_ROOT_DOF = {
    "local": {
        "Xrotation": "root.tilt_x",
        "Yrotation": "root.dheading",
        "Zrotation": "root.tilt_z",
        "Xposition": "root.dx_local",
        "Yposition": "root.height",
        "Zposition": "root.dz_local",
    },
    "world": {
        "Xrotation": "root.rx",
        "Yrotation": "root.ry",
        "Zrotation": "root.rz",
        "Xposition": "root.dx",
        "Yposition": "root.height",
        "Zposition": "root.dz",
    },
}


@dataclass
class CurveInputs:
    """The clips of one analogy and, optionally, its result.

    Attributes
    ----------
    a, a_prime, b : Motion
    result : AnalogyResult, optional
        Computed by ``analogize(a, a_prime, b, config)`` when missing.
    b_prime : Motion, optional
        The B' to draw; ``result.motion`` when missing (pass another to compare, e.g. a
        captured B' next to the model's a(t), b(t)).
    config : AnalogyConfig, optional
    """

    a: Motion
    a_prime: Motion
    b: Motion
    result: AnalogyResult | None = None
    b_prime: Motion | None = None
    config: AnalogyConfig | None = None

    def resolved(self) -> CurveInputs:
        result = self.result or analogize(self.a, self.a_prime, self.b, self.config)
        return CurveInputs(self.a, self.a_prime, self.b, result, self.b_prime or result.motion, self.config)


@dataclass
class DofPlot:
    """What ``plot_dof`` drew.

    Attributes
    ----------
    channel : str or None
        The BVH channel of the top panel, or None when it shows the analogy DOF.
    dof : str
        The analogy DOF whose a(t), b(t) are drawn.
    units : str
        Units of the top panel's curves.
    curves : dict of label → ndarray
        The top panel's curves ("A", "A'", "B", "B'"), each on its clip's frames.
    a, b : ndarray, (b_frames,)
        a(t), b(t) on B's timeline.
    """

    channel: str | None
    dof: str
    units: str
    curves: dict[str, np.ndarray] = field(default_factory=dict)
    a: np.ndarray | None = None
    b: np.ndarray | None = None


def channel_values(motion: Motion, spec: str) -> np.ndarray:
    """Raw values of BVH channel ``JOINT.CHANNEL`` over frames; rotations unwrapped (degrees)."""
    try:
        return channel_curve(motion, spec)
    except EngineError as e:
        raise VizError(str(e)) from None


def dof_of_channel(layout: Layout, spec: str) -> str:
    """The analogy DOF that carries BVH channel ``JOINT.CHANNEL`` (see the module notes)."""
    joint, _, channel = spec.rpartition(".")
    sk = layout.skeleton
    if joint not in sk.names:
        raise VizError(f"{spec}: no joint {joint!r}")
    j = sk.names.index(joint)
    if j == layout.root:
        if channel not in _ROOT_DOF[layout.root_mode]:
            raise VizError(f"{spec}: {channel!r} is not a BVH channel")
        return _ROOT_DOF[layout.root_mode][channel]
    axis = channel[:1].lower()
    kind = "r" if channel in ROTATION_CHANNELS else "t" if channel in POSITION_CHANNELS else None
    name = f"{joint}.{kind}{axis}"
    if kind is None or name not in layout.names:
        raise VizError(
            f"{spec}: no analogy DOF for it (joint {joint!r} is still in every clip, above the "
            f"travelling root {sk.names[layout.root]!r}, or has no such channel)"
        )
    return name


def _normalised(n: int) -> np.ndarray:
    return np.linspace(0.0, 1.0, n) if n > 1 else np.zeros(n)


def plot_dof(
    result_or_inputs: CurveInputs | Sequence[Motion],
    dof: str,
    out_path: str | Path,
    *,
    size_px: tuple[int, int] = (900, 720),
) -> DofPlot:
    """Write a PNG of one DOF's curves and its a(t), b(t) (the paper's Fig. 4).

    Parameters
    ----------
    result_or_inputs : CurveInputs, or a sequence (A, A', B) or (A, A', B, B')
        The analogy is run (default config) when no result is given.
    dof : str
        A BVH channel ``JOINT.CHANNEL`` or an analogy DOF name (see the module notes).
    out_path : path of the PNG
    size_px : (width, height)

    Returns
    -------
    DofPlot
    """
    if isinstance(result_or_inputs, CurveInputs):
        inputs = result_or_inputs
    else:
        clips = list(result_or_inputs)
        if len(clips) not in (3, 4):
            raise VizError(f"plot_dof: need A, A', B and optionally B' ({len(clips)} clips given)")
        inputs = CurveInputs(clips[0], clips[1], clips[2], b_prime=clips[3] if len(clips) == 4 else None)
    inputs = inputs.resolved()
    layout, model = inputs.result.layout, inputs.result.model
    clips = {"A": inputs.a, "A'": inputs.a_prime, "B": inputs.b, "B'": inputs.b_prime}

    if dof in layout.names:
        col = layout.column(dof)
        plot = DofPlot(channel=None, dof=dof, units="rad" if layout.angular[col] else "skeleton units")
        for label, m in clips.items():
            plot.curves[label] = to_matrix(m, layout)[:, col]
        top_title = f"{dof} ({plot.units})"
    elif "." in dof and dof.rpartition(".")[2] in (*ROTATION_CHANNELS, *POSITION_CHANNELS):
        mapped = dof_of_channel(layout, dof)
        col = layout.column(mapped)
        units = "degrees" if dof.endswith("rotation") else "skeleton units"
        plot = DofPlot(channel=dof, dof=mapped, units=units)
        for label, m in clips.items():
            plot.curves[label] = channel_values(m, dof)
        top_title = f"{dof} (degrees, unwrapped)" if units == "degrees" else f"{dof} ({units})"
    else:
        raise VizError(
            f"--dof {dof}: neither a BVH channel JOINT.(X|Y|Z)(rotation|position) nor an analogy DOF "
            f"(e.g. {', '.join(layout.names[layout.rotation_dofs][:3])})"
        )
    plot.a, plot.b = model.a[:, col].copy(), model.b[:, col].copy()

    w, h = size_px
    fig = Figure(figsize=(w / DPI, h / DPI), dpi=DPI, facecolor="white")
    grid = fig.add_gridspec(3, 1, height_ratios=[2.2, 1, 1], hspace=0.12, left=0.1, right=0.97, top=0.86, bottom=0.08)
    ax = fig.add_subplot(grid[0])
    for label, y in plot.curves.items():
        m = clips[label]
        ax.plot(_normalised(y.size), y, lw=1.6, label=f"{label} ({m.n_frames} frames)", **CLIP_STYLE[label])
    ax.set_ylabel(top_title, fontsize=9)
    # Above the axes, not over the curves.
    ax.legend(fontsize=8, loc="lower left", bbox_to_anchor=(0.0, 1.0), ncol=4, frameon=False, borderaxespad=0.2)
    ax.grid(alpha=0.3)
    ax.tick_params(labelbottom=False)
    unit = "rad" if layout.angular[col] else "units"
    t_b = _normalised(plot.a.size)
    ax_a = fig.add_subplot(grid[1], sharex=ax)
    ax_a.plot(t_b, plot.a, color=A_COLOUR, lw=1.6)
    ax_a.axhline(1.0, color="#999999", lw=0.8, ls=":")
    ax_a.set_ylabel("a(t)", fontsize=9)
    ax_a.grid(alpha=0.3)
    ax_a.tick_params(labelbottom=False)
    ax_b = fig.add_subplot(grid[2], sharex=ax)
    ax_b.plot(t_b, plot.b, color=B_COLOUR, lw=1.6)
    ax_b.axhline(0.0, color="#999999", lw=0.8, ls=":")
    ax_b.set_ylabel(f"b(t) ({unit})", fontsize=9)
    ax_b.set_xlabel("normalised time (each clip's own; a, b on B's timeline)", fontsize=9)
    ax_b.grid(alpha=0.3)
    ax_b.set_xlim(0, 1)
    title = f"{dof}" + (f"  —  a(t), b(t) of analogy DOF {plot.dof}" if plot.channel else "")
    fig.suptitle(title, fontsize=12, x=0.1, ha="left")
    names = "    ".join(f"{label} = {m.name or '?'}" for label, m in clips.items())
    fig.text(0.1, 0.925, names, fontsize=7, color="#555555", ha="left", va="bottom")
    with atomic_output(out_path, binary=True) as f:
        # The extension names the format, as savefig does for a path (.png; .svg, .pdf too).
        fig.savefig(f, format=Path(out_path).suffix[1:].lower() or None, dpi=DPI, facecolor="white")
    return plot
