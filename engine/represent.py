"""A Motion as a ``(frames, dofs)`` matrix of analogy DOFs, and back (paper §3.1, NOTES 6–8, 15–16).

Joint rotations become exponential maps (rotation vectors) relative to a per-joint reference
rotation (NOTES 16) and made continuous over frames (NOTES 6), so per-DOF arithmetic is
meaningful. The travelling root — the topmost joint that moves; ``Hips`` in the Bandai files,
below a still ``joint_Root`` — is stored one of two ways:

``"local"`` (default, NOTES 7)
    per-frame delta heading (yaw about +Y), tilt (the swing left after removing the heading,
    two components), height, and the horizontal translation delta expressed in the previous
    frame's heading frame. A walk towards +Z and one towards −X give the same curves.
``"world"`` (the paper's §3.1)
    root world rotation as an exponential map, height, and world-frame horizontal deltas.

Delta DOFs are flagged so that warping integrates them first (NOTES 15). Their value in row 0
is a copy of row 1 (so it does not spike the smoothness terms) and is ignored on the way back:
the integration constants (initial heading and position) come from a template clip.
The up axis is +Y, as in BVH practice and in both sample datasets.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.spatial.transform import Rotation

from .errors import ConfigError
from .kinematics import local_rotations, local_translations, motion_from_local, world_transforms
from .motion import Motion, Skeleton

RootMode = Literal["local", "world"]
TWO_PI = 2.0 * np.pi


def travelling_root(skeleton: Skeleton, motions: list[Motion]) -> int:
    """Topmost joint whose channels move in any of the motions, with only still joints above it.

    Joints above it (``joint_Root`` in the Bandai files) are constant in every clip and are
    carried over from the template clip on reconstruction.
    """
    j = 0
    while True:
        start, stop = skeleton.channel_start[j], skeleton.channel_start[j + 1]
        moves = any(np.ptp(m.channels[:, start:stop], axis=0).max(initial=0.0) > 0 for m in motions)
        children = np.flatnonzero(skeleton.parents == j)
        if moves or children.size != 1:
            return j
        j = int(children[0])


def continuous_rotvec(rot: Rotation | np.ndarray) -> np.ndarray:
    """Rotation vectors without the 2π jumps of ``as_rotvec`` (NOTES 6), radians.

    Parameters
    ----------
    rot : Rotation of length frames, or ndarray (frames, ..., 3) of rotation vectors

    Returns
    -------
    ndarray, (frames, ..., 3)

    The axis sign is made consistent frame to frame (a running product of sign flips), then
    the signed angle is unwrapped: each frame takes the branch ``r + 2πk r̂`` nearest its
    predecessor.
    """
    rv = rot.as_rotvec() if isinstance(rot, Rotation) else np.asarray(rot, dtype=float)
    theta = np.linalg.norm(rv, axis=-1)
    safe = theta > 1e-12
    u = np.where(safe[..., None], rv / np.where(safe, theta, 1.0)[..., None], [1.0, 0.0, 0.0])
    flips = np.where(np.sum(u[1:] * u[:-1], axis=-1) < 0, -1.0, 1.0)
    sign = np.concatenate([np.ones_like(theta[:1]), np.cumprod(flips, axis=0)])
    angle = np.unwrap(sign * theta, period=TWO_PI, axis=0)
    return u * (sign * angle)[..., None]


def quat_mul(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product of quaternions (..., 4) in scipy's (x, y, z, w) order, broadcasting.

    scipy's ``Rotation.__mul__`` costs about a millisecond per call on a clip's worth of
    joints; this is the same product, vectorised over frames and joints at once.
    """
    pv, pw = p[..., :3], p[..., 3:]
    qv, qw = q[..., :3], q[..., 3:]
    return np.concatenate([pw * qv + qw * pv + np.cross(pv, qv), pw * qw - np.sum(pv * qv, -1, keepdims=True)], -1)


def quat_to_rotvec(q: np.ndarray) -> np.ndarray:
    """Principal rotation vectors (..., 3), |r| <= π, of quaternions (..., 4) (x, y, z, w)."""
    q = np.where(q[..., 3:] < 0, -q, q)
    s = np.linalg.norm(q[..., :3], axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, q[..., 3:])
    # angle / sin(angle / 2) → 2 as the angle → 0
    scale = np.where(s > 1e-12, angle / np.where(s > 1e-12, s, 1.0), 2.0)
    return q[..., :3] * scale


def heading_split(world_rot: Rotation) -> tuple[np.ndarray, Rotation]:
    """Split rotations into heading ψ (yaw about +Y, radians) and the rest: R = R_y(ψ) · S.

    This is the swing–twist decomposition about the up axis; S has no component about Y.
    """
    q = world_rot.as_quat()  # x, y, z, w
    psi = 2.0 * np.arctan2(q[:, 1], q[:, 3])
    swing = yaw(-psi) * world_rot
    return psi, swing


def yaw(psi: np.ndarray) -> Rotation:
    """Rotations about +Y by ``psi`` radians."""
    return Rotation.from_rotvec(np.outer(np.asarray(psi, dtype=float), [0.0, 1.0, 0.0]))


def rotate_xz(xz: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """Rotate horizontal vectors (..., 2) given as (x, z) about +Y by ``psi`` radians."""
    c, s = np.cos(psi), np.sin(psi)
    x, z = xz[..., 0], xz[..., 1]
    return np.stack([c * x + s * z, -s * x + c * z], axis=-1)


def _wrap(angle: np.ndarray) -> np.ndarray:
    return (angle + np.pi) % TWO_PI - np.pi


def _integrate(delta: np.ndarray) -> np.ndarray:
    """Cumulative sums with the row-0 placeholder dropped: C_0 = 0, C_i = Σ_{k=1..i} d_k."""
    c = np.cumsum(delta, axis=0)
    return c - c[:1]


def _differentiate(cum: np.ndarray) -> np.ndarray:
    d = np.diff(cum, axis=0, prepend=cum[:1])
    d[0] = d[1] if len(d) > 1 else 0.0
    return d


@dataclass(frozen=True, eq=False)
class Layout:
    """How a skeleton's motion maps to DOF columns.

    Attributes
    ----------
    skeleton : Skeleton
    root : int
        The travelling root joint.
    root_mode : "local" or "world"
    reference : Rotation, (joints,)
        Per-joint reference rotations; DOFs are rotation vectors of ``reference⁻¹ · R``.
    names : tuple of str, (dofs,)
        ``"Spine.rx"`` (radians), ``"Spine.tx"`` (skeleton units), ``"root.dheading"`` …
    delta : ndarray of bool, (dofs,)
        DOFs that are per-frame increments, warped as cumulative sums (NOTES 15).
    path : ndarray of bool, (dofs,)
        DOFs that make up the root's path over the ground (heading and horizontal motion).
    angular : ndarray of bool, (dofs,)
        DOFs in radians (the others are lengths), for unit-aware normalisation floors.
    rot_joints, trans_joints : ndarray of int
        Joints below the root with rotation DOFs / translation DOFs, in column order.
    """

    skeleton: Skeleton
    root: int
    root_mode: RootMode
    reference: Rotation
    names: tuple[str, ...]
    delta: np.ndarray
    path: np.ndarray
    angular: np.ndarray
    rot_joints: np.ndarray
    trans_joints: np.ndarray

    @property
    def n_dofs(self) -> int:
        return len(self.names)

    def column(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"no DOF named {name!r}") from None


_ROOT_DOFS = {
    "local": [
        ("root.dheading", True, True, True),
        ("root.tilt_x", False, False, True),
        ("root.tilt_z", False, False, True),
        ("root.height", False, False, False),
        ("root.dx_local", True, True, False),
        ("root.dz_local", True, True, False),
    ],
    "world": [
        ("root.rx", False, True, True),
        ("root.ry", False, True, True),
        ("root.rz", False, True, True),
        ("root.height", False, False, False),
        ("root.dx", True, True, False),
        ("root.dz", True, True, False),
    ],
}


def mean_rotations(matrices: np.ndarray) -> Rotation:
    """Per-joint mean rotation over frames, (joints,), from matrices (frames, joints, 3, 3).

    The quaternion mean (Markley et al.; what ``Rotation.mean`` computes): the dominant
    eigenvector of the summed outer products, for all joints at once.
    """
    f, j = matrices.shape[:2]
    q = Rotation.from_matrix(matrices.reshape(-1, 3, 3)).as_quat().reshape(f, j, 4)
    _, vecs = np.linalg.eigh(np.einsum("fji,fjk->jik", q, q))
    return Rotation.from_quat(vecs[:, :, -1])


def make_layout(
    skeleton: Skeleton,
    motions: list[Motion],
    reference_motions: list[Motion] | None = None,
    root_mode: RootMode = "local",
) -> Layout:
    """Choose the root from ``motions`` and the reference rotations from ``reference_motions``.

    The reference of each joint is the mean of its local rotation over the reference motions
    (A's, in an analogy: NOTES 16); the root's reference, used in world mode, is the mean of
    its world rotation.
    """
    if root_mode not in _ROOT_DOFS:
        raise ConfigError("root_mode", f"must be one of local, world, got {root_mode!r}")
    refs = reference_motions or motions
    root = travelling_root(skeleton, motions)
    below = np.zeros(skeleton.n_joints, dtype=bool)
    below[root + 1 :] = True
    # Only descendants of the root carry pose DOFs; a parent precedes its children, so a joint
    # is below the root when its parent is the root or below it.
    for j in range(root + 1, skeleton.n_joints):
        below[j] = skeleton.parents[j] == root or below[skeleton.parents[j]]
    rot_joints = np.array([j for j in range(skeleton.n_joints) if below[j] and skeleton.rotation_orders[j]])
    trans_joints = np.array(
        [j for j in range(skeleton.n_joints) if below[j] and (skeleton.position_columns[j] >= 0).any()]
    )

    local = np.concatenate([local_rotations(m) for m in refs])  # (frames, joints, 3, 3)
    if root_mode == "world":
        local = local.copy()
        local[:, root] = np.concatenate([_root_world(m, root)[0] for m in refs])
    reference = mean_rotations(local)

    spec = list(_ROOT_DOFS[root_mode])
    spec += [(f"{skeleton.names[j]}.r{a}", False, False, True) for j in rot_joints for a in "xyz"]
    spec += [(f"{skeleton.names[j]}.t{a}", False, False, False) for j in trans_joints for a in "xyz"]
    names, delta, path, angular = zip(*spec, strict=True)
    return Layout(
        skeleton=skeleton,
        root=root,
        root_mode=root_mode,
        reference=reference,
        names=tuple(names),
        delta=np.array(delta),
        path=np.array(path),
        angular=np.array(angular),
        rot_joints=rot_joints.astype(np.int64),
        trans_joints=trans_joints.astype(np.int64),
    )


def _root_world(motion: Motion, root: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """World rotation (frames, 3, 3) and position (frames, 3) of the root, and its parent's
    (constant) world rotation (3, 3) and position (3,)."""
    wr, wp = world_transforms(motion)
    p = motion.skeleton.parents[root]
    if p < 0:
        return wr[:, root], wp[:, root], np.eye(3), np.zeros(3)
    return wr[:, root], wp[:, root], wr[0, p], wp[0, p]


def to_matrix(motion: Motion, layout: Layout) -> np.ndarray:
    """The motion's DOF matrix, (frames, dofs): radians for rotations, skeleton units for lengths."""
    motion.skeleton.check_same_topology(layout.skeleton, motion.name or "motion")
    n = motion.n_frames
    rot, trans = local_rotations(motion), local_translations(motion)
    root_rot, root_pos, _, _ = _root_world(motion, layout.root)
    wrot = Rotation.from_matrix(root_rot)
    dxz = np.diff(root_pos[:, [0, 2]], axis=0, prepend=root_pos[:1, [0, 2]])
    if layout.root_mode == "local":
        psi, swing = heading_split(wrot)
        tilt = continuous_rotvec(swing)[:, [0, 2]]
        dpsi = _wrap(np.diff(psi, prepend=psi[:1]))
        dxz[1:] = rotate_xz(dxz[1:], -psi[:-1])
        cols = [dpsi[:, None], tilt, root_pos[:, 1:2], dxz]
    else:
        rv = continuous_rotvec(layout.reference[layout.root].inv() * wrot)
        cols = [rv, root_pos[:, 1:2], dxz]
    root_block = np.concatenate(cols, axis=1)
    root_block[0, layout.delta[:6]] = root_block[1, layout.delta[:6]] if n > 1 else 0.0

    k = layout.rot_joints.size
    ref = layout.reference[layout.rot_joints].as_matrix()  # (k, 3, 3)
    rel = np.einsum("kba,fkbc->fkac", ref, rot[:, layout.rot_joints])  # reference⁻¹ · R
    rv = continuous_rotvec(quat_to_rotvec(Rotation.from_matrix(rel.reshape(-1, 3, 3)).as_quat()).reshape(n, k, 3))
    tr = trans[:, layout.trans_joints]
    return np.concatenate([root_block, rv.reshape(n, -1), tr.reshape(n, -1)], axis=1)


def from_matrix(x: np.ndarray, layout: Layout, template: Motion, frame_time: float | None = None) -> Motion:
    """Rebuild a Motion on the template's skeleton from a DOF matrix (the inverse of ``to_matrix``).

    Parameters
    ----------
    x : ndarray, (frames, dofs)
    template : Motion
        Supplies the integration constants (its first-frame heading and horizontal root
        position), the still joints above the root, and any channels the DOFs do not cover.
    frame_time : float, optional
        Seconds per frame of the result; the template's by default.
    """
    sk = layout.skeleton
    n = x.shape[0]
    t_root_rot, t_root_pos, parent_rot, parent_pos = _root_world(template, layout.root)
    t_rot, t_trans = local_rotations(template), local_translations(template)
    quats = np.repeat(Rotation.from_matrix(t_rot[0]).as_quat()[None], n, axis=0)  # (frames, joints, 4)
    trans = np.repeat(t_trans[:1], n, axis=0)

    if layout.root_mode == "local":
        psi0 = heading_split(Rotation.from_matrix(t_root_rot[:1]))[0][0]
        psi = psi0 + _integrate(x[:, 0])
        swing = Rotation.from_rotvec(np.stack([x[:, 1], np.zeros(n), x[:, 2]], axis=1))
        world = yaw(psi) * swing
        steps = rotate_xz(x[1:, 4:6], psi[:-1])
    else:
        world = layout.reference[layout.root] * Rotation.from_rotvec(x[:, 0:3])
        steps = x[1:, 4:6]
    xz = t_root_pos[0, [0, 2]] + np.concatenate([np.zeros((1, 2)), np.cumsum(steps, axis=0)])
    world_pos = np.stack([xz[:, 0], x[:, 3], xz[:, 1]], axis=1)
    p_inv = Rotation.from_matrix(parent_rot).inv()
    quats[:, layout.root] = (p_inv * world).as_quat()
    trans[:, layout.root] = p_inv.apply(world_pos - parent_pos)

    k, t = layout.rot_joints.size, layout.trans_joints.size
    rv = x[:, 6 : 6 + 3 * k].reshape(-1, 3)
    rel = Rotation.from_rotvec(rv).as_quat().reshape(n, k, 4)
    quats[:, layout.rot_joints] = quat_mul(layout.reference[layout.rot_joints].as_quat(), rel)
    trans[:, layout.trans_joints] = x[:, 6 + 3 * k : 6 + 3 * (k + t)].reshape(n, t, 3)
    ft = template.frame_time if frame_time is None else frame_time
    return motion_from_local(sk, quats, trans, ft, template.name, near=template.channels[0])


def integrate_deltas(x: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """Replace delta columns by their running sums (C_0 = 0), for warping (NOTES 15)."""
    out = x.copy()
    out[:, delta] = _integrate(x[:, delta])
    return out


def differentiate_deltas(x: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """Inverse of ``integrate_deltas`` on a (possibly new) timeline."""
    out = x.copy()
    out[:, delta] = _differentiate(x[:, delta])
    return out
