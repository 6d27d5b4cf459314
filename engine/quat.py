"""Rotations as plain arrays: the engine's rotation helpers, in one place.

A rotation is a unit quaternion, an ndarray ``(..., 4)`` in (x, y, z, w) order (scipy's), here
and everywhere in the engine. Every function broadcasts over the leading axes. Rotation vectors
(exponential maps) are ``(..., 3)`` in radians; matrices ``(..., 3, 3)`` act on column vectors.

scipy's ``Rotation`` is the implementation underneath where the engine has always used it, and
the products and rotation vectors the DOF conversion depends on keep the exact formula they
were computed with (``mul(unit=...)``, ``to_rotvec(method=...)``): a rearrangement of the code
must give every B' to the last bit, and two formulas that agree mathematically do not agree in
the last bit.

Elsewhere only what cannot come here: the IK's numba kernels (``ik.py``; numba does not call
these) and the choice of Euler branches for BVH channels, which belongs to the channels
(``kinematics.euler_channels``, ``footskate._euler_near``).
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from scipy.spatial.transform import Rotation

from .motion import GROUND, UP

TWO_PI = 2.0 * np.pi


def _scipy(q: np.ndarray) -> Rotation:
    """scipy's view of unit quaternions (..., 4), flattened, taken as they are (not normalised
    again: that moves their last bits)."""
    q = np.asarray(q, dtype=float)
    return Rotation(q.reshape(-1, 4), normalize=False, copy=False)


def _spread(x: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """``x`` broadcast to ``shape`` as a writeable array (scipy refuses read-only buffers)."""
    x = np.asarray(x, dtype=float)
    return x if x.shape == shape and x.flags.writeable else np.array(np.broadcast_to(x, shape))


def normalise(q: np.ndarray) -> np.ndarray:
    """Quaternions (..., 4) scaled to unit length (scipy's normalisation)."""
    q = np.asarray(q, dtype=float)
    return Rotation.from_quat(q.reshape(-1, 4)).as_quat().reshape(q.shape)


def from_matrix(m: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) of rotation matrices (..., 3, 3)."""
    m = np.asarray(m, dtype=float)
    return Rotation.from_matrix(m.reshape(-1, 3, 3)).as_quat().reshape(m.shape[:-2] + (4,))


def to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4)."""
    return _scipy(q).as_matrix().reshape(np.shape(q)[:-1] + (3, 3))


def from_rotvec(r: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) of rotation vectors (..., 3), radians."""
    r = np.asarray(r, dtype=float)
    return Rotation.from_rotvec(r.reshape(-1, 3)).as_quat().reshape(r.shape[:-1] + (4,))


def to_rotvec(q: np.ndarray, method: Literal["own", "scipy"] = "own") -> np.ndarray:
    """Principal rotation vectors (..., 3), |r| <= π radians, of unit quaternions (..., 4).

    ``"own"`` is vectorised numpy (a scipy call costs about a millisecond on a clip's worth of
    joints); ``"scipy"`` is ``Rotation.as_rotvec``. They agree to rounding; the root DOFs have
    always used scipy's, the joint DOFs our own.
    """
    if method == "scipy":
        return _scipy(q).as_rotvec().reshape(np.shape(q)[:-1] + (3,))
    q = np.where(q[..., 3:] < 0, -q, q)
    s = np.linalg.norm(q[..., :3], axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, q[..., 3:])
    # angle / sin(angle / 2) → 2 as the angle → 0
    scale = np.where(s > 1e-12, angle / np.where(s > 1e-12, s, 1.0), 2.0)
    return q[..., :3] * scale


def relative_rotvec(reference: np.ndarray, matrices: np.ndarray) -> np.ndarray:
    """Principal rotation vectors (frames, joints, 3), radians, of ``reference⁻¹ · R`` for
    reference rotations (joints, 4) and rotation matrices R (frames, joints, 3, 3): a joint's
    rotation as an offset from its reference (NOTES 16)."""
    rel = np.einsum("jba,fjbc->fjac", to_matrix(reference), matrices)
    return to_rotvec(from_matrix(rel))


def mul(p: np.ndarray, q: np.ndarray, unit: bool = False) -> np.ndarray:
    """Hamilton product p · q of quaternions (..., 4), broadcasting: the rotation q, then p.

    ``unit=False``: the plain product, vectorised (not renormalised; ``normalise`` or
    ``to_euler`` take care of the rounding). ``unit=True``: scipy's composition, renormalised
    to unit length, for results that go on into further products.
    """
    if unit:
        shape = np.broadcast_shapes(np.shape(p), np.shape(q))
        return (_scipy(_spread(p, shape)) * _scipy(_spread(q, shape))).as_quat().reshape(shape)
    pv, pw = p[..., :3], p[..., 3:]
    qv, qw = q[..., :3], q[..., 3:]
    return np.concatenate([pw * qv + qw * pv + np.cross(pv, qv), pw * qw - np.sum(pv * qv, -1, keepdims=True)], -1)


def inv(q: np.ndarray) -> np.ndarray:
    """Inverse rotations (..., 4) of unit quaternions (the conjugates)."""
    q = np.asarray(q, dtype=float)
    return np.concatenate([-q[..., :3], q[..., 3:]], axis=-1)


def apply(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Vectors (..., 3) rotated by unit quaternions (..., 4), broadcasting."""
    if np.ndim(q) == 1:  # one rotation for every vector
        v = _spread(v, np.shape(v))
        return Rotation(_spread(q, (4,)), normalize=False).apply(v.reshape(-1, 3)).reshape(v.shape)
    shape = np.broadcast_shapes(np.shape(q)[:-1], np.shape(v)[:-1])
    return _scipy(_spread(q, shape + (4,))).apply(_spread(v, shape + (3,)).reshape(-1, 3)).reshape(shape + (3,))


def to_euler(q: np.ndarray, order: str, degrees: bool = False) -> np.ndarray:
    """Euler angles (..., 3) of unit quaternions (..., 4); ``order`` upper case is intrinsic
    ("ZXY": R = R_Z · R_X · R_Y, as BVH), lower case extrinsic (scipy's convention).

    At gimbal lock scipy warns and returns one of the equivalent sets of angles.
    """
    return _scipy(q).as_euler(order, degrees=degrees).reshape(np.shape(q)[:-1] + (3,))


def mean(q: np.ndarray) -> np.ndarray:
    """Mean rotation over the first axis: (n, ..., 4) → (..., 4), unit.

    The quaternion mean of Markley et al. (what ``Rotation.mean`` computes): the dominant
    eigenvector of the summed outer products, for every trailing index at once; the sign of a
    quaternion does not matter to it.
    """
    _, vecs = np.linalg.eigh(np.einsum("n...i,n...k->...ik", q, q))
    return normalise(vecs[..., -1])


def from_yaw(psi: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) of turns about the up axis (+Y) by ``psi`` (...) radians."""
    psi = np.asarray(psi, dtype=float)
    axis = np.zeros(3)
    axis[UP] = 1.0
    return from_rotvec(psi[..., None] * axis)


def heading(q: np.ndarray) -> np.ndarray:
    """Heading ψ (...), radians: the turn about the up axis of rotations (..., 4) (their twist)."""
    return 2.0 * np.arctan2(q[..., UP], q[..., 3])


def heading_split(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split rotations (..., 4) into heading ψ (..., radians) and the rest: R = R_y(ψ) · S.

    The swing–twist decomposition about the up axis; the swing S (..., 4) has no component
    about it.
    """
    psi = heading(q)
    return psi, mul(from_yaw(-psi), q, unit=True)


def rotate_ground(v: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """Turn ground-plane vectors (..., 2), given as (x, z), about the up axis by ``psi`` radians."""
    c, s = np.cos(psi), np.sin(psi)
    x, z = v[..., 0], v[..., 1]
    return np.stack([c * x + s * z, -s * x + c * z], axis=-1)


def axis_matrices(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotation matrices about coordinate axes (a BVH rotation channel each).

    Parameters
    ----------
    axis : ndarray of int, (k,)
        0, 1, 2 for X, Y, Z.
    angle : ndarray, (frames, k)
        Radians.

    Returns
    -------
    ndarray, (frames, k, 3, 3)
    """
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros(angle.shape + (3, 3))
    i = axis
    j = (axis + 1) % 3
    k = (axis + 2) % 3
    cols = np.arange(axis.size)
    out[:, cols, i, i] = 1.0
    out[:, cols, j, j] = c
    out[:, cols, k, k] = c
    out[:, cols, j, k] = -s
    out[:, cols, k, j] = s
    return out


def exp_map(r: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of rotation vectors (..., 3) in radians (Rodrigues, in numpy:
    the IK works on matrices, and ``ik._exp_jr`` is its numba twin with the Jacobian)."""
    t2 = np.sum(r * r, axis=-1)[..., None, None]
    small = t2 < 1e-12
    t = np.sqrt(np.where(small, 1.0, t2))
    a = np.where(small, 1.0 - t2 / 6.0, np.sin(t) / t)
    b = np.where(small, 0.5 - t2 / 24.0, (1.0 - np.cos(t)) / t**2)
    k = np.zeros(r.shape + (3,))
    k[..., 0, 1], k[..., 0, 2], k[..., 1, 2] = -r[..., 2], r[..., 1], -r[..., 0]
    k[..., 1, 0], k[..., 2, 0], k[..., 2, 1] = r[..., 2], -r[..., 1], r[..., 0]
    return np.eye(3) + a * k + b * (k @ k)


def continuous_rotvec(r: np.ndarray) -> np.ndarray:
    """Rotation vectors (frames, ..., 3), radians, without the 2π jumps of principal vectors
    (NOTES 6).

    The axis sign is made consistent frame to frame (a running product of sign flips), then
    the signed angle is unwrapped: each frame takes the branch ``r + 2πk r̂`` nearest its
    predecessor.
    """
    rv = np.asarray(r, dtype=float)
    theta = np.linalg.norm(rv, axis=-1)
    safe = theta > 1e-12
    u = np.where(safe[..., None], rv / np.where(safe, theta, 1.0)[..., None], [1.0, 0.0, 0.0])
    flips = np.where(np.sum(u[1:] * u[:-1], axis=-1) < 0, -1.0, 1.0)
    sign = np.concatenate([np.ones_like(theta[:1]), np.cumprod(flips, axis=0)])
    angle = np.unwrap(sign * theta, period=TWO_PI, axis=0)
    return u * (sign * angle)[..., None]


__all__ = [
    "GROUND",
    "UP",
    "apply",
    "axis_matrices",
    "continuous_rotvec",
    "exp_map",
    "from_matrix",
    "from_rotvec",
    "from_yaw",
    "heading",
    "heading_split",
    "inv",
    "mean",
    "mul",
    "normalise",
    "relative_rotvec",
    "rotate_ground",
    "to_euler",
    "to_matrix",
    "to_rotvec",
]
