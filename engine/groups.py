"""Joint groups of a skeleton: trunk (spine, neck, head), arms, legs, and the root's own DOFs.

A locomotion example's change does not generalise to every part of another motion alike: an
elderly walk's stoop (trunk) carries over to a wave, its arm swing does not belong on a waving
arm, and its stride does not belong on legs that stand (bench/RESULTS.md, "Cleanup that keeps
the poses"; in-place targets). ``analogy.py`` scales the change per group by these labels.

Legs are found from the feet (``contacts.Feet``: ankle -> knee -> hip, and everything below the
hip), arms by name (the topmost joint named like a shoulder, clavicle, collar or arm, and
everything below it), so any skeleton with recognised feet and conventional arm names works;
joints that are neither (and the legs and arms of a skeleton without recognised feet or arm
names) count as trunk.
"""

from __future__ import annotations

import re

import numpy as np

from .contacts import Feet
from .motion import Skeleton
from .represent import Layout

GROUPS = ("trunk", "arms", "legs", "root")
_ARM = re.compile(r"(shoulder|clavicle|collar|arm|elbow|wrist|hand)", re.IGNORECASE)


def _subtree(skeleton: Skeleton, top: int) -> np.ndarray:
    inside = np.zeros(skeleton.n_joints, dtype=bool)
    inside[top] = True
    for j in range(top + 1, skeleton.n_joints):  # a parent precedes its children
        p = skeleton.parents[j]
        inside[j] = p >= 0 and inside[p]
    return inside


def joint_groups(skeleton: Skeleton, feet: Feet | None) -> np.ndarray:
    """Group index (into ``GROUPS``) of every joint, (joints,): 0 trunk, 1 arms, 2 legs."""
    out = np.zeros(skeleton.n_joints, dtype=np.int64)
    for j, name in enumerate(skeleton.names):
        p = skeleton.parents[j]
        if _ARM.search(name) and (p < 0 or not _ARM.search(skeleton.names[p])):
            out[_subtree(skeleton, j)] = 1
    if feet is not None:
        for a in feet.ankles:
            knee = skeleton.parents[a]
            hip = skeleton.parents[knee] if knee >= 0 else -1
            if hip >= 0:
                out[_subtree(skeleton, int(hip))] = 2
    return out


def dof_groups(layout: Layout, feet: Feet | None) -> np.ndarray:
    """Group index (into ``GROUPS``) of every DOF column of ``layout``, (dofs,).

    The travelling root's own DOFs (its path, height and rotation, ``root.*``) are "root";
    a joint's rotation and translation DOFs take the joint's group.
    """
    by_joint = joint_groups(layout.skeleton, feet)
    index = {n: j for j, n in enumerate(layout.skeleton.names)}
    out = np.empty(layout.n_dofs, dtype=np.int64)
    for c, name in enumerate(layout.names):
        joint = name.rsplit(".", 1)[0]
        out[c] = GROUPS.index("root") if name.startswith("root.") or joint not in index else by_joint[index[joint]]
    return out
