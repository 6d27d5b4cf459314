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
The up axis is ``motion.UP`` (+Y), as in BVH practice and in both sample datasets; rotations
are quaternion arrays (``quat.py``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from . import quat
from .errors import ConfigError
from .kinematics import local_rotations, local_translations, motion_from_local, world_transforms
from .motion import GROUND, UP, Motion, Skeleton, from_ground, travelling_root

RootMode = Literal["local", "world"]
TWO_PI = quat.TWO_PI

# Columns within the root block (``Layout.root_dofs``; ``_ROOT_DOFS`` names them): in local
# mode the heading delta and the two tilt components, in world mode the rotation vector; then,
# in both, the height and the horizontal step.
_HEADING, _TILT, _ROOT_ROTATION, _HEIGHT, _STEP = 0, slice(1, 3), slice(0, 3), 3, slice(4, 6)
_N_ROOT = 6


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
    reference : ndarray, (joints, 4)
        Per-joint reference rotations, quaternions (``quat.py``); DOFs are rotation vectors of
        ``reference⁻¹ · R``.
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

    The columns come in three blocks, named by ``root_dofs`` (the six of the travelling root),
    ``rotation_dofs`` (three per joint of ``rot_joints``) and ``translation_dofs`` (three per
    joint of ``trans_joints``).
    """

    skeleton: Skeleton
    root: int
    root_mode: RootMode
    reference: np.ndarray
    names: tuple[str, ...]
    delta: np.ndarray
    path: np.ndarray
    angular: np.ndarray
    rot_joints: np.ndarray
    trans_joints: np.ndarray

    @property
    def n_dofs(self) -> int:
        return len(self.names)

    @property
    def root_dofs(self) -> slice:
        """The columns of the travelling root: heading or rotation, height, horizontal step."""
        return slice(0, _N_ROOT)

    @property
    def rotation_dofs(self) -> slice:
        """The columns of the joint rotations (radians), x, y, z per joint of ``rot_joints``."""
        return slice(_N_ROOT, _N_ROOT + 3 * self.rot_joints.size)

    @property
    def translation_dofs(self) -> slice:
        """The columns of the joint translations (skeleton units), per joint of ``trans_joints``."""
        start = self.rotation_dofs.stop
        return slice(start, start + 3 * self.trans_joints.size)

    def column(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"no DOF named {name!r}") from None


def _height_and_step(suffix: str) -> list[tuple[str, bool, bool, bool]]:
    """The root's height and its horizontal step, the last three root DOFs of either mode."""
    return [
        ("root.height", False, False, False),
        (f"root.dx{suffix}", True, True, False),
        (f"root.dz{suffix}", True, True, False),
    ]


# The root block of each mode, in column order: (name, delta, path, angular) per DOF.
_ROOT_DOFS = {
    "local": [
        ("root.dheading", True, True, True),
        ("root.tilt_x", False, False, True),
        ("root.tilt_z", False, False, True),
        *_height_and_step("_local"),
    ],
    "world": [(f"root.r{a}", False, True, True) for a in "xyz"] + _height_and_step(""),
}


def mean_rotations(matrices: np.ndarray) -> np.ndarray:
    """Per-joint mean rotation over frames, quaternions (joints, 4), from matrices
    (frames, joints, 3, 3) (``quat.mean``)."""
    return quat.mean(quat.from_matrix(matrices))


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
    wrot = quat.from_matrix(root_rot)
    dxz = np.diff(root_pos[:, GROUND], axis=0, prepend=root_pos[:1, GROUND])
    height = root_pos[:, UP : UP + 1]
    if layout.root_mode == "local":
        psi, swing = quat.heading_split(wrot)
        tilt = quat.continuous_rotvec(quat.to_rotvec(swing, method="scipy"))[:, GROUND]
        dpsi = _wrap(np.diff(psi, prepend=psi[:1]))
        dxz[1:] = quat.rotate_ground(dxz[1:], -psi[:-1])
        cols = [dpsi[:, None], tilt, height, dxz]
    else:
        rel_root = quat.mul(quat.inv(layout.reference[layout.root]), wrot, unit=True)
        rv = quat.continuous_rotvec(quat.to_rotvec(rel_root, method="scipy"))
        cols = [rv, height, dxz]
    root_block = np.concatenate(cols, axis=1)
    delta = layout.delta[layout.root_dofs]
    root_block[0, delta] = root_block[1, delta] if n > 1 else 0.0

    rv = quat.continuous_rotvec(quat.relative_rotvec(layout.reference[layout.rot_joints], rot[:, layout.rot_joints]))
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
    quats = np.repeat(quat.from_matrix(t_rot[0])[None], n, axis=0)  # (frames, joints, 4)
    trans = np.repeat(t_trans[:1], n, axis=0)

    root = x[:, layout.root_dofs]
    if layout.root_mode == "local":
        psi0 = quat.heading(quat.from_matrix(t_root_rot[0]))
        psi = psi0 + _integrate(root[:, _HEADING])
        tilt = from_ground(root[:, _TILT])  # a turn about a horizontal axis
        world = quat.mul(quat.from_yaw(psi), quat.from_rotvec(tilt), unit=True)
        steps = quat.rotate_ground(root[1:, _STEP], psi[:-1])
    else:
        world = quat.mul(layout.reference[layout.root], quat.from_rotvec(root[:, _ROOT_ROTATION]), unit=True)
        steps = root[1:, _STEP]
    xz = t_root_pos[0, GROUND] + np.concatenate([np.zeros((1, 2)), np.cumsum(steps, axis=0)])
    world_pos = from_ground(xz, root[:, _HEIGHT])
    p_inv = quat.inv(quat.from_matrix(parent_rot))
    quats[:, layout.root] = quat.mul(p_inv, world, unit=True)
    trans[:, layout.root] = quat.apply(p_inv, world_pos - parent_pos)

    k, t = layout.rot_joints.size, layout.trans_joints.size
    rel = quat.from_rotvec(x[:, layout.rotation_dofs].reshape(n, k, 3))
    quats[:, layout.rot_joints] = quat.mul(layout.reference[layout.rot_joints], rel)
    trans[:, layout.trans_joints] = x[:, layout.translation_dofs].reshape(n, t, 3)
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
