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
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import maximum_filter1d, uniform_filter1d

from . import quat
from .contacts import Contacts, Feet, FootError, detect_contacts, find_feet, runs
from .glide import glide_root
from .ik import solve_legs
from .kinematics import local_rotations, local_translations, world_transforms
from .metrics import foot_sliding
from .motion import GROUND, UP, Motion, Skeleton, travelling_root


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


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _fade(edge: int, ease: int, before: bool, n: int) -> tuple[slice, np.ndarray]:
    """Frames next to ``edge`` (the ``ease`` before it, or after it) and smoothstep weights on
    them that approach 1 toward the edge."""
    if before:
        lo, hi = max(edge - ease, 0), edge
        x = (np.arange(lo, hi) - (edge - ease - 1)) / (ease + 1.0)
    else:
        lo, hi = edge + 1, min(edge + 1 + ease, n)
        x = ((edge + ease + 1) - np.arange(lo, hi)) / (ease + 1.0)
    return slice(lo, hi), _smoothstep(x)


def contact_targets(
    pos: np.ndarray, contacts: Contacts, ease_frames: int, hover: float = 0.0, radius: float = 0.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Targets of the foot joints: pinned in contacts, eased around them.

    Per leg, a *foot contact* is a run of frames in which any of its foot joints is planted.
    Inside it, a planted joint is held at its contact's mean ground position (NOTES: "hold it at
    the contact's mean position"), or within ``radius`` of it, on the floor: between its rest
    height and ``hover`` above it; a joint of the same foot that is not
    planted (the toe before it touches down, the heel after it lifts) is carried along by the
    planted one's correction, so the foot moves as a whole, and the small difference between
    the two is eased in over the frames before its own contact and out after it. Before and
    after the foot contact, its correction fades in and out over ``ease_frames`` (a smoothstep);
    where the fades of two contacts overlap they are averaged.

    Parameters
    ----------
    pos : ndarray, (frames, points, 3)
        Original world positions of the foot joints, skeleton units.
    contacts : Contacts
    ease_frames : int
    hover : float
        Skeleton units a planted joint may stay above its rest height.
    radius : float
        Skeleton units a planted joint may stray from its contact's mean along the ground.

    Returns
    -------
    targets : ndarray, (frames, points, 3)
        World positions asked for, skeleton units; ``pos`` where not active.
    active : ndarray of bool, (frames, points)
    pinned : ndarray, (frames, points)
        How much each target is held (1 in the foot's contacts, the fade weight around them,
        0 elsewhere).
    """
    n, k = pos.shape[:2]
    disp = np.zeros_like(pos)  # target - original
    fade = np.zeros((n, k))  # summed fade weights, to average overlapping fades
    active = np.zeros((n, k), dtype=bool)
    rest = contacts.ground.rest
    for leg in range(len(contacts.feet.sides)):  # a few legs, a few contacts each
        pts = np.flatnonzero(contacts.feet.leg == leg)
        on = contacts.mask[:, pts]
        foot = on.any(axis=1)
        for s, e in runs(foot):
            inside = on[s:e]  # (len, q)
            own = np.zeros((e - s, pts.size, 3))
            for c, p in enumerate(pts):
                for a, b in runs(inside[:, c]):
                    seg = pos[s + a : s + b, p]
                    # Along the ground: within ``radius`` of the contact's mean (the ankle and toe
                    # joints of a rolling foot move a little even when the sole does not slide).
                    off = seg - seg.mean(axis=0)
                    off[:, UP] = 0.0
                    norm = np.linalg.norm(off, axis=1, keepdims=True)
                    pin = seg - off + off * np.minimum(1.0, radius / np.maximum(norm, 1e-300))
                    # On the floor: raised to the rest height if below it, lowered to within
                    # ``hover`` of it if above (a heel starting to roll off keeps that much).
                    pin[:, UP] = np.clip(seg[:, UP], rest[p], rest[p] + hover)
                    own[a:b, c] = pin - seg
            carried = (own * inside[..., None]).sum(axis=1) / inside.sum(axis=1)[:, None]
            d = np.where(inside[..., None], own, carried[:, None])
            for c in range(pts.size):
                for a, b in runs(~inside[:, c]):
                    pull = np.zeros((b - a, 3))
                    wsum = np.zeros(b - a)
                    for edge, before in ((b, True), (a - 1, False)):
                        if 0 <= edge < e - s:  # the joint's own contact borders the gap here
                            sl, w = _fade(edge, ease_frames, before, e - s)
                            lo, hi = max(sl.start, a), min(sl.stop, b)
                            w = w[lo - sl.start : hi - sl.start]
                            pull[lo - a : hi - a] += w[:, None] * (own[edge, c] - carried[edge])
                            wsum[lo - a : hi - a] += w
                    d[a:b, c] += pull / np.maximum(wsum, 1.0)[:, None]
            disp[s:e, pts] = d
            active[s:e, pts] = True
            for edge, before, row in ((s, True, 0), (e - 1, False, -1)):
                sl, w = _fade(edge, ease_frames, before, n)
                w = w * ~foot[sl]  # fades stop at the leg's neighbouring contacts
                disp[sl, pts] += w[:, None, None] * d[row][None]
                fade[sl, pts] += w[:, None]
    over = fade > 1.0
    disp[over] /= fade[over][:, None]
    pinned = np.where(active, 1.0, np.minimum(fade, 1.0))
    return pos + disp, active | (fade > 0), pinned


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


def _root_shift(targets: np.ndarray, active: np.ndarray, hip: np.ndarray, reach: np.ndarray) -> np.ndarray:
    """Smallest vertical root shift (frames,) that brings every active target within reach.

    Parameters
    ----------
    targets : (frames, points, 3); active : (frames, points) bool
    hip : (frames, points, 3)
        Position of the hip of each point's leg.
    reach : (frames, points) or (points,)
        Largest hip-to-point distance allowed.

    For each point, shifting the hip by h along +Y keeps |target - hip - h ŷ| <= reach for h in
    [d_y - s, d_y + s], s = sqrt(reach² - |d_xz|²); the shift nearest 0 in the intersection of
    these intervals is taken (their midpoint when they do not meet). Points out of reach
    along the ground (|d_xz| > reach) do not count.
    """
    d = targets - hip
    dx, dz = d[..., GROUND[0]], d[..., GROUND[1]]
    s2 = reach**2 - dx**2 - dz**2
    # A target out of reach along the ground cannot be helped by moving the hip up or down
    # (the nearest it could come is with the hip at the target's height): leave it to the IK.
    use = active & (s2 > 0.0)
    s = np.sqrt(np.maximum(s2, 0.0))
    lo = np.where(use, d[..., UP] - s, -np.inf).max(axis=1)
    hi = np.where(use, d[..., UP] + s, np.inf).min(axis=1)
    h = np.clip(0.0, lo, hi)
    clash = lo > hi
    h[clash] = 0.5 * (lo[clash] + hi[clash])
    return np.where(np.isfinite(h), h, 0.0)


def _envelope(need: np.ndarray, half: int) -> np.ndarray:
    """A smooth curve at least as far from 0 as ``need`` (frames,), of the same sign.

    The largest need within ``half`` frames, averaged over the same window: each frame's own
    need lies in every window averaged at it, so the result never falls short, and the root
    glides instead of following the per-frame need's kinks.
    """
    if half <= 0 or not need.any():
        return need
    size = 2 * half + 1
    out = np.zeros_like(need)
    for sign in (-1.0, 1.0):
        part = np.maximum(sign * need, 0.0)
        if part.any():
            out += sign * uniform_filter1d(maximum_filter1d(part, size, mode="nearest"), size, mode="nearest")
    # Where lowering and raising needs meet they cancel in part; keep each frame's own need.
    return np.where(np.abs(out) >= np.abs(need), out, need)


def _lift(
    pos: np.ndarray,
    targets: np.ndarray,
    active: np.ndarray,
    shift: np.ndarray,
    contacts: Contacts,
    usable: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Targets kept off the floor: no foot joint is asked to be below its rest height.

    Inside a foot contact each joint is clamped on its own (the planted one is on the floor
    already). Elsewhere (the fades, and frames where the clip itself, or the root shift, puts
    a foot below the floor) the whole foot is raised by its deepest joint's depth, so the ankle
    and toe targets keep their distance (the bone between them cannot stretch).
    """
    rest = contacts.ground.rest
    # Where each joint would be: its target, or where the root shift alone takes it.
    where = np.where(active[..., None], targets, pos + np.eye(3)[UP] * shift[:, None, None])
    depth = np.maximum(rest - where[..., UP], 0.0) * usable
    targets = where
    for leg in range(len(contacts.feet.sides)):
        pts = np.flatnonzero(contacts.feet.leg == leg)
        planted = contacts.mask[:, pts].any(axis=1)
        raise_by = np.where(planted, 0.0, depth[:, pts].max(axis=1))
        targets[:, pts, UP] += raise_by[:, None]
        active[:, pts] |= (raise_by > 0)[:, None]
        inside = planted[:, None] & active[:, pts]
        targets[:, pts, UP] = np.where(inside, np.maximum(targets[:, pts, UP], rest[pts]), targets[:, pts, UP])
    # Untouched joints keep their original positions as (unused) targets.
    targets[~active] = pos[~active]
    return targets, active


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

    The stages: targets for the planted joints (``contact_targets``), the legs that can be
    solved (``_legs``), the root height where a target is out of reach (``_root_height``),
    lifting joints out of the floor (``_lift``), the IK per leg (``_solve_leg``), and the new
    rotations and root height written into the channels (``_write_channels``).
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
    shift, up_local = _root_height(motion, contacts, legs, targets, active, pinned, ease, params)
    if params.lift:
        targets, active = _lift(pos, targets, active, shift, contacts, usable)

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


def _root_height(
    motion: Motion,
    contacts: Contacts,
    legs: list[tuple[int, int, int, int]],
    targets: np.ndarray,
    active: np.ndarray,
    pinned: np.ndarray,
    ease: int,
    params: CleanupParams,
) -> tuple[np.ndarray, np.ndarray]:
    """The root's vertical shift (frames,), skeleton units, where a planted joint is out of its
    leg's reach (0 where none is, or without ``params.root``), and the world up axis in the
    root's parent frame (frames, 3), where its translation lives. Moves ``targets`` of the
    joints that are not held with the root, in place."""
    sk, feet, n = motion.skeleton, contacts.feet, motion.n_frames
    wr, wp = world_transforms(motion)
    ltr = local_translations(motion)
    hip_of = np.zeros(feet.n_points, dtype=np.int64)
    reach = np.full((n, feet.n_points), np.inf)
    for i, h, k, a in legs:
        straight = np.linalg.norm(ltr[0, k]) + np.linalg.norm(ltr[0, a])
        for p in np.flatnonzero(feet.leg == i):
            j = feet.joints[p]
            hip_of[p] = h
            # The toe's reach adds the foot (the ankle's angle is free).
            limit = straight + (np.linalg.norm(ltr[0, j]) if j != a else 0.0)
            ext = np.linalg.norm(wp[:, j] - wp[:, h], axis=-1)
            # Near a straight knee a small reach costs a large bend: each frame may extend only
            # part of the way it has left, and never beyond the clip's own largest extension.
            reach[:, p] = np.minimum(ext.max(), ext + params.reach * (limit - ext))
    root = travelling_root(sk, [motion])
    up_local = np.zeros((n, 3))
    up_local[:, UP] = 1.0
    if sk.parents[root] >= 0:
        up_local = np.einsum("fba,fb->fa", wr[:, sk.parents[root]], up_local)
    cols = sk.position_columns[root]
    needed_axes = np.abs(up_local).max(axis=0) > 1e-12
    shift = np.zeros(n)
    if params.root and legs and np.all(cols[needed_axes] >= 0):
        limit = params.max_root_shift * contacts.ground.scale
        need = np.clip(_root_shift(targets, active, wp[:, hip_of], reach), -limit, limit)
        shift = _envelope(need, ease)
        # A foot that is not held follows the root down (or up), in proportion: otherwise a
        # straight swing leg would have to bend a lot to keep its foot where it was.
        targets[..., UP] += np.where(active, (1.0 - pinned) * shift[:, None], 0.0)
    return shift, up_local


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
