"""Views of motions: filmstrip previews, per-DOF curve plots (the paper's Fig. 4), and a
self-contained HTML report with an in-page 3D player."""

from .curves import CurveInputs, DofPlot, channel_values, dof_of_channel, plot_dof
from .preview import PreviewLayout, VizError, preview
from .report import PlayerClip, encode_clip, write_report

__all__ = [
    "CurveInputs",
    "DofPlot",
    "PlayerClip",
    "PreviewLayout",
    "VizError",
    "channel_values",
    "dof_of_channel",
    "encode_clip",
    "plot_dof",
    "preview",
    "write_report",
]
