"""How much of the examples' change each joint of B takes, by how alike B and A move there.

The model is fitted on A; where B moves a joint as A does (a turning walk's legs against a
walk's) the change carries over, where B does something else with it (a waving arm against a
walking arm, legs that stand against legs that stride) it does not, and transferring it there
only adds error. Per joint, the mismatch is

    z = max over the joint's DOFs of  |log(sd_B / sd_A)|

(sd the DOF's spread over the clip, floored: 0.02 rad, 0.5 units for translations): how much
more or less B moves the joint than A. Adding the difference of means (a posture B holds
that A does not) gated too much: it lowered the median gain on locomotion (tuning half,
1.136 -> 1.099 at σ = 2), while the spread alone raised it on every group. The joint takes the share
``exp(−z² / (2 σ²))`` of the change: B̃' = B + k·(a·B + b − B). The travelling root's DOFs
count as one joint. Off by default (``AnalogyConfig.gate = None``): on the benchmark's tuning
half σ = 2 raised the median gain (1.106 -> 1.118) and the share at least as good as the
offset (66% -> 79%) but B' was recognised as the target style less often (74% -> 64%), and
no σ or restriction to some joints kept the style (bench/RESULTS.md, "Cleanup that keeps
the poses").
"""

from __future__ import annotations

import numpy as np

from .represent import Layout

_FLOOR_ANGLE = 0.02  # rad
_FLOOR_LENGTH = 0.5  # skeleton units


def mismatch(xa: list[np.ndarray], xb: np.ndarray, layout: Layout) -> np.ndarray:
    """Per-DOF mismatch z of B against the A examples (dofs,), each DOF carrying its joint's
    largest (see the module docstring).

    Parameters
    ----------
    xa : list of ndarray, each (frames_a, dofs)
        The A examples' DOF matrices on their own timelines.
    xb : ndarray, (frames_b, dofs)
    layout : Layout
    """
    a = np.concatenate(xa, axis=0)
    floor = np.where(layout.angular, _FLOOR_ANGLE, _FLOOR_LENGTH)
    sd_a = np.maximum(a.std(axis=0), floor)
    sd_b = np.maximum(xb.std(axis=0), floor)
    z = np.abs(np.log(sd_b / sd_a))
    _, joint = np.unique([n.rsplit(".", 1)[0] for n in layout.names], return_inverse=True)
    worst = np.zeros(joint.max() + 1)
    np.maximum.at(worst, joint, z)  # z >= 0
    return worst[joint]


def shares(xa: list[np.ndarray], xb: np.ndarray, layout: Layout, sigma: float) -> np.ndarray:
    """Share of the change each DOF takes, in (0, 1], (dofs,)."""
    return np.exp(-0.5 * (mismatch(xa, xb, layout) / sigma) ** 2)
