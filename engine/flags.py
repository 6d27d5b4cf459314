"""Where a derived clip's numbers make it suspect: the one definition of its warnings, which
the catalog stores (the index's ``warnings`` column), runs count and the HTML report shows.

The fit residual and length ratio bounds lie beyond every good analogy on data_samples/
(bench/report_thresholds.py, in bench/RESULTS.md: residual at most 0.78, length ratio 0.64 to
3.75), rounded outward: a warning is a number no good example produced. Foot cleanup turning a
joint this far rewrites the pose rather than fixing a foot; good analogies on data_samples/
reach it too (RESULTS.md), so it asks for a look, no more.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

FIT_RESIDUAL_WARN = 1.0  # above: normalised units (per-DOF standard deviations)
LENGTH_RATIO_WARN = (0.25, 4.0)  # outside: frames(B') / frames(B)
JOINT_CHANGE_WARN = 80.0  # at or above: degrees

# Every warning's name, in the order they are listed (the names are the metrics they read).
NAMES = ("fit_residual", "cleanup_max_joint_change", "length_ratio", "verdict")


def _num(metrics: Mapping, key: str) -> float | None:
    v = metrics.get(key)
    if isinstance(v, np.generic):
        v = v.item()
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) else None


def warnings(metrics: Mapping) -> list[tuple[str, str]]:
    """(name, one short line) per number of a derived clip's metrics that says it is suspect:
    fit residual, cleanup's largest joint change (degrees), length ratio, an example pair left
    out (``verdict``). Missing or non-finite numbers are not warned about (a failed target's
    status says it).

    Parameters
    ----------
    metrics : mapping
        The clip's quality metrics by their index column names (``fit_residual``, …).

    Returns
    -------
    list of (str, str)
        In ``NAMES`` order.
    """
    out = []
    if (v := _num(metrics, "fit_residual")) is not None and v > FIT_RESIDUAL_WARN:
        out.append(("fit_residual", f"high fit residual {v:.3g} (> {FIT_RESIDUAL_WARN:g})"))
    if (v := _num(metrics, "cleanup_max_joint_change")) is not None and v >= JOINT_CHANGE_WARN:
        line = f"cleanup turned a joint {v:.0f}\u00b0 (\u2265 {JOINT_CHANGE_WARN:g}\u00b0)"
        out.append(("cleanup_max_joint_change", line))
    lo, hi = LENGTH_RATIO_WARN
    if (v := _num(metrics, "length_ratio")) is not None and not lo <= v <= hi:
        out.append(("length_ratio", f"length ratio {v:.3g} (outside {lo:g}\u2013{hi:g})"))
    if metrics.get("verdict"):
        out.append(("verdict", f"example pair left out: {metrics['verdict']}"))
    return out


def warning_names(metrics: Mapping) -> list[str]:
    """The names of ``warnings(metrics)``: what the index's ``warnings`` column holds."""
    return [name for name, _ in warnings(metrics)]
