"""Views of motions: filmstrip previews, per-DOF curve plots (the paper's Fig. 4), and a
self-contained HTML report with an in-page 3D player."""

from .curves import CurveInputs, DofPlot, channel_values, dof_of_channel, plot_dof
from .preview import PreviewLayout, VizError, preview

__all__ = [
    "CurveInputs",
    "DofPlot",
    "PreviewLayout",
    "VizError",
    "channel_values",
    "dof_of_channel",
    "plot_dof",
    "preview",
]
