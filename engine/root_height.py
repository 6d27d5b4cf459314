"""How far the footskate cleanup (§3.7, ``footskate.py``) moves the root up or down where a
planted foot joint is out of its leg's reach: the least vertical shift that brings every one
within reach (``_root_shift``), smoothed over time so the root glides (``_envelope``)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from scipy.ndimage import maximum_filter1d, uniform_filter1d

from .contacts import Contacts
from .kinematics import local_translations, world_transforms
from .motion import GROUND, UP, Motion, travelling_root

if TYPE_CHECKING:
    from .footskate import CleanupParams


def root_height(
    motion: Motion,
    contacts: Contacts,
    legs: list[tuple[int, int, int, int]],
    targets: np.ndarray,
    active: np.ndarray,
    pinned: np.ndarray,
    ease: int,
    params: CleanupParams,
) -> tuple[np.ndarray, np.ndarray]:
    """The root's vertical shift (frames,), skeleton units, where a planted joint is out of its
    leg's reach (0 where none is, or without ``params.root``), and the world up axis in the
    root's parent frame (frames, 3), where its translation lives. Moves ``targets`` of the
    joints that are not held with the root, in place."""
    sk, feet, n = motion.skeleton, contacts.feet, motion.n_frames
    wr, wp = world_transforms(motion)
    ltr = local_translations(motion)
    hip_of = np.zeros(feet.n_points, dtype=np.int64)
    reach = np.full((n, feet.n_points), np.inf)
    for i, h, k, a in legs:
        straight = np.linalg.norm(ltr[0, k]) + np.linalg.norm(ltr[0, a])
        for p in np.flatnonzero(feet.leg == i):
            j = feet.joints[p]
            hip_of[p] = h
            # The toe's reach adds the foot (the ankle's angle is free).
            limit = straight + (np.linalg.norm(ltr[0, j]) if j != a else 0.0)
            ext = np.linalg.norm(wp[:, j] - wp[:, h], axis=-1)
            # Near a straight knee a small reach costs a large bend: each frame may extend only
            # part of the way it has left, and never beyond the clip's own largest extension.
            reach[:, p] = np.minimum(ext.max(), ext + params.reach * (limit - ext))
    root = travelling_root(sk, [motion])
    up_local = np.zeros((n, 3))
    up_local[:, UP] = 1.0
    if sk.parents[root] >= 0:
        up_local = np.einsum("fba,fb->fa", wr[:, sk.parents[root]], up_local)
    cols = sk.position_columns[root]
    needed_axes = np.abs(up_local).max(axis=0) > 1e-12
    shift = np.zeros(n)
    if params.root and legs and np.all(cols[needed_axes] >= 0):
        limit = params.max_root_shift * contacts.ground.scale
        need = np.clip(_root_shift(targets, active, wp[:, hip_of], reach), -limit, limit)
        shift = _envelope(need, ease)
        # A foot that is not held follows the root down (or up), in proportion: otherwise a
        # straight swing leg would have to bend a lot to keep its foot where it was.
        targets[..., UP] += np.where(active, (1.0 - pinned) * shift[:, None], 0.0)
    return shift, up_local


def _root_shift(targets: np.ndarray, active: np.ndarray, hip: np.ndarray, reach: np.ndarray) -> np.ndarray:
    """Smallest vertical root shift (frames,) that brings every active target within reach.

    Parameters
    ----------
    targets : (frames, points, 3); active : (frames, points) bool
    hip : (frames, points, 3)
        Position of the hip of each point's leg.
    reach : (frames, points) or (points,)
        Largest hip-to-point distance allowed.

    For each point, shifting the hip by h along +Y keeps |target - hip - h ŷ| <= reach for h in
    [d_y - s, d_y + s], s = sqrt(reach² - |d_xz|²); the shift nearest 0 in the intersection of
    these intervals is taken (their midpoint when they do not meet). Points out of reach
    along the ground (|d_xz| > reach) do not count.
    """
    d = targets - hip
    dx, dz = d[..., GROUND[0]], d[..., GROUND[1]]
    s2 = reach**2 - dx**2 - dz**2
    # A target out of reach along the ground cannot be helped by moving the hip up or down
    # (the nearest it could come is with the hip at the target's height): leave it to the IK.
    use = active & (s2 > 0.0)
    s = np.sqrt(np.maximum(s2, 0.0))
    lo = np.where(use, d[..., UP] - s, -np.inf).max(axis=1)
    hi = np.where(use, d[..., UP] + s, np.inf).min(axis=1)
    h = np.clip(0.0, lo, hi)
    clash = lo > hi
    h[clash] = 0.5 * (lo[clash] + hi[clash])
    return np.where(np.isfinite(h), h, 0.0)


def _envelope(need: np.ndarray, half: int) -> np.ndarray:
    """A smooth curve at least as far from 0 as ``need`` (frames,), of the same sign.

    The largest need within ``half`` frames, averaged over the same window: each frame's own
    need lies in every window averaged at it, so the result never falls short, and the root
    glides instead of following the per-frame need's kinks.
    """
    if half <= 0 or not need.any():
        return need
    size = 2 * half + 1
    out = np.zeros_like(need)
    for sign in (-1.0, 1.0):
        part = np.maximum(sign * need, 0.0)
        if part.any():
            out += sign * uniform_filter1d(maximum_filter1d(part, size, mode="nearest"), size, mode="nearest")
    # Where lowering and raising needs meet they cancel in part; keep each frame's own need.
    return np.where(np.abs(out) >= np.abs(need), out, need)
