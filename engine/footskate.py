"""Footskate cleanup (paper §3.7, NOTES "Footskate cleanup").

During each contact (``contacts.py``) a foot joint holds one position: the contact's mean over
the ground, at the joint's rest height on the floor. Around each contact the correction this
asks for fades in and out over ``ease`` seconds (a smoothstep), so the foot does not pop. The
legs then reach these targets by numerical IK (``ik.py``), which the paper prefers to Kovar et
al.'s analytic solver because it handles other skeletons:

* unknowns per leg and frame: small rotations δ of the hip, knee and ankle, ``R = R₀ · exp(δ)``;
* cost ``Σ |(p - target) / L|² + Σ λ δ²`` with L the leg length: small weights λ keep the pose
  near the original, and the knee's λ is small about its main (hinge) axis and larger about
  the other two, so it may twist and abduct a little (§3.7: "we treat some 1-DOF joints as
  3-DOFs joints, and allow these joints rotate slightly on extra DOFs");
* damped Gauss-Newton (Levenberg-Marquardt) with analytic Jacobians on every frame, warm-started
  from the previous frame, at most a fixed small number of iterations (a numba loop over
  frames: the 9 × 9 systems are too small for batched numpy calls to pay their overhead);
* where a target is out of the leg's reach the root is lowered (or raised) first, by the least
  amount that brings every planted joint within reach, smoothed over time (``root``);
* optionally, before all this, the root's ground path follows the planted feet (``glide``,
  ``glide.py``): ``analogize`` does so where it transferred B''s path, whose pace the legs do
  not follow, and leaves the root's height alone (bench/RESULTS.md, "Cleanup that keeps the
  poses").

Bone lengths are untouched: only the legs' rotation channels and the root's height change, so
the result is a plain BVH on the same skeleton (the paper's point against Kovar's stretching
bones). Frames on which no target is imposed and the root is not shifted are returned bit for
bit unchanged (with ``glide`` on, the root's ground channels may differ on every frame after a
contact).

The targets are made in ``foot_targets.py``, the root's vertical shift in ``root_height.py``;
this module solves the legs and writes the channels.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from . import quat
from .contacts import Contacts, Feet, FootError, detect_contacts, find_feet
from .foot_targets import contact_targets, lift_targets
from .glide import glide_root
from .ik import solve_legs
from .kinematics import local_rotations, local_translations, world_transforms
from .metrics import foot_sliding
from .motion import UP, Motion, Skeleton, travelling_root
from .root_height import root_height


@dataclass(frozen=True)
class CleanupParams:
    """Settings of the cleanup.

    Attributes
    ----------
    ease : float
        Seconds over which a contact's correction fades in before it and out after it.
    hover : float
        How far above its rest height a planted joint may stay, in body heights (1.3 cm on the
        Bandai skeleton): a heel that starts to roll off the floor is not pressed back onto it,
        which near a straight knee would take a large knee bend.
    radius : float
        How far a planted joint may stray from its contact's mean along the ground, in body
        heights. 0: held still. 0.002 (0.3 cm on the Bandai skeleton, what a captured foot
        rolling from heel to toe moves its ankle and toe joints) left B' sliding 0.14–0.29 cm
        per contact frame on the sample quadruples as a detector on B' itself sees it, more
        than their captured truths; 0 with ``cleanup_own``'s second pass gives 0.006–0.086 on
        the runs, the turning walk and the raise (captured runs: median 0.150, walks 0.103),
        halves the sliding on B's carried contacts too (median 0.213 -> 0.079) and changes the
        gains by under 0.015. The price: a captured walk cleaned on its own contacts moves its
        legs by 0.32° on average instead of 0.12° (bench/RESULTS.md, "Foot sliding on a clip's
        own contacts").
    iterations : int
        Levenberg-Marquardt iterations per frame, at most (so the cost is bounded); warm starts
        from the previous frame make 5 as good as 16 on the sample quadruples.
    w_hip, w_ankle : float
        λ of the hip and ankle rotations per radian², against target errors measured in leg
        lengths: 1e-5 makes a 1 rad change cost as much as a 0.3 % (2.5 mm) miss. Larger
        values (up to 1e-3) were tried on the sample quadruples and captured walks: they
        barely change either, so the pins win and the weights only pick among the leg's
        redundant solutions.
    w_knee, w_knee_off : float
        λ of the knee about its main axis, and about the two others (twist and abduction).
    w_vertical, w_below : float
        Weight of a target's height error relative to its ground error, and the weight when
        the joint is below its target: where a target cannot be reached, the foot gives way
        along the floor rather than sinking into it.
    reach : float
        How much further than in the original frame a leg may extend, as a fraction of what it
        has left to a straight knee; beyond that (or beyond the clip's own largest extension)
        the root moves instead. Near a straight knee a little reach takes a large bend.
    max_step : float
        Largest turn of any joint per iteration, radians (a trust region).
    max_root_shift : float
        Largest vertical root shift, in body heights (13 cm on the Bandai skeleton).
    root : bool
        Move the root vertically where a target is out of reach.
    lift : bool
        Also raise foot joints that dip below their rest height outside contacts.
    glide : float in [0, 1]
        Share of the planted feet's ground motion the root's path takes over before the feet
        are pinned (``glide.py``); 0: the path is left alone and only the legs move.
    glide_smooth : float
        Half-width, seconds, of the moving average of the root's correction.
    """

    ease: float = 0.2
    hover: float = 0.01
    radius: float = 0.0
    iterations: int = 5
    w_hip: float = 1e-5
    w_knee: float = 1e-5
    w_knee_off: float = 1e-3
    w_ankle: float = 3e-5
    w_vertical: float = 3.0
    w_below: float = 30.0
    reach: float = 0.5
    max_step: float = 0.2
    max_root_shift: float = 0.1
    root: bool = True
    lift: bool = True
    glide: float = 0.0
    glide_smooth: float = 0.05


@dataclass(eq=False)
class Cleanup:
    """A cleaned clip and what the cleanup did.

    Attributes
    ----------
    motion : Motion
        The cleaned clip, same skeleton and frame count.
    targets : ndarray, (frames, points, 3)
        Where each foot joint was asked to be (world, skeleton units); the original position
        where ``active`` is False.
    active : ndarray of bool, (frames, points)
        Frames where a target was imposed (contacts, their fades, lifts).
    joint_change : ndarray, (frames, joints)
        Rotation change of every joint, degrees (0 off the legs).
    root_shift : ndarray, (frames,)
        Vertical root shift, skeleton units.
    legs : list of str
        The legs that were solved; a leg whose hip, knee or ankle lacks three rotation channels
        is left alone (its extra DOFs could not be written to the file).
    """

    motion: Motion
    targets: np.ndarray
    active: np.ndarray
    joint_change: np.ndarray
    root_shift: np.ndarray
    legs: list[str]

    @property
    def max_joint_change(self) -> float:
        """Largest rotation change of any joint on any frame, degrees."""
        return float(self.joint_change.max(initial=0.0))

    @property
    def max_root_shift(self) -> float:
        """Largest vertical root shift, skeleton units."""
        return float(np.abs(self.root_shift).max(initial=0.0))


def _knee_axes(rot: np.ndarray) -> np.ndarray:
    """Main rotation axis of each of some joints in their own frames, (joints, 3).

    Parameters
    ----------
    rot : ndarray, (frames, joints, 3, 3)
        Local rotations.

    For a hinge, ``R_0ᵀ R_f = exp((θ_f - θ_0) u)`` whatever the frames, and the skew part of that
    matrix is ``sin(θ_f - θ_0) u``: the dominant principal direction of these vectors over the
    clip is the hinge u (for a knee), and a post-multiplied δ along u moves along the hinge.
    """
    rel = np.einsum("jba,fjbc->fjac", rot[0], rot)
    r = rel - np.swapaxes(rel, -1, -2)
    v = np.stack([r[..., 2, 1], r[..., 0, 2], r[..., 1, 0]], axis=-1)
    _, vecs = np.linalg.eigh(np.einsum("fji,fjk->jik", v, v))
    return vecs[:, :, -1]


def _euler_near(order: str, mats: np.ndarray, near: np.ndarray) -> np.ndarray:
    """Euler angles (rows, 3) in degrees of ``order`` (intrinsic, as BVH) for matrices (rows, 3, 3),
    on the branch nearest ``near`` (rows, 3): of the two Tait-Bryan solutions, each shifted by
    whole turns toward ``near``, the closer one, so channel curves stay continuous."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # gimbal lock: the pose is still exact
        a = quat.to_euler(quat.from_matrix(mats), order, degrees=True)
    b = np.stack([a[:, 0] + 180.0, 180.0 - a[:, 1], a[:, 2] + 180.0], axis=-1)
    a = a + 360.0 * np.round((near - a) / 360.0)
    b = b + 360.0 * np.round((near - b) / 360.0)
    pick = np.abs(b - near).max(axis=-1) < np.abs(a - near).max(axis=-1)
    return np.where(pick[:, None], b, a)


def cleanup(motion: Motion, contacts: Contacts, params: CleanupParams | None = None) -> Cleanup:
    """Pin the feet during their contacts by IK on the legs (and the root height), §3.7.

    Parameters
    ----------
    motion : Motion
        The clip to clean (B'), on the skeleton ``contacts.feet`` was found on.
    contacts : Contacts
        Contacts on this clip's timeline, e.g. B's contacts carried onto B' by the retiming.
    params : CleanupParams, optional

    Returns
    -------
    Cleanup

    The stages: targets for the planted joints (``foot_targets.contact_targets``), the legs
    that can be solved (``_legs``), the root height where a target is out of reach
    (``root_height.root_height``), lifting joints out of the floor
    (``foot_targets.lift_targets``), the IK per leg (``_solve_leg``), and the new rotations and
    root height written into the channels (``_write_channels``).
    """
    params = params or CleanupParams()
    sk = motion.skeleton
    feet = contacts.feet
    n = motion.n_frames
    if contacts.mask.shape != (n, feet.n_points):
        raise FootError(f"{motion.name}: contacts cover {contacts.mask.shape}, the clip {n} frames")
    if params.glide > 0.0:  # the path follows the planted feet first (glide.py)
        motion = glide_root(motion, contacts, params.glide, int(round(params.glide_smooth / motion.frame_time)))[0]
    wp = world_transforms(motion)[1]
    ease = int(round(params.ease / motion.frame_time))
    size = contacts.ground.scale
    pos = wp[:, feet.joints]
    targets, active, pinned = contact_targets(pos, contacts, ease, params.hover * size, params.radius * size)

    legs = _legs(sk, feet)
    usable = np.isin(feet.leg, [i for i, *_ in legs])
    active &= usable[None, :]
    shift, up_local = root_height(motion, contacts, legs, targets, active, pinned, ease, params)
    if params.lift:
        targets, active = lift_targets(pos, targets, active, shift, contacts, usable)

    change = np.zeros((n, sk.n_joints))
    edits: dict[str, list[tuple[np.ndarray, int, np.ndarray]]] = {}
    axes = _knee_axes(local_rotations(motion)[:, [k for _, _, k, _ in legs]]) if legs else np.zeros((0, 3))
    for leg, knee_axis in zip(legs, axes, strict=True):
        _solve_leg(motion, feet, leg, knee_axis, targets, active, shift, params, change, edits)
    return Cleanup(
        motion=_write_channels(motion, edits, shift, up_local),
        targets=targets,
        active=active,
        joint_change=change,
        root_shift=shift,
        legs=[feet.sides[i] for i, *_ in legs],
    )


def _legs(sk: Skeleton, feet: Feet) -> list[tuple[int, int, int, int]]:
    """The legs IK can solve, as (side index, hip, knee, ankle): ankle -> knee (its parent) ->
    hip (the knee's parent), each with three rotation channels."""
    legs = []
    for i, a in enumerate(feet.ankles):
        k = int(sk.parents[a])
        h = int(sk.parents[k])
        if all(len(sk.rotation_orders[j]) == 3 for j in (h, k, a)):
            legs.append((i, h, k, int(a)))
    return legs


def _solve_leg(
    motion: Motion,
    feet: Feet,
    leg: tuple[int, int, int, int],
    knee_axis: np.ndarray,
    targets: np.ndarray,
    active: np.ndarray,
    shift: np.ndarray,
    params: CleanupParams,
    change: np.ndarray,
    edits: dict[str, list[tuple[np.ndarray, int, np.ndarray]]],
) -> None:
    """IK on one leg (``ik.solve_legs``) on the frames where one of its joints is held: the
    rotation change of hip, knee and ankle goes into ``change`` (frames, joints), degrees, and
    their new local rotation matrices into ``edits`` by rotation order."""
    i, h, k, a = leg
    sk = motion.skeleton
    pts = np.flatnonzero(feet.leg == i)
    frames = np.flatnonzero(active[:, pts].any(axis=1))
    if frames.size == 0:
        return
    wr, wp = world_transforms(motion)
    lrot, ltr = local_rotations(motion), local_translations(motion)
    length = np.linalg.norm(ltr[0, k]) + np.linalg.norm(ltr[0, a])
    w = np.repeat(active[frames][:, pts, None] / length, 3, axis=2)
    w[..., UP] *= np.sqrt(params.w_vertical)
    u = knee_axis
    lam = np.zeros((9, 9))
    lam[0:3, 0:3] = params.w_hip * np.eye(3)
    lam[3:6, 3:6] = params.w_knee * np.outer(u, u) + params.w_knee_off * (np.eye(3) - np.outer(u, u))
    lam[6:9, 6:9] = params.w_ankle * np.eye(3)
    t_pts = np.where((feet.joints[pts] == a)[None, :, None], 0.0, ltr[frames][:, feet.joints[pts]])
    hip_pos = wp[frames, h].copy()
    hip_pos[:, UP] += shift[frames]
    delta = solve_legs(
        np.ascontiguousarray(wr[frames, sk.parents[h]]),
        hip_pos,
        np.ascontiguousarray(lrot[frames][:, [h, k, a]]),
        np.ascontiguousarray(ltr[frames, k]),
        np.ascontiguousarray(ltr[frames, a]),
        np.ascontiguousarray(t_pts),
        np.ascontiguousarray(targets[frames][:, pts]),
        w,
        lam,
        np.where(np.diff(frames, prepend=-2) == 1, np.arange(frames.size) - 1, -1),
        int(params.iterations),  # the types engine/compile.py compiles for
        float(params.max_step),
        UP,
        float(np.sqrt(params.w_below / params.w_vertical)),
    ).reshape(-1, 3, 3)
    for c, j in enumerate((h, k, a)):
        angle = np.linalg.norm(delta[:, c], axis=-1)
        moved = angle > 0.0
        change[frames[moved], j] = np.rad2deg(angle[moved])
        new = lrot[frames[moved], j] @ quat.exp_map(delta[moved, c])
        edits.setdefault(sk.rotation_orders[j], []).append((frames[moved], j, new))


def _write_channels(
    motion: Motion,
    edits: dict[str, list[tuple[np.ndarray, int, np.ndarray]]],
    shift: np.ndarray,
    up_local: np.ndarray,
) -> Motion:
    """The clip with the legs' new rotations (Euler angles on the branch nearest the old ones)
    and the root shifted by ``shift`` along ``up_local``."""
    sk = motion.skeleton
    ch = motion.channels.copy()
    for order, items in edits.items():  # one Euler conversion per rotation order
        rows = np.concatenate([f for f, _, _ in items])
        cols = np.concatenate([np.broadcast_to(sk.rotation_columns[j], (f.size, 3)) for f, j, _ in items])
        near = ch[rows[:, None], cols]
        ch[rows[:, None], cols] = _euler_near(order, np.concatenate([m for _, _, m in items]), near)
    moved = np.flatnonzero(shift != 0.0)
    if moved.size:
        pc = sk.position_columns[travelling_root(sk, [motion])]
        have = pc >= 0
        ch[np.ix_(moved, pc[have])] += shift[moved, None] * up_local[moved][:, have]
    return motion.with_channels(ch)


def cleanup_own(motion: Motion, contacts: Contacts, params: CleanupParams | None = None) -> Cleanup:
    """``cleanup``, then once more with the contacts a detector finds on its result added.

    B's contacts carried onto B' (``contacts.retime_contacts``) are where B was planted; after
    the first cleanup B''s own feet are also slow and low a little before and after them (the
    style changes when a foot lands), and there a detector on B' itself sees them slide (NOTES
    "Footskate cleanup": report sliding before and after). The second pass starts again from
    ``motion`` with the union of both, so those frames are pinned too; everything else is as
    in ``cleanup``. The detector runs on the clip's own floor (``detect_contacts`` defaults),
    as for a captured clip; the union keeps ``contacts.ground`` for the targets' rest heights.
    """
    params = params or CleanupParams()
    first = cleanup(motion, contacts, params)
    own = detect_contacts(first.motion, contacts.feet)
    extra = own.mask & ~contacts.mask
    if not extra.any():
        return first
    both = Contacts(feet=contacts.feet, ground=contacts.ground, mask=contacts.mask | own.mask)
    return cleanup(motion, both, params)


@dataclass(frozen=True)
class OwnSliding:
    """Foot sliding on a clip's own contacts (``own_foot_sliding``).

    Attributes
    ----------
    per_frame : float
        Skeleton units per contact frame (see ``metrics.Sliding``).
    total : float
        Skeleton units over the clip.
    contacts : int
        Contacts detected on the clip.
    """

    per_frame: float
    total: float
    contacts: int


def own_foot_sliding(motion: Motion, feet: Feet | None = None) -> OwnSliding:
    """Foot sliding during the contacts ``contacts.detect_contacts`` finds on the clip itself.

    Height and speed on the floor estimated from the clip: how a captured clip's sliding is
    measured, so that a B' can be held to the same level (bench/RESULTS.md, "Foot sliding on a
    clip's own contacts"). Unlike ``metrics.foot_sliding`` on B's contacts carried onto B', a
    foot that slides fast is not planted for this detector; what it measures is the slow slip
    that a viewer still sees on a foot that looks planted.
    """
    contacts = detect_contacts(motion, feet or find_feet(motion.skeleton))
    s = foot_sliding(motion, contacts)
    return OwnSliding(per_frame=s.per_frame, total=s.total, contacts=contacts.n_contacts)
