"""Quality metrics of a derived clip, for tests, benchmarks and the catalog.

Lengths are in the skeleton's units ("cm" in reports means these: centimetres for the Bandai
files, ~5.64 cm per unit for the CMU ones), angles in degrees, time in seconds.

``pose_distance`` / ``gain``
    How close a clip is to another (NOTES, "How a result is scored"), units.
``foot_sliding``
    Ground distance planted foot joints travel during their contacts (§3.7), units.
``penetration``
    Deepest a foot joint goes below its rest height on the floor, units.
``joint_limit_excursion``
    Per joint, how far a clip's rotations leave the range seen in reference clips, degrees.
``jerk``
    Mean magnitude of the third time derivative of joint positions, units/s³ (jitter).


B''s length over B's is the retiming's (``timing.Retiming.length_ratio``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import quat
from .align import plain_dtw
from .contacts import Contacts, Feet, FootError, Ground, find_feet
from .kinematics import local_rotations, positions, world_transforms
from .motion import GROUND, UP, Motion, Skeleton, from_ground, ground_part, travelling_root
from .represent import mean_rotations


def _upper_legs(skeleton: Skeleton) -> tuple[int, int] | None:
    """(left, right) upper-leg joints: each leg's ankle's grandparent (``contacts.Feet``), or None."""
    try:
        feet = find_feet(skeleton)
    except FootError:
        return None
    legs = dict(zip(feet.sides, feet.ankles, strict=True))
    if "L" not in legs or "R" not in legs:
        return None
    up = skeleton.parents
    return int(up[up[legs["L"]]]), int(up[up[legs["R"]]])


def score_points(motion: Motion, root: int) -> np.ndarray:
    """The points the score compares (NOTES "How a result is scored"), (frames, joints - root, 3), units.

    World positions of the joints from the travelling root ``root`` down, End Sites excluded;
    per frame the root's horizontal position is subtracted and the pose is turned about the
    vertical so that the line from the right to the left upper-leg joint, projected on the
    floor, points along +X. A skeleton without named left and right legs falls back to the
    root joint's own yaw.
    """
    sk = motion.skeleton
    pos = positions(motion)[:, root : sk.n_joints]
    rel = pos - ground_part(pos[:, :1])
    legs = _upper_legs(sk)
    if legs is not None and min(legs) >= root:
        across = pos[:, legs[0] - root] - pos[:, legs[1] - root]
        x, z = across[:, GROUND].T
        psi = np.arctan2(z, x)
    else:
        psi = -quat.heading(quat.from_matrix(world_transforms(motion)[0][:, root]))
    xz = quat.rotate_ground(rel[..., GROUND], psi[:, None])
    return from_ground(xz, rel[..., UP])


def pose_distance(p: Motion, q: Motion) -> float:
    """Mean per-joint distance between two clips after DTW, skeleton units (cm for Bandai).

    Exactly NOTES "How a result is scored": :func:`score_points` of both clips, aligned by
    plain DTW (:func:`engine.align.plain_dtw`: unit steps, no slope limit, no band, squared
    Euclidean local cost on the flattened poses), then the per-joint Euclidean distances
    averaged over joints and over path cells, each cell weighted equally. World positions are
    deliberately not compared: captures start at arbitrary spots.
    """
    p.skeleton.check_same_topology(q.skeleton, f"{p.name} vs {q.name}")
    root = travelling_root(p.skeleton, [p, q])
    fp, fq = score_points(p, root), score_points(q, root)
    px, py, _ = plain_dtw(fp.reshape(len(fp), -1), fq.reshape(len(fq), -1))
    return float(np.linalg.norm(fp[px] - fq[py], axis=-1).mean())


def gain(b: Motion, b_prime: Motion, truth: Motion) -> float:
    """d(B, truth) / d(B', truth): above 1 when B' came closer to the captured truth than B
    (infinite when B' is the truth)."""
    d = pose_distance(b_prime, truth)
    return pose_distance(b, truth) / d if d > 0 else float("inf")


@dataclass(frozen=True)
class Sliding:
    """Foot sliding of a clip during its contacts.

    Attributes
    ----------
    total : float
        Ground (horizontal) distance travelled by planted foot joints, summed over joints and
        contacts, skeleton units.
    per_frame : float
        ``total`` over the number of frame steps inside contacts: units per contact frame.
        It depends on the frame rate (a 120 fps step is a quarter of a 30 fps one).
    frames : int
        Frame steps inside contacts (summed over foot joints).
    """

    total: float
    per_frame: float
    frames: int


def foot_sliding(motion: Motion, contacts: Contacts) -> Sliding:
    """How far planted foot joints slide along the ground (§3.7, NOTES "Footskate cleanup").

    Parameters
    ----------
    motion : Motion
    contacts : Contacts
        On this clip's timeline (for B', B's contacts carried through the retiming).
    """
    pos = positions(motion)[:, contacts.feet.joints][..., GROUND]
    step = np.linalg.norm(np.diff(pos, axis=0), axis=-1)  # (frames - 1, points)
    both = contacts.mask[1:] & contacts.mask[:-1]  # steps within one contact
    total = float(step[both].sum())
    frames = int(both.sum())
    return Sliding(total=total, per_frame=total / frames if frames else 0.0, frames=frames)


def penetration(motion: Motion, ground: Ground, feet: Feet) -> float:
    """Deepest any foot joint goes below its rest height (``ground.rest``), skeleton units (>= 0)."""
    y = positions(motion)[:, feet.joints, UP]
    return float(np.maximum(ground.rest - y, 0.0).max(initial=0.0))


def penetration_depths(motion: Motion, ground: Ground, feet: Feet) -> np.ndarray:
    """Per frame and foot joint, the depth below its rest height, (frames, points), units (>= 0)."""
    return np.maximum(ground.rest - positions(motion)[:, feet.joints, UP], 0.0)


def _rotvecs(motion: Motion, joints: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Rotation vectors (frames, joints, 3), radians, of the joints' local rotations relative to
    ``reference`` (joints, 4): away from |r| = π, so their components have meaningful ranges."""
    return quat.relative_rotvec(reference, local_rotations(motion)[:, joints])


def joint_limit_excursion(motion: Motion, references: list[Motion]) -> dict[str, float]:
    """Per joint, how far the clip's rotations leave the range the reference clips show, degrees.

    Each joint's local rotation is expressed as a rotation vector relative to its mean over the
    references (NOTES 16); the range is the per-component [min, max] over all reference frames
    (for an analogy: A, A' and B). The excursion of a frame is the largest amount, over the three
    components, by which it lies outside; a joint's value is its worst frame (0: always inside).

    Parameters
    ----------
    motion : Motion
        The clip to judge (B').
    references : list of Motion
        Clips on the same skeleton whose rotations define the allowed ranges.

    Returns
    -------
    dict
        Joint name -> degrees, for every joint below the travelling root with rotation channels.
    """
    sk = motion.skeleton
    for r in references:
        sk.check_same_topology(r.skeleton, f"{motion.name} vs {r.name}")
    root = travelling_root(sk, [motion, *references])
    joints = np.array([j for j in range(root + 1, sk.n_joints) if sk.rotation_orders[j]], dtype=np.int64)
    if joints.size == 0:
        return {}
    reference = mean_rotations(np.concatenate([local_rotations(r)[:, joints] for r in references]))
    ref_vecs = np.concatenate([_rotvecs(r, joints, reference) for r in references])
    lo, hi = ref_vecs.min(axis=0), ref_vecs.max(axis=0)  # (joints, 3)
    v = _rotvecs(motion, joints, reference)
    out = np.maximum(np.maximum(lo - v, v - hi), 0.0).max(axis=(0, 2))
    return {sk.names[j]: float(np.rad2deg(x)) for j, x in zip(joints, out, strict=True)}


def jerk(motion: Motion) -> float:
    """Mean magnitude of the third time derivative of joint world positions, units/s³.

    Third finite differences over all joints and frames; jitter raises it sharply (a 1-unit
    one-frame spike at 30 fps adds ~27,000·3 units/s³ to its neighbours). Joints above the
    travelling root are still and left out. It grows with the frame rate on noisy data, so
    compare clips at the same rate.
    """
    if motion.n_frames < 4:
        return 0.0
    root = travelling_root(motion.skeleton, [motion])
    p = positions(motion)[:, root : motion.skeleton.n_joints]
    d3 = np.diff(p, n=3, axis=0) / motion.frame_time**3
    return float(np.linalg.norm(d3, axis=-1).mean())


