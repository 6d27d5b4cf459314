"""What every view of a stick figure shares: bones, limb sides, the facing direction, a fixed camera.

The previews, the curve plots and the browser player all draw the same points, the world
positions of every joint then every End Site (``engine.kinematics.positions``), joined to
their parents. Y is up, as in BVH practice.
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass

import numpy as np

from engine.kinematics import body_height, positions
from engine.motion import GROUND, UP, Motion, Skeleton, from_ground, travelling_root

UP_VECTOR = np.eye(3)[UP]


class VizError(ValueError):
    """Bad input to a view (no motions, an unknown DOF, an unsupported file type …)."""

# One colour per side of the body, all strongly saturated so that a figure's pixels can be
# told from the grey floor and black text by saturation alone (the tests rely on that).
SIDE_COLOURS = ("#2a7a3f", "#1f5fbf", "#d0452b")  # centre, left, right
SIDE_NAMES = ("centre", "left", "right")

_LIMB_WORDS = (
    "hand|foot|arm|leg|shoulder|hip|knee|elbow|wrist|ankle|toe|collar|clavicle|thigh|shin|finger|thumb|eye|ear"
)
_LEFT = [
    re.compile(r"left", re.I),
    re.compile(r"(^|[_\-.\s:])[Ll]($|[_\-.\s:\d])"),  # Shoulder_L, L_Arm, arm.l
    re.compile(r"^L[A-Z]"),  # LHipJoint, LThumb (CMU)
    re.compile(rf"^l({_LIMB_WORDS})", re.I),  # lhand (CMU); not "lowerback"
]
_RIGHT = [
    re.compile(r"right", re.I),
    re.compile(r"(^|[_\-.\s:])[Rr]($|[_\-.\s:\d])"),
    re.compile(r"^R[A-Z]"),
    re.compile(rf"^r({_LIMB_WORDS})", re.I),
]


def name_side(name: str) -> int:
    """0 (centre or unknown), 1 (left) or 2 (right) from a joint name's usual markers."""
    if any(p.search(name) for p in _LEFT):
        return 1
    if any(p.search(name) for p in _RIGHT):
        return 2
    return 0


def point_parents(skeleton: Skeleton) -> np.ndarray:
    """Parent of every drawn point (joints then End Sites), -1 for the root, (points,)."""
    return np.concatenate([skeleton.parents, skeleton.end_parents]).astype(np.int64)


def point_sides(skeleton: Skeleton) -> np.ndarray:
    """Body side of every drawn point, (points,) of 0/1/2 (see ``name_side``).

    A joint whose name carries no marker takes its parent's side, so the unmarked toes of a
    marked foot, and every End Site, are coloured with their limb.
    """
    return np.array(_sides(skeleton.names, tuple(skeleton.parents), tuple(skeleton.end_parents)), dtype=np.int64)


@functools.lru_cache(maxsize=64)
def _sides(names: tuple[str, ...], parents: tuple[int, ...], end_parents: tuple[int, ...]) -> tuple[int, ...]:
    # Memoised by topology: a report draws many clips of few skeletons, so the name patterns
    # are matched once per skeleton, not once per clip.
    sides = [0] * len(names)
    for j, name in enumerate(names):
        own = name_side(name)
        sides[j] = own if own or parents[j] < 0 else sides[parents[j]]
    return tuple(sides) + tuple(sides[p] for p in end_parents)


@dataclass(frozen=True, eq=False)
class Stick:
    """The drawable part of a clip: the travelling root and everything below it.

    Still joints above the travelling root (Bandai's ``joint_Root`` at the world origin) are
    left out: drawn, they would pin a long bone from the origin to the walking hips.

    Attributes
    ----------
    points : ndarray, (frames, points, 3)
        World positions, skeleton units.
    bones : ndarray of int, (bones, 2)
        (child, parent) pairs indexing ``points``.
    sides : ndarray of int, (points,)
        0 centre, 1 left, 2 right.
    parents : ndarray of int, (points,)
        Parent of each point in ``points`` (-1 for the root).
    root : int
        The travelling root's index in ``points``.
    """

    points: np.ndarray
    bones: np.ndarray
    sides: np.ndarray
    parents: np.ndarray
    root: int

    @classmethod
    def of(cls, motion: Motion) -> Stick:
        sk = motion.skeleton
        return motion.derived("viz.stick", lambda m: cls._build(m, sk))

    @classmethod
    def _build(cls, motion: Motion, sk: Skeleton) -> Stick:
        root = travelling_root(sk, [motion])
        par = point_parents(sk)
        keep = np.zeros(par.size, dtype=bool)
        keep[root] = True
        # Parents precede children (joints), and End Sites follow every joint.
        for i in range(par.size):
            if par[i] >= 0 and keep[par[i]]:
                keep[i] = True
        new = np.full(par.size, -1, dtype=np.int64)
        new[keep] = np.arange(int(keep.sum()))
        parents = np.where(par[keep] >= 0, new[np.maximum(par[keep], 0)], -1)
        parents[new[root]] = -1
        child = np.flatnonzero(parents >= 0)
        return cls(
            points=positions(motion)[:, keep],
            bones=np.stack([child, parents[child]], axis=1),
            sides=point_sides(sk)[keep],
            parents=parents,
            root=int(new[root]),
        )


def floor_height(motions: list[Motion]) -> float:
    """Height of the ground: the lowest of each clip's median per-frame lowest point.

    The median of the per-frame minimum is where the feet stand for most of a clip, jumps
    and single bad frames aside; the lowest over clips keeps one ground for every row so a
    B' that floats or sinks shows it.
    """
    return float(min(np.median(Stick.of(m).points[..., UP].min(axis=1)) for m in motions))


def forward_direction(motion: Motion) -> np.ndarray:
    """A horizontal unit vector, (3,), along which the clip's character mostly faces or travels.

    The net horizontal displacement of the travelling root when it covers more than half a
    body height (a walk, a run, a turn: its mean heading). Otherwise (standing, waving) the
    minor horizontal axis of the root-relative body, which is front-to-back for a person
    (shoulders and hips are wider than a body is deep), signed so that the feet's End Sites
    (toes) point forward.
    """
    stick = Stick.of(motion)
    return forward_of_points(stick.points, stick.root, body_height(motion), stick.parents)


def forward_of_points(
    points: np.ndarray, root: int, height: float, parents: np.ndarray | None = None
) -> np.ndarray:
    """``forward_direction`` for positions (frames, points, 3): the root's travel, else the
    body's minor horizontal axis, signed by the toes when ``parents`` tells End Sites apart
    (unsigned without it)."""
    p = np.asarray(points, dtype=np.float64)
    r = p[:, root]
    disp = r[-1, GROUND] - r[0, GROUND]
    height = max(height, 1e-9)
    if np.hypot(*disp) > 0.5 * height:
        f = disp
    else:
        rel = (p[..., GROUND] - r[:, None, GROUND]).reshape(-1, 2)
        rel = rel - rel.mean(axis=0)
        _, vecs = np.linalg.eigh(rel.T @ rel)
        f = vecs[:, 0]
        if parents is not None:
            # End Sites are the points nobody descends from; the low ones are toes.
            leaves = np.setdiff1d(np.arange(p.shape[1]), parents)
            low = leaves[np.mean(p[:, leaves, UP], axis=0) < np.median(p[..., UP].min(axis=1)) + 0.15 * height]
            if low.size:
                toe = (p[:, low] - p[:, parents[low]])[..., GROUND].mean(axis=(0, 1))
                if toe @ f < 0:
                    f = -f
    n = np.hypot(*f)
    if n < 1e-12:
        return from_ground([0.0, 1.0])  # +Z
    return from_ground(f / n)


@dataclass(frozen=True)
class Camera:
    """A fixed orthographic camera with a level view (no elevation).

    Attributes
    ----------
    right : ndarray, (3,)
        Horizontal unit vector that maps to screen x (to the right).
    toward_viewer : ndarray, (3,)
        Horizontal unit vector from the subject toward the camera (for depth order).

    Screen y is world +Y, so the floor is a horizontal line and heights are true to scale.
    """

    right: np.ndarray
    toward_viewer: np.ndarray

    @classmethod
    def three_quarter(cls, forward: np.ndarray, azimuth_deg: float = 30.0) -> Camera:
        """A side view (the character travels to the right) turned ``azimuth_deg`` toward its front.

        A pure side view hides the far limbs behind the near ones; turning a little toward
        the front separates left from right while the stride still reads from the side.
        """
        f = np.asarray(forward, dtype=float)
        side = np.cross(f, UP_VECTOR)  # the character's right-hand side: the camera looks at it
        a = np.deg2rad(azimuth_deg)
        v = np.cos(a) * side + np.sin(a) * f
        v /= np.linalg.norm(v)
        right = np.cross(UP_VECTOR, v)
        return cls(right=right / np.linalg.norm(right), toward_viewer=v)

    def screen_x(self, points: np.ndarray) -> np.ndarray:
        """Screen x of world points (..., 3), world units."""
        return np.asarray(points) @ self.right

    def depth(self, points: np.ndarray) -> np.ndarray:
        """Larger is nearer the camera, (...,)."""
        return np.asarray(points) @ self.toward_viewer
