"""The root follows the planted feet along the ground, before the feet are pinned (§3.7).

B''s path and B''s legs come from different places: the root's ground motion is B's path
changed by the examples (an elderly walk's slower pace), the legs' stride is B's stride
changed by the model. Where the two disagree, a foot that B had planted slides along the
ground by the difference, up to 4 cm per frame on the Bandai turning walks. Pinning such a
foot where B' has it on average (``footskate.cleanup``) then asks the legs to stretch and bend
by tens of degrees, and the root to drop by the most it may, which costs the turning walks
most of their pose gain (bench/RESULTS.md, "Cleanup that keeps the poses").

Here the root is moved instead: on every frame step inside a contact, the root's ground
motion loses the mean ground motion of the planted foot joints (so a single planted foot
stands still exactly), smoothed over a short window so the root's speed changes gently.
The path then agrees with the legs, as a captured one does; what is left for the leg IK is
the small slip of the foot rolling and of two feet that disagree in double support. Only the
root's horizontal position channels change; poses, heights and headings are untouched, and
B' starts where B' started.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import uniform_filter1d

from .contacts import UP, Contacts
from .kinematics import world_transforms
from .motion import Motion
from .represent import travelling_root


def glide_offsets(pos: np.ndarray, mask: np.ndarray, share: float = 1.0, smooth: int = 0) -> np.ndarray:
    """Horizontal root offsets (frames, 3) that keep planted foot joints still.

    Parameters
    ----------
    pos : ndarray, (frames, points, 3)
        World positions of the foot joints, skeleton units.
    mask : ndarray of bool, (frames, points)
        Where each foot joint is planted.
    share : float in [0, 1]
        Fraction of the planted joints' ground motion the root takes over.
    smooth : int
        Half-width, frames, of the moving average applied to the per-step correction.

    Returns
    -------
    ndarray, (frames, 3)
        Offset to add to every joint's world position on each frame (Y is 0; frame 0 is 0).
    """
    n = pos.shape[0]
    out = np.zeros((n, 3))
    if n < 2 or share == 0.0:
        return out
    step = np.diff(pos, axis=0)  # (frames - 1, points, 3)
    both = (mask[1:] & mask[:-1]).astype(float)
    count = both.sum(axis=1)
    corr = -(step * both[..., None]).sum(axis=1) / np.maximum(count, 1.0)[:, None]
    corr[:, UP] = 0.0
    if smooth > 0:
        corr = uniform_filter1d(corr, 2 * smooth + 1, axis=0, mode="constant")
    out[1:] = share * np.cumsum(corr, axis=0)
    return out


def glide_root(motion: Motion, contacts: Contacts, share: float = 1.0, smooth: int = 0) -> tuple[Motion, np.ndarray]:
    """``motion`` with its travelling root's ground path following the planted feet.

    Parameters
    ----------
    motion : Motion
    contacts : Contacts
        On this clip's timeline.
    share, smooth
        See ``glide_offsets``.

    Returns
    -------
    motion : Motion
        Same skeleton and frames; only the travelling root's X/Z position channels differ.
        Returned as is when the root has no position channels for the ground axes.
    offsets : ndarray, (frames, 3)
        The world offsets applied, skeleton units (zeros when nothing was changed).
    """
    sk = motion.skeleton
    wr, wp = world_transforms(motion)
    off = glide_offsets(wp[:, contacts.feet.joints], contacts.mask, share, smooth)
    root = travelling_root(sk, [motion])
    cols = sk.position_columns[root]
    # The root's translation lives in its parent's frame: world offsets rotated into it.
    local = off if sk.parents[root] < 0 else np.einsum("fba,fb->fa", wr[:, sk.parents[root]], off)
    needed = np.abs(local).max(axis=0) > 1e-12
    if not needed.any() or np.any(cols[needed] < 0):
        return motion, np.zeros_like(off)
    ch = motion.channels.copy()
    have = cols >= 0
    ch[:, cols[have]] += local[:, have]
    return motion.with_channels(ch), off
