"""A fixed-length motion descriptor per clip, and the nearest-centroid style classifier.

The descriptor is two parts, each a flat float vector:

* **content** — what the body does, whatever the style: per point below the travelling root
  (joints, then End Sites), the mean and spread over time of its position relative to the root
  in the root's heading frame, and the spread of its velocity in that frame; then the root's
  ground speed, vertical speed, turning rate and height. Lengths are divided by the body's
  height (``kinematics.body_height``), so an actor's size does not count; positions are
  relative to the root in a frame that turns with it, so where the clip stands and which way
  it faces do not count; statistics over time, so its length and phase do not count either.
* **style** — how it does it (``style_features``): per joint below the root, the mean and
  spread of its local rotation as a rotation vector (radians) relative to a reference, then the
  cadence (steps/s). Local rotations below the root carry no heading or position.

Points and joints fill ``SLOTS`` slots in skeleton order (zeros beyond a small skeleton,
truncated beyond a large one), so every clip's descriptor has ``LENGTH`` values; two clips
are comparable when they share a skeleton layout. Change of definition: bump
``DESCRIPTOR_VERSION`` (the catalog records it beside every descriptor).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import quat
from .contacts import ContactParams, FootError, detect_contacts
from .kinematics import body_height, local_rotations, positions, world_transforms
from .motion import GROUND, UP, Motion, travelling_root

DESCRIPTOR_VERSION = "1"
SLOTS = 32  # points (content) and joints (style) per descriptor
POINT_FEATURES = 9  # position mean (3), position spread (3), velocity spread (3)
ROOT_FEATURES = 6  # forward, lateral, vertical speed; turning rate; |turning rate|; root height
CONTENT_LENGTH = SLOTS * POINT_FEATURES + ROOT_FEATURES
STYLE_LENGTH = SLOTS * 6 + 1
LENGTH = CONTENT_LENGTH + STYLE_LENGTH
PARTS = {"content": slice(0, CONTENT_LENGTH), "style": slice(CONTENT_LENGTH, LENGTH)}

# Contacts for cadence by height alone: a sliding foot fails the speed test, so a B' that slides
# would seem to take no steps at all.
HEIGHT_ONLY = ContactParams(speed_enter=np.inf, speed_stay=np.inf)


def cadence(m: Motion) -> float:
    """Steps per second: new ankle contacts (by height, on the clip's own floor) over its
    duration; 0 for a skeleton without feet."""
    try:
        c = detect_contacts(m, params=HEIGHT_ONLY)
    except FootError:
        return 0.0
    ankles = [k for k, p in enumerate(c.feet.part) if p == "ankle"]
    mask = c.mask[:, ankles]
    return float((mask[1:] & ~mask[:-1]).sum() / m.duration)


def style_features(m: Motion, reference: np.ndarray | None = None, joints: np.ndarray | None = None) -> np.ndarray:
    """Per-joint rotation-vector means and spreads, radians, then cadence (steps/s).

    Parameters
    ----------
    m : Motion
    reference : (len(joints), 4) quaternions, optional
        Each joint's rotation is taken relative to it (so that no component sits near |r| = π
        for a reference close to the motion); the identity (the rest pose) by default.
    joints : int array, optional
        The joints measured; those below the travelling root by default.

    Returns
    -------
    (len(joints) * 6 + 1,) float64: all means (joint-major, x y z), all spreads, cadence.
    """
    if joints is None:
        joints = np.arange(travelling_root(m.skeleton, [m]) + 1, m.skeleton.n_joints)
    if reference is None:
        reference = np.tile([1.0, 0.0, 0.0, 0.0], (len(joints), 1))
    v = quat.relative_rotvec(reference, local_rotations(m)[:, joints]).reshape(m.n_frames, -1)
    return np.concatenate([v.mean(axis=0), v.std(axis=0), [cadence(m)]])


def _slots(x: np.ndarray) -> np.ndarray:
    """Per-item rows (items, k) into ``SLOTS`` rows, zero-padded or truncated, flattened."""
    out = np.zeros((SLOTS, x.shape[1]))
    n = min(SLOTS, x.shape[0])
    out[:n] = x[:n]
    return out.ravel()


def heading(m: Motion, root: int) -> np.ndarray:
    """The root's heading per frame, radians (frames,): the angle on the ground of its local
    z axis (any body-fixed axis would do: only changes of heading and frames relative to it
    are used)."""
    axis = world_transforms(m)[0][:, root, :, 2]
    g = axis[:, GROUND]
    return np.arctan2(g[:, 0], g[:, 1])


def content_features(m: Motion) -> np.ndarray:
    """The content part (``CONTENT_LENGTH``,): see the module docstring. Lengths in body
    heights, times in seconds."""
    sk = m.skeleton
    root = travelling_root(sk, [m])
    size = max(body_height(m, from_root=True), 1e-9)
    p = positions(m)
    keep = np.zeros(p.shape[1], dtype=bool)
    keep[root + 1 : sk.n_joints] = True
    keep[sk.n_joints :] = sk.end_parents >= root
    yaw = heading(m, root)
    c, s = np.cos(yaw), np.sin(yaw)
    # Rotation about UP by -yaw, per frame: the heading frame's (side, up, forward) axes.
    rot = np.zeros((m.n_frames, 3, 3))
    rot[:, UP, UP] = 1.0
    gx, gz = GROUND
    rot[:, gx, gx], rot[:, gx, gz] = c, -s
    rot[:, gz, gx], rot[:, gz, gz] = s, c
    rel = np.einsum("fab,fpb->fpa", rot, p[:, keep] - p[:, root : root + 1]) / size
    vel = np.diff(p[:, keep], axis=0) / m.frame_time / size if m.n_frames > 1 else np.zeros((1, keep.sum(), 3))
    vel = np.einsum("fab,fpb->fpa", rot[: len(vel)], vel)
    per_point = np.concatenate([rel.mean(axis=0), rel.std(axis=0), vel.std(axis=0)], axis=1)
    if m.n_frames > 1:
        v_root = np.einsum("fab,fb->fa", rot[:-1], np.diff(p[:, root], axis=0)) / m.frame_time / size
        turn = np.angle(np.exp(1j * np.diff(yaw))) / m.frame_time
    else:
        v_root, turn = np.zeros((1, 3)), np.zeros(1)
    height = (p[:, root, UP] - p[:, keep, UP].min()) / size
    root_part = [v_root[:, gz].mean(), v_root[:, gx].mean(), np.abs(v_root[:, UP]).mean(), turn.mean(),
                 np.abs(turn).mean(), height.mean()]
    return np.concatenate([_slots(per_point), root_part])


def describe(m: Motion) -> np.ndarray:
    """The clip's descriptor, (``LENGTH``,) float32: content part then style part (``PARTS``)."""
    style = style_features(m)
    k = (len(style) - 1) // 2
    style_part = np.concatenate([_slots(np.stack([style[:k], style[k:2 * k]], axis=1).reshape(-1, 6)), style[-1:]])
    return np.concatenate([content_features(m), style_part]).astype(np.float32)


def zscore(x: np.ndarray) -> np.ndarray:
    """Columns of x (n, d) scaled to unit spread over the rows (a constant column stays 0 after
    centring; the scale floor keeps it finite)."""
    x = np.asarray(x, dtype=np.float64)
    return (x - x.mean(axis=0)) / np.maximum(x.std(axis=0), 1e-9)


@dataclass(frozen=True)
class Centroids:
    """Nearest centroid of z-scored features: the style classifier (bench/quality.py, the
    catalog's style score). Features are centred by the caller (by the clip's content) first.

    Attributes
    ----------
    labels : the classes, sorted
    scale : (d,) the training features' spread per column (floored at 1e-9)
    centres : (classes, d) each class's mean training feature, divided by ``scale``
    """

    labels: tuple[str, ...]
    scale: np.ndarray
    centres: np.ndarray

    @classmethod
    def fit(cls, x: np.ndarray, y: list[str]) -> Centroids:
        """From training features x (n, d), centred, and their labels (n)."""
        x = np.asarray(x, dtype=np.float64)
        ys = np.asarray(y)
        labels = tuple(sorted(set(y)))
        scale = np.maximum(x.std(axis=0), 1e-9)
        centres = np.array([x[ys == s].mean(axis=0) / scale for s in labels])
        return cls(labels, scale, centres)

    def distances(self, f: np.ndarray) -> np.ndarray:
        """Distance of features f (..., d) to every class centre, (..., classes), in training spreads."""
        z = np.asarray(f, dtype=np.float64) / self.scale
        return np.linalg.norm(z[..., None, :] - self.centres, axis=-1)

    def predict(self, f: np.ndarray) -> str:
        """The nearest class of one clip's (centred) features f (d,)."""
        return self.labels[int(np.argmin(self.distances(f)))]
