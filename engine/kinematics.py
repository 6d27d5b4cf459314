"""Local transforms from BVH channels, forward kinematics, and the way back to channels.

Conventions: rotation matrices act on column vectors, a joint's world rotation is
``R_world[parent] @ R_local``, and its world position is
``p_world[parent] + R_world[parent] @ t_local``. Angles in BVH channels are degrees.
"""

from __future__ import annotations

import warnings

import numpy as np

from . import quat
from .motion import AXIS, UP, Motion, Skeleton, travelling_root


def local_rotations(motion: Motion) -> np.ndarray:
    """Each joint's rotation in its parent's frame, (frames, joints, 3, 3), shared: copy before changing.

    BVH Euler angles are intrinsic in the order the channels are listed, per joint (NOTES 8).
    """
    return motion.derived("local_rotations", _local_rotations)


def _local_rotations(motion: Motion) -> np.ndarray:
    sk = motion.skeleton
    n, nj = motion.n_frames, sk.n_joints
    out = np.broadcast_to(np.eye(3), (n, nj, 3, 3)).copy()
    # Group joints by how many rotation channels they have so each product is one einsum.
    by_count: dict[int, list[int]] = {}
    for j, order in enumerate(sk.rotation_orders):
        if order:
            by_count.setdefault(len(order), []).append(j)
    for count, joints in by_count.items():
        cols = np.stack([sk.rotation_columns[j] for j in joints])  # (k, count)
        axes = np.array([[AXIS[a] for a in sk.rotation_orders[j]] for j in joints])
        ang = np.deg2rad(motion.channels[:, cols])  # (frames, k, count)
        # Explicit width, not -1: reshape(0, -1) is ambiguous and fails for a zero-frame clip.
        flat = ang.reshape(n, len(joints) * count)
        mats = quat.axis_matrices(axes.reshape(-1), flat).reshape(n, len(joints), count, 3, 3)
        r = mats[:, :, 0]
        for m in range(1, count):
            r = r @ mats[:, :, m]
        out[:, joints] = r
    return out


def local_translations(motion: Motion) -> np.ndarray:
    """Each joint's translation in its parent's frame, (frames, joints, 3), skeleton units (shared: copy
    before changing).

    Position channels replace the OFFSET on that axis; they are not added to it (NOTES 8).
    """
    return motion.derived("local_translations", _local_translations)


def _local_translations(motion: Motion) -> np.ndarray:
    sk = motion.skeleton
    out = np.broadcast_to(sk.offsets, (motion.n_frames, sk.n_joints, 3)).copy()
    for j, cols in enumerate(sk.position_columns):
        have = cols >= 0
        if have.any():
            out[:, j, have] = motion.channels[:, cols[have]]
    return out


def forward_kinematics(
    skeleton: Skeleton, rotations: np.ndarray, translations: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """World rotations and positions of every joint.

    Parameters
    ----------
    rotations : ndarray, (frames, joints, 3, 3)
        Local rotations.
    translations : ndarray, (frames, joints, 3)
        Local translations, skeleton units.

    Returns
    -------
    world_rot : ndarray, (frames, joints, 3, 3)
    world_pos : ndarray, (frames, joints, 3)
    """
    n, nj = translations.shape[:2]
    wr = np.empty((n, nj, 3, 3))
    wp = np.empty((n, nj, 3))
    # A prefix of the joints (parents precede children) is enough for the root's transform.
    for j, p in enumerate(skeleton.parents[:nj]):
        if p < 0:
            wr[:, j] = rotations[:, j]
            wp[:, j] = translations[:, j]
        else:
            wr[:, j] = wr[:, p] @ rotations[:, j]
            wp[:, j] = wp[:, p] + np.einsum("fab,fb->fa", wr[:, p], translations[:, j])
    return wr, wp


def world_transforms(motion: Motion) -> tuple[np.ndarray, np.ndarray]:
    """World rotations (frames, joints, 3, 3) and positions (frames, joints, 3) of all joints."""
    return motion.derived(
        "world", lambda m: forward_kinematics(m.skeleton, local_rotations(m), local_translations(m))
    )


def positions(motion: Motion) -> np.ndarray:
    """World positions of all joints then all End Sites, (frames, joints + end_sites, 3)."""
    sk = motion.skeleton
    wr, wp = world_transforms(motion)
    if sk.end_parents.size == 0:
        return wp
    ends = wp[:, sk.end_parents] + np.einsum("feab,eb->fea", wr[:, sk.end_parents], sk.end_offsets)
    return np.concatenate([wp, ends], axis=1)


def vertical_extent(points: np.ndarray) -> float:
    """Mean over frames of the height spanned by points (frames, points, 3) along ``UP``
    (their units): the one measure of a body's size."""
    y = np.asarray(points)[..., UP]
    return float(np.mean(y.max(axis=1) - y.min(axis=1)))


def body_height(motion: Motion, from_root: bool = False) -> float:
    """Mean vertical extent of the body over the clip (skeleton units): the scale for tolerances.

    Parameters
    ----------
    from_root : bool
        Only the travelling root and what hangs below it (joints and End Sites): a still helper
        joint above the root (Bandai's ``joint_Root``, at the origin) is not body, and counting
        it makes the size depend on where the clip stands. The contact thresholds use this;
        the analogy's tolerances and travel test the whole skeleton (its defaults were tuned so).
    """
    p = positions(motion)
    if from_root:
        sk = motion.skeleton
        root = travelling_root(sk, [motion])
        keep = np.zeros(sk.n_joints + sk.end_parents.size, dtype=bool)
        keep[root : sk.n_joints] = True
        keep[sk.n_joints :] = sk.end_parents >= root
        p = p[:, keep]
    return vertical_extent(p)


def euler_channels(order: str, rot: np.ndarray, k: int = 1, near: np.ndarray | None = None) -> np.ndarray:
    """Euler angles in degrees for rotation channels listed in ``order`` ("ZXY"), in that order.

    Parameters
    ----------
    rot : ndarray, (frames * k, 4)
        Frame-major unit quaternions (``quat.py``) of k joints sharing the order (k = 1 for one
        joint).
    near : ndarray, (k, len(order)), optional
        Degrees the first frame's angles should be nearest to.

    Returns
    -------
    ndarray, (frames, k, len(order))

    At gimbal lock (middle angle ±90°) any equivalent angles are returned: the pose is exact.
    Angles are unwrapped over frames so curves stay continuous for animators, and shifted by
    whole turns toward ``near``. Joints with fewer than three rotation channels get the
    listed angles of a full decomposition (the other axes are dropped).
    """
    full = order + "".join(a for a in "XYZ" if a not in order)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # scipy's gimbal-lock notice
        ang = quat.to_euler(rot, full, degrees=True)[:, : len(order)]
    ang = np.unwrap(ang.reshape(-1, k, len(order)), period=360.0, axis=0)
    if near is not None:
        ang -= 360.0 * np.round((ang[0] - near) / 360.0)
    return ang


def motion_from_local(
    skeleton: Skeleton,
    rotations: np.ndarray,
    translations: np.ndarray,
    frame_time: float,
    name: str = "",
    near: np.ndarray | None = None,
) -> Motion:
    """Build a Motion from local rotations and translations (the inverse of the two readers above).

    Parameters
    ----------
    rotations : ndarray, (frames, joints, 4)
        Local rotations as quaternions (``quat.py``), normalised here.
    translations : ndarray, (frames, joints, 3)
        Written into each joint's position channels; joints without them keep their OFFSET.
    near : ndarray, (n_channels,), optional
        A frame row (degrees) the first frame's Euler angles should be nearest to, so a clip
        rebuilt from another keeps its angle branches.
    """
    n = translations.shape[0]
    ch = np.zeros((n, skeleton.n_channels))
    by_order: dict[str, list[int]] = {}
    for j, order in enumerate(skeleton.rotation_orders):
        if order:
            by_order.setdefault(order, []).append(j)
    for order, joints in by_order.items():
        k = len(joints)
        rot = quat.normalise(rotations[:, joints].reshape(-1, 4))
        cols = np.stack([skeleton.rotation_columns[j] for j in joints], axis=1)  # (len(order), k)
        ch[:, cols.T.ravel()] = euler_channels(
            order, rot, k, None if near is None else near[cols.T.ravel()].reshape(k, -1)
        ).reshape(n, -1)
    for j, pc in enumerate(skeleton.position_columns):
        have = pc >= 0
        ch[:, pc[have]] = translations[:, j, have]
    return Motion(skeleton, ch, frame_time, name)
