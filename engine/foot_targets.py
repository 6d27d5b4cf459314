"""Where the cleanup asks the foot joints to be (paper §3.7, NOTES "Footskate cleanup"): held
at their contact's mean on the floor during each contact, the correction eased in and out
around it (``contact_targets``), and no foot joint below the floor (``lift_targets``).
``footskate.cleanup`` then moves the legs to these targets."""

from __future__ import annotations

import numpy as np

from .contacts import Contacts, runs
from .motion import UP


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


def lift_targets(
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
