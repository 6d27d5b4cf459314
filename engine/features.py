"""Pose features for alignment (NOTES 10); the score has its own points (metrics.score_points).

World joint positions by FK; per frame, the travelling root's horizontal position is
subtracted and the pose is turned about the vertical so the root's heading is zero; joints
above the root are dropped. Two clips facing or walking different ways then compare pose to
pose.
"""

from __future__ import annotations

import numpy as np

from . import quat
from .kinematics import positions, world_transforms
from .motion import GROUND, UP, Motion, from_ground, ground_part


def pose_features(motion: Motion, root: int) -> np.ndarray:
    """Root-relative, heading-normalised joint and End Site positions, (frames, points, 3).

    Units are the skeleton's (cm for Bandai).
    """
    sk = motion.skeleton
    pos = positions(motion)
    psi = quat.heading(quat.from_matrix(world_transforms(motion)[0][:, root]))
    keep = np.ones(pos.shape[1], dtype=bool)
    keep[:root] = False
    # End Sites of joints above the root are still; drop them too.
    keep[sk.n_joints :] = sk.end_parents >= root
    rel = pos[:, keep] - ground_part(pos[:, root : root + 1])
    xz = quat.rotate_ground(rel[..., GROUND], -psi[:, None])
    return from_ground(xz, rel[..., UP])


def standardise(features: list[np.ndarray], min_std: float = 1e-6) -> list[np.ndarray]:
    """z-normalise flattened features for DTW: each clip's own mean removed, a pooled scale.

    Removing each clip's mean lets a clip with another posture (a stooped elderly walk) still
    align phase to phase; the scale is pooled so that a feature one clip barely moves is not
    amplified into noise. Features that no clip moves are dropped.
    """
    flat = [f.reshape(f.shape[0], -1) for f in features]
    centred = [f - f.mean(axis=0) for f in flat]
    scale = np.sqrt(np.mean(np.concatenate(centred) ** 2, axis=0))
    keep = scale > min_std * max(scale.max(initial=0.0), 1e-300)
    return [c[:, keep] / scale[keep] for c in centred]
