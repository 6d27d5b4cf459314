"""How much each example pair counts for a target, frame by frame and joint by joint, and how
far to trust the examples at all (README, "Quality, measured honestly": how far to trust the
examples follows from how well they match the target).

A library's example set holds a style captured for several kinds of motion; a target should
learn from the pairs that move as it does, where they do. After A_k is aligned to B (§3.2),
each B frame t sees the A_k frame the path matched to it. The mismatch of pair k at t for a
joint j is the RMS distance between A_k's and B's points below j (j itself, its descendants
and their End Sites), root-relative and heading-normalised (``features.pose_features``), in
body heights, smoothed over ``SMOOTH_S`` seconds:

    r_k(t, j) = sqrt(mean over points p below j of |P_A_k(s_k(t), p) − P_B(t, p)|²) / height

A joint's rotation moves exactly those points, so a walk pair may inform a turn's legs while a
wave pair informs a raise's arms. The travelling root's DOFs (heading, tilt, height, steps)
take every point.

How a joint moves over the whole clip says what kind of motion it is doing, whatever the
alignment: legs that stride against legs that stand, an arm that waves against one that
swings. The spread mismatch of pair k for joint j compares the RMS speeds of the same points
(root-relative, body heights per second, floored at ``SPEED_FLOOR``):

    z_k(j) = sqrt(mean over points p below j of log(v_B(p) / v_A_k(p))²)

(walks against other walk takes and turns: 0.07–0.15 at the root; against a run 1.2; against
waves and raises 1.7–1.9, on the Bandai developer set).

* Weights (Xia et al. 2015 build local models from the nearest examples of each pose; here
  the nearness is per frame and joint, and the paper's smooth a(t), b(t) is fitted on it):
  w_k(t, j) ∝ exp(−(r_k(t, j) / σ)² − (z_k(j) / ζ)²), normalised over the pairs. A pair whose
  mean weight stays below ``LEAVE_OUT`` is left out of the target's fit and named in its
  diagnostics.
* Trust: c(t, j) = exp(−(z̄(t, j) / τ)²), z̄ = Σ_k w_k z_k: 1 when B is one of the A
  (``A : A' :: A`` gives A'), falling as the best pairs move unlike B. The fitted model is
  pulled toward the constant offset by 1 − c (``model.fit``), B''s path toward B's own and
  the retiming toward B's own timing (``analogy.py``). The per-frame mismatch r is left out of
  the trust: it also measures how well two clips with different numbers of steps could be
  aligned end to end, which says nothing of whether the change carries over.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d

from .motion import Skeleton
from .represent import Layout
from .warp import interpolate

# Mismatches are smoothed over this much time (seconds, the σ of a Gaussian): weights that
# jump from frame to frame would make a(t), b(t) jump where the smoothness terms cannot follow.
SMOOTH_S = 0.2
# A pair whose mean weight over the frames and joints is below this leaves the fit: its share
# would be noise (1/50 of the target's fit), and the fit is cheaper without it.
LEAVE_OUT = 0.02
# Below this RMS speed (body heights per second) a point counts as still: the log ratio of two
# near-still points is noise.
SPEED_FLOOR = 0.05


@dataclass(frozen=True)
class Relevance:
    """Per-pair weights and the trust in the examples, on B's timeline, per DOF column.

    Attributes
    ----------
    weights : ndarray, (pairs, frames, dofs)
        w_k(t, d) >= 0, summing to 1 over the pairs at every (t, d); 0 for a pair left out.
    trust : ndarray, (frames, dofs)
        c(t, d) in (0, 1].
    mismatch : ndarray, (pairs,)
        Each pair's median r_k over frames and joints, body heights.
    spread : ndarray, (pairs,)
        Each pair's z_k at the root (the whole body), dimensionless.
    """

    weights: np.ndarray
    trust: np.ndarray
    mismatch: np.ndarray
    spread: np.ndarray

    @property
    def pair_weights(self) -> np.ndarray:
        """Each pair's share of the fit, its weight averaged over frames and DOFs (pairs,),
        summing to 1."""
        w = self.weights.mean(axis=(1, 2))
        return w / w.sum()

    @property
    def left_out(self) -> list[int]:
        return [int(k) for k in np.flatnonzero(self.weights.max(axis=(1, 2)) == 0.0)]

    def trust_of(self, columns: np.ndarray) -> float:
        """The mean trust over frames of the given DOF columns (a boolean mask or indices)."""
        return float(self.trust[:, columns].mean())


def point_joints(skeleton: Skeleton, root: int) -> np.ndarray:
    """The joint each point of ``features.pose_features`` belongs to (an End Site: its parent
    joint), (points,)."""
    joints = np.arange(root, skeleton.n_joints)
    ends = skeleton.end_parents[skeleton.end_parents >= root]
    return np.concatenate([joints, ends]).astype(np.int64)


def below(skeleton: Skeleton, points: np.ndarray) -> np.ndarray:
    """Which points lie below each joint (the joint itself or a descendant), (joints, points)
    booleans. A parent precedes its children in a BVH, so one pass from the top suffices."""
    n = skeleton.n_joints
    anc = np.eye(n, dtype=bool)  # anc[j, i]: j is i or an ancestor of i
    for i in range(n):
        p = skeleton.parents[i]
        if p >= 0:
            anc[:, i] |= anc[:, p]
    return anc[:, points]


def dof_joints(layout: Layout) -> np.ndarray:
    """The joint whose points decide each DOF column's weights (the root for its own block),
    (dofs,)."""
    root = np.full(layout.root_dofs.stop - layout.root_dofs.start, layout.root)
    rot = np.repeat(layout.rot_joints, 3)
    trans = np.repeat(layout.trans_joints, 3)
    return np.concatenate([root, rot, trans]).astype(np.int64)


def mismatch(
    pose_a: np.ndarray, times: np.ndarray, pose_b: np.ndarray, members: np.ndarray, height: float, fps: float
) -> np.ndarray:
    """r_k(t, j) of one pair (module docstring), (frames of B, joints).

    Parameters
    ----------
    pose_a : ndarray, (frames of A, points, 3)
        A's points, ``features.pose_features``.
    times : ndarray, (frames of B,)
        The A frame (fractional) the alignment gives each B frame.
    pose_b : ndarray, (frames of B, points, 3)
    members : ndarray of bool, (joints, points)
        ``below``.
    height : float
        B's body height, skeleton units.
    fps : float
        B's frame rate, for the smoothing.
    """
    n_b, n_p, _ = pose_b.shape
    on_b = interpolate(pose_a.reshape(pose_a.shape[0], -1), times).reshape(n_b, n_p, 3)
    sq = ((on_b - pose_b) ** 2).sum(axis=2) / height**2  # (frames, points)
    count = np.maximum(members.sum(axis=1), 1)
    per_joint = sq @ members.T.astype(float) / count  # (frames, joints)
    if n_b > 1:
        per_joint = gaussian_filter1d(per_joint, SMOOTH_S * fps, axis=0, mode="nearest")
    return np.sqrt(np.maximum(per_joint, 0.0))


def point_speeds(points: np.ndarray, height: float, fps: float) -> np.ndarray:
    """RMS speed of each point over the clip, body heights per second, (points,).

    Parameters
    ----------
    points : ndarray, (frames, points, 3)
        ``features.pose_features``.
    """
    if points.shape[0] < 2:
        return np.zeros(points.shape[1])
    v = np.diff(points, axis=0) * (fps / height)
    return np.sqrt((v**2).sum(axis=2).mean(axis=0))


def spread_mismatch(speeds_a: np.ndarray, speeds_b: np.ndarray, members: np.ndarray) -> np.ndarray:
    """z_k(j) of one pair (module docstring), (joints,)."""
    lz = np.log(np.maximum(speeds_b, SPEED_FLOOR) / np.maximum(speeds_a, SPEED_FLOOR)) ** 2
    return np.sqrt(members.astype(float) @ lz / np.maximum(members.sum(axis=1), 1))


def relevance(
    r: np.ndarray, z: np.ndarray, columns: np.ndarray, root: int, sigma: float, zeta: float, tau: float
) -> Relevance:
    """Weights and trust from the pairs' mismatches (module docstring).

    Parameters
    ----------
    r : ndarray, (pairs, frames, joints)
        ``mismatch`` of every pair, body heights.
    z : ndarray, (pairs, joints)
        ``spread_mismatch`` of every pair.
    columns : ndarray of int, (dofs,)
        ``dof_joints``: the joint each DOF column takes its mismatch from.
    root : int
        The travelling root joint.
    sigma, zeta, tau : float
        Widths of the weights' kernels on r (body heights) and z, and of the trust's on z (> 0).
    """
    rd = r[:, :, columns]  # (pairs, frames, dofs)
    zd = z[:, None, columns]  # (pairs, 1, dofs)
    logits = -((rd / sigma) ** 2) - (zd / zeta) ** 2
    w = np.exp(logits - logits.max(axis=0, keepdims=True))
    w /= w.sum(axis=0, keepdims=True)
    share = w.mean(axis=(1, 2))
    out = share < LEAVE_OUT
    if out.all():  # never leave every pair out: the best one stays
        out[np.argmax(share)] = False
    w[out] = 0.0
    w /= w.sum(axis=0, keepdims=True)
    zbar = (w * zd).sum(axis=0)
    trust = np.exp(-((zbar / tau) ** 2))
    return Relevance(weights=w, trust=trust, mismatch=np.median(r, axis=(1, 2)), spread=z[:, root].copy())
