"""A fixed-length motion descriptor per clip, and the nearest-centroid style classifier.

The descriptor is two parts, each a flat float vector:

* **content** — what the body does, whatever the style: per point below the travelling root
  (joints, then End Sites), its share of the body's motion along each axis of the root's
  heading frame (x y z: the point's RMS velocity along the axis over the whole body's,
  ``velocity_shares``) and the amplitude of its motion relative to the root in four frequency
  bands (``BANDS_HZ``: a wave and a raise of the hand move it as far, at different rates); then
  the root's forward, sideways and vertical speed, how far it turns over the clip (its net
  change of heading, rad), its |turning rate| (rad/s), and its height above the clip's lowest
  point. Lengths are divided by the body's height (``kinematics.body_height``), so an actor's
  size does not count; positions are relative to the root in a frame that turns with it, so
  where the clip stands and which way it faces do not count; statistics over time, so its
  phase does not count either. The shares say which parts move which way, not how far or how
  fast — the style's business: a tired wave and a brisk one both move the hand sideways, a
  raise moves it up (in the spirit of the relational features of Müller, Röder & Clausen 2005,
  which compare motions by what the limbs do, not by their numeric trajectories).
* **style** — how it does it (``style_features``): per joint below the root, the mean and
  spread of its local rotation as a rotation vector (radians) relative to a reference, then the
  cadence (steps/s). Local rotations below the root carry no heading or position.

Points and joints fill ``SLOTS`` slots in skeleton order (zeros beyond a small skeleton,
truncated beyond a large one), so every clip's descriptor has ``LENGTH`` values; two clips
are comparable when they share a skeleton layout. Change of definition: bump
``DESCRIPTOR_VERSION`` (the catalog records it beside every descriptor) and keep ``LENGTH``
(the index schema's fixed-size list). Version 2 replaced version 1's position spreads by the
motion shares and its mean turning rate by the net heading change (bench/RESULTS.md,
"Similar clips").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import quat
from .contacts import ContactParams, FootError, detect_contacts
from .kinematics import body_height, local_rotations, positions, world_transforms
from .motion import GROUND, UP, Motion, travelling_root

DESCRIPTOR_VERSION = "2"
SLOTS = 32  # points (content) and joints (style) per descriptor
POINT_FEATURES = 3 + 4  # share of the body's motion (x y z), amplitude in each of 4 frequency bands
ROOT_FEATURES = 6  # forward, lateral, vertical speed; net heading change; |turning rate|; root height
CONTENT_LENGTH = SLOTS * POINT_FEATURES + ROOT_FEATURES
STYLE_LENGTH = SLOTS * 6 + 1
LENGTH = CONTENT_LENGTH + STYLE_LENGTH
PARTS = {"content": slice(0, CONTENT_LENGTH), "style": slice(CONTENT_LENGTH, LENGTH)}
_P = SLOTS * POINT_FEATURES
_S = CONTENT_LENGTH
# The blocks of each part and their weights in a distance (``scaled``): a block is centred
# and divided by its RMS spread over the clips compared (``columnwise``: each column by its
# own spread, z-scores), but by no less than its floor (in the block's units), then weighted.
# Chosen on the tuning half of the Bandai developer set (bench/bench_similar.py); weight 0
# keeps a block stored but out of the distance. The heading change's floor: a drift of less
# than π/8 (22.5°) over a clip is not a turn, and in a catalog where nothing turns, z-scores
# would make such drift the largest difference of all (dataset-2's spread is 0.66 rad).
BLOCKS: dict[str, tuple[tuple[str, np.ndarray, float, bool, float], ...]] = {
    "content": (
        ("motion shares", (np.arange(_P).reshape(SLOTS, -1)[:, :3]).ravel(), 1.5, False, 0.0),
        ("frequency bands", (np.arange(_P).reshape(SLOTS, -1)[:, 3:]).ravel(), 0.5, False, 0.0),
        ("root speed", _P + np.arange(3), 0.0, False, 0.0),
        ("heading change", _P + np.array([3]), 1.0, False, np.pi / 8),
        ("turning, absolute", _P + np.array([4]), 0.0, False, 0.0),
        ("root height", _P + np.array([5]), 0.0, False, 0.0),
    ),
    "style": (("rotations and cadence", np.arange(_S, LENGTH), 1.0, True, 0.0),),
}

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


BANDS_HZ = (0.0, 1.0, 2.0, 4.0, 8.0)
SMOOTH_S = 0.1  # s, the moving average before velocities (``velocity_shares``)


def bands(x: np.ndarray, frame_time: float) -> np.ndarray:
    """Amplitude of each point's motion in the frequency bands ``BANDS_HZ``: x (frames, points, 3),
    returns (points, bands), x's units (the RMS of the band's part, the three axes together)."""
    n = len(x)
    spec = np.abs(np.fft.rfft(x - x.mean(axis=0), axis=0)) ** 2
    f = np.fft.rfftfreq(n, frame_time)
    which = np.digitize(f, BANDS_HZ) - 1
    out = np.zeros((len(BANDS_HZ) - 1, x.shape[1]))
    ok = (which >= 0) & (which < len(BANDS_HZ) - 1)
    np.add.at(out, which[ok], spec[ok].sum(axis=-1))
    return np.sqrt(2 * out.T) / n


def velocity_shares(x: np.ndarray, frame_time: float) -> np.ndarray:
    """Each point's share of the body's motion along each axis: x (frames, points, 3), returns
    (points, 3), dimensionless, of unit Euclidean norm over all points and axes (zeros when
    nothing moves): the RMS velocity of each coordinate over the whole body's.

    Velocities are differences of x smoothed by a moving average over ``SMOOTH_S`` (the
    capture's jitter, which differencing amplifies, does not count; the frame rate does not
    matter). Not from the spectrum: a clip that ends elsewhere than it starts has a jump in its
    periodic extension, whose leakage the (2πf)² weight of a derivative would make dominate.
    """
    k = int(np.clip(round(SMOOTH_S / frame_time), 1, len(x)))
    c = np.cumsum(np.concatenate([np.zeros((1, *x.shape[1:])), x]), axis=0)
    smooth = (c[k:] - c[:-k]) / k
    if len(smooth) < 2:
        return np.zeros(x.shape[1:])
    rms = np.sqrt((np.diff(smooth, axis=0) ** 2).mean(axis=0)) / frame_time
    return rms / max(float(np.sqrt((rms**2).sum())), 1e-12)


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
    per_point = np.concatenate([velocity_shares(rel, m.frame_time), bands(rel, m.frame_time)], axis=1)
    if m.n_frames > 1:
        v_root = np.einsum("fab,fb->fa", rot[:-1], np.diff(p[:, root], axis=0)) / m.frame_time / size
        turn = np.angle(np.exp(1j * np.diff(yaw))) / m.frame_time
    else:
        v_root, turn = np.zeros((1, 3)), np.zeros(1)
    height = (p[:, root, UP] - p[:, keep, UP].min()) / size
    # How far it turns, not how fast: a slow (elderly) turn and a brisk one turn as far.
    root_part = [v_root[:, gz].mean(), v_root[:, gx].mean(), np.abs(v_root[:, UP]).mean(),
                 turn.sum() * m.frame_time, np.abs(turn).mean(), height.mean()]
    return np.concatenate([_slots(per_point), root_part])


def describe(m: Motion) -> np.ndarray:
    """The clip's descriptor, (``LENGTH``,) float32: content part then style part (``PARTS``)."""
    style = style_features(m)
    k = (len(style) - 1) // 2
    style_part = np.concatenate([_slots(np.stack([style[:k], style[k:2 * k]], axis=1).reshape(-1, 6)), style[-1:]])
    return np.concatenate([content_features(m), style_part]).astype(np.float32)


def scaled(x: np.ndarray, part: str) -> np.ndarray:
    """One part of descriptors x (n, ``LENGTH``) as points whose Euclidean distances compare
    clips (n, columns of the part's weighted blocks): each block of ``BLOCKS[part]`` centred
    and divided by its RMS spread over the n clips (for a block of one column: z-scored) or its
    floor, whichever is larger, times its weight. A block that does not vary stays 0."""
    x = np.asarray(x, dtype=np.float64)
    if not len(x):
        return np.zeros((0, sum(len(c) for _, c, w, _, _ in BLOCKS[part] if w)))
    out = []
    for _, cols, weight, columnwise, floor in BLOCKS[part]:
        if weight == 0:
            continue
        b = x[:, cols]  # a copy, centred and scaled in place: at 100,000 clips each pass counts
        b -= b.mean(axis=0)
        ss = np.einsum("ij,ij->j", b, b) if columnwise else np.einsum("ij,ij->", b, b)
        b *= weight / np.maximum(np.sqrt(ss / len(b)), max(floor, 1e-9))
        out.append(b)
    return np.concatenate(out, axis=1)


def group_means(v: np.ndarray, which: np.ndarray, n_groups: int) -> np.ndarray:
    """The mean row of v (n, d) over each group (n_groups, d): ``which`` (n,) the group of each
    row, in [0, n_groups); an empty group's mean is 0. By sorted runs (``np.add.at`` is an
    unbuffered loop: seconds at 100,000 rows)."""
    out = np.zeros((n_groups, v.shape[1]))
    if not len(v):
        return out
    order = np.argsort(which, kind="stable")
    present, starts, count = np.unique(which[order], return_index=True, return_counts=True)
    out[present] = np.add.reduceat(v[order], starts, axis=0) / count[:, None]
    return out


def part_points(x: np.ndarray, by: str, groups: np.ndarray | None = None) -> np.ndarray:
    """Descriptors x (n, ``LENGTH``) as points to compare by ``by`` ("content" or "style").

    ``scaled``; for "style", each clip's style part first centred by the mean style part of its
    content group (what its style changed, not what the motion is): ``groups`` (n,) names each
    clip's content ("" where unknown: it joins the group whose mean content point is nearest
    its own; a group of one clip is centred by the mean of all). Without any group named, the
    style part is compared as it is.
    """
    if by == "content":
        return scaled(x, "content")
    x = np.array(x, dtype=np.float64)  # a copy: the style part is centred in place below
    g = np.full(len(x), "", dtype=object) if groups is None else np.asarray(groups, dtype=object)
    names, which = np.unique(g.astype(str), return_inverse=True)
    known = names != ""
    if known.any():
        lost = ~known[which]
        if lost.any():  # n x groups distances: a few groups, however many clips
            c = scaled(x, "content")
            centres = group_means(c, which, len(names))
            d2 = ((c[lost, None, :] - centres[None, known, :]) ** 2).sum(axis=-1)
            which[lost] = np.flatnonzero(known)[np.argmin(d2, axis=1)]
        style = x[:, PARTS["style"]]
        means = group_means(style, which, len(names))
        size = np.bincount(which, minlength=len(names))
        means[size < 2] = style.mean(axis=0)  # a clip alone in its group: nothing to centre it by
        x[:, PARTS["style"]] -= means[which]
    return scaled(x, "style")


def nearest(points: np.ndarray, query: np.ndarray, k: int) -> np.ndarray:
    """Indices of the k rows of points (n, d) nearest the query (d,), nearest first (ties by
    index): brute force, one pass of squared distances and a partial sort."""
    d2 = distances2(points, query)
    k = min(k, len(d2))
    part = np.argpartition(d2, k - 1)[:k] if k < len(d2) else np.arange(len(d2))
    return part[np.lexsort((part, d2[part]))]


def distances2(points: np.ndarray, query: np.ndarray, norms2: np.ndarray | None = None) -> np.ndarray:
    """Squared Euclidean distances (n,) of rows of points (n, d) to query (d,), as
    |p|² − 2 p·q + |q|² (one matrix-vector product); ``norms2``: the rows' |p|², if known.
    Clipped at 0 (rounding)."""
    if norms2 is None:
        norms2 = np.einsum("nd,nd->n", points, points)
    q = np.asarray(query, dtype=points.dtype)
    return np.maximum(norms2 - 2.0 * (points @ q) + float(q @ q), 0.0)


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
