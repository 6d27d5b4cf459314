"""How close a motion is to another, in skeleton units (NOTES, "How a result is scored").

Both clips become root-relative, heading-normalised joint positions (``features.py``), are
aligned by DTW on those poses (slope widened as needed), and the per-joint Euclidean
distances are averaged along the path. World positions are deliberately not compared:
captures start at arbitrary spots.
"""

from __future__ import annotations

import numpy as np

from .align import dtw, required_slope
from .features import pose_features
from .motion import Motion
from .represent import travelling_root


def pose_distance(p: Motion, q: Motion) -> float:
    """Mean per-joint distance between two clips after DTW, skeleton units (cm for Bandai)."""
    p.skeleton.check_same_topology(q.skeleton, f"{p.name} vs {q.name}")
    root = travelling_root(p.skeleton, [p, q])
    fp, fq = pose_features(p, root), pose_features(q, root)
    al = dtw(fp.reshape(len(fp), -1), fq.reshape(len(fq), -1), slope=required_slope(len(fp), len(fq)))
    return float(np.linalg.norm(fp[al.path_x] - fq[al.path_y], axis=-1).mean())


def gain(b: Motion, b_prime: Motion, truth: Motion) -> float:
    """d(B, truth) / d(B', truth): above 1 when B' came closer to the captured truth than B."""
    return pose_distance(b, truth) / pose_distance(b_prime, truth)
