"""Foot contacts: when a foot joint is planted on the floor (paper §3.7, NOTES "Footskate cleanup").

A foot joint (ankle or toe) is in contact on a frame when its speed and its height above the
floor are both low. Both thresholds are relative to the body's size
(``kinematics.body_height(motion, from_root=True)``), and the speed is measured per second
over a fixed time span, so one setting works for the Bandai
captures (cm, 30 fps) and the CMU ones (~5.64 cm units, 120 fps).

Two thresholds per quantity give hysteresis: a contact is a run of frames under the loose
("stay") thresholds that contains at least one frame under the strict ("enter") ones, as in
double-threshold edge linking. Runs shorter than a minimum duration are dropped.

The floor is estimated from a clip, not assumed at 0: each foot joint's *rest height* is a low
percentile of its height (the height it has when planted; the Bandai ankle sits ~12 cm above
the ground, its toe ~4 cm). The floor is the lowest rest height. A ground estimated on B can
be reused on B' so that B' is judged against B's floor (``analogy.py`` does).

The up axis is +Y, as everywhere in the engine.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .errors import EngineError
from .kinematics import body_height, positions
from .motion import UP, Motion, Skeleton

_ANKLE_WORDS = ("ankle", "foot")  # in order of preference
_TOE_WORDS = ("toe", "toes", "toebase", "ball")
_SIDE_WORDS = {"l": "L", "left": "L", "r": "R", "right": "R"}


class FootError(EngineError):
    """No usable foot joints (none found by name, or a named one is missing)."""


@dataclass(frozen=True, eq=False)
class Feet:
    """The legs of a skeleton and their foot joints.

    Attributes
    ----------
    joints : ndarray of int, (points,)
        Foot joints whose contacts are detected (each leg's ankle, then its toe if any).
    leg : ndarray of int, (points,)
        Which leg (index into ``sides`` / ``ankles``) each foot joint belongs to.
    part : tuple of str, (points,)
        ``"ankle"`` or ``"toe"``.
    sides : tuple of str, (legs,)
        ``"L"``, ``"R"`` (or ``"leg0"``… when the names do not say).
    ankles : ndarray of int, (legs,)
        Each leg's ankle joint; its parent is taken as the knee, the knee's parent as the hip.
    toes : ndarray of int, (legs,)
        Each leg's toe joint (a child of the ankle), -1 if it has none.
    """

    joints: np.ndarray
    leg: np.ndarray
    part: tuple[str, ...]
    sides: tuple[str, ...]
    ankles: np.ndarray
    toes: np.ndarray

    @property
    def n_points(self) -> int:
        return int(self.joints.size)

    def names(self, skeleton: Skeleton) -> list[str]:
        return [skeleton.names[j] for j in self.joints]


def _tokens(name: str) -> list[str]:
    """Lower-case words of a joint name: ``LeftToeBase`` -> left, toe, base; ``Foot_L`` -> foot, l;
    a namespace prefix (``mixamorig:``) is dropped."""
    name = name.rsplit(":", 1)[-1]
    words = re.findall(r"[A-Z]+(?=[A-Z][a-z])|[A-Z]?[a-z]+|[A-Z]+|\d+", name)
    return [w.lower() for w in words]


def _classify(name: str) -> tuple[str | None, str | None]:
    """(side "L"/"R" or None, part "ankle"/"toe" or None) from a joint name."""
    side = part = None
    toks = _tokens(name)
    for t in toks:
        if t in _SIDE_WORDS:
            side = _SIDE_WORDS[t]
        # "lfoot", "rtoe": a side letter glued to a part word
        elif t[:1] in ("l", "r") and (t[1:] in _ANKLE_WORDS or t[1:] in _TOE_WORDS):
            side = _SIDE_WORDS[t[:1]]
            toks = [*toks, t[1:]]
    if "end" in toks or "site" in toks or "tip" in toks:
        return side, None  # "LeftToe_End": a helper bone past the toe, not a joint to plant
    if any(t in _TOE_WORDS for t in toks):
        part = "toe"
    elif any(t in _ANKLE_WORDS for t in toks):
        part = "ankle"
    return side, part


def _depth(skeleton: Skeleton, j: int) -> int:
    d = 0
    while skeleton.parents[j] >= 0:
        j = int(skeleton.parents[j])
        d += 1
    return d


def find_feet(skeleton: Skeleton, names: Sequence[Sequence[str]] | None = None) -> Feet:
    """The legs' ankle and toe joints, by name.

    Parameters
    ----------
    skeleton : Skeleton
    names : sequence of (ankle,) or (ankle, toe) name tuples, one per leg, optional
        Name the foot joints explicitly, for skeletons whose names the patterns miss
        (``[("LeftAnkle", "LeftToe"), ("RightAnkle", "RightToe")]``). By default they are found
        by name: an ankle is a joint named foot/ankle, a toe one named toe/toes/toebase/ball, each
        with a side marker (L, R, Left, Right, as a word or glued: ``Foot_L``, ``LeftAnkle``,
        ``lfoot``). The toe must be a child of the ankle.

    Raises
    ------
    FootError
        A named joint is missing, a toe is not a child of its ankle, or no legs were found.
    """
    sk = skeleton
    ankles: list[int] = []
    toes: list[int] = []
    sides: list[str] = []
    if names is not None:
        for i, leg in enumerate(names):
            if not 1 <= len(leg) <= 2:
                raise FootError(f"a leg is named by (ankle,) or (ankle, toe), not {tuple(leg)!r}")
            try:
                a = sk.index(leg[0])
                t = sk.index(leg[1]) if len(leg) == 2 and leg[1] else -1
            except KeyError as e:
                raise FootError(f"foot joints: {e.args[0]}") from None
            if t >= 0 and sk.parents[t] != a:
                raise FootError(f"foot joints: {sk.names[t]!r} is not a child of {sk.names[a]!r}")
            ankles.append(a)
            toes.append(t)
            sides.append(_classify(sk.names[a])[0] or f"leg{i}")
    else:
        found: dict[tuple[str, str], list[int]] = {}
        for j, n in enumerate(sk.names):
            side, part = _classify(n)
            if side and part:
                found.setdefault((side, part), []).append(j)
        for side in ("L", "R"):
            cands = found.get((side, "ankle"), [])
            if not cands:
                continue
            # Prefer "ankle" over "foot", then the joint nearest the root ("LeftFoot" over "LeftFootHelper").
            cands.sort(key=lambda j: (_ANKLE_WORDS.index(_classify_word(sk.names[j])), _depth(sk, j)))
            a = cands[0]
            kids = [t for t in found.get((side, "toe"), []) if sk.parents[t] == a]
            ankles.append(a)
            toes.append(kids[0] if kids else -1)
            sides.append(side)
    if not ankles:
        raise FootError("no foot joints found by name (foot/ankle/toe with L/R); name them explicitly")
    for a in ankles:
        if _depth(sk, a) < 3:
            raise FootError(f"foot joint {sk.names[a]!r} has no hip and knee above it")
    joints, leg, part = [], [], []
    for i, (a, t) in enumerate(zip(ankles, toes, strict=True)):
        joints.append(a)
        leg.append(i)
        part.append("ankle")
        if t >= 0:
            joints.append(t)
            leg.append(i)
            part.append("toe")
    return Feet(
        joints=np.array(joints, dtype=np.int64),
        leg=np.array(leg, dtype=np.int64),
        part=tuple(part),
        sides=tuple(sides),
        ankles=np.array(ankles, dtype=np.int64),
        toes=np.array(toes, dtype=np.int64),
    )


def _classify_word(name: str) -> str:
    toks = _tokens(name)
    toks += [t[1:] for t in toks if t[:1] in ("l", "r")]
    return next(w for w in _ANKLE_WORDS if w in toks)


@dataclass(frozen=True)
class Ground:
    """Where the floor is.

    Attributes
    ----------
    rest : ndarray, (points,)
        Height (world Y, skeleton units) of each foot joint when planted (the 2nd percentile of
        its height over the clip: 11.7 cm for the Bandai ankle, 4.3 cm for its toe joint).
    floor : float
        The lowest rest height: the floor level the feet stand on, as far as the joints show.
    scale : float
        Body size (``kinematics.body_height(motion, from_root=True)``, skeleton units) the
        thresholds are relative to.
    """

    rest: np.ndarray
    floor: float
    scale: float


def estimate_ground(motion: Motion, feet: Feet, percentile: float = 2.0) -> Ground:
    """Rest heights from a low percentile of each foot joint's height over the clip.

    A low percentile rather than the minimum, so that one noisy frame (or a foot briefly
    pushed through the floor) does not set the floor.
    """
    y = positions(motion)[:, feet.joints, UP]
    rest = np.percentile(y, percentile, axis=0)
    return Ground(rest=rest, floor=float(rest.min()), scale=body_height(motion, from_root=True))


@dataclass(frozen=True)
class ContactParams:
    """Thresholds of contact detection, relative to the body size H
    (``kinematics.body_height(motion, from_root=True)``: 133 cm on the Bandai skeleton, 23.4
    units on CMU's).

    Attributes
    ----------
    speed_enter, speed_stay : float
        H per second. A contact starts below ``speed_enter`` and lasts while under ``speed_stay``
        (both present on the same run of frames: hysteresis). A planted Bandai foot moves
        < 0.05 H/s, a swinging one 1–5 H/s; a heel lifting off passes 0.2 H/s within a frame
        or two, so the contact ends before the foot has visibly left the floor.
    height_enter, height_stay : float
        H above the joint's rest height (2.7 and 4 cm on Bandai).
    min_duration : float
        Seconds; shorter contacts are dropped (a running stride plants a foot ~0.1 s).
    span : float
        Seconds the speed is measured over (central difference across this span), so that
        120 fps noise is not amplified 4× relative to 30 fps.
    """

    speed_enter: float = 0.1
    speed_stay: float = 0.2
    height_enter: float = 0.02
    height_stay: float = 0.03
    min_duration: float = 0.06
    span: float = 2.0 / 30.0


@dataclass(frozen=True, eq=False)
class Contacts:
    """Per-frame foot contacts of one clip.

    Attributes
    ----------
    feet : Feet
    ground : Ground
    mask : ndarray of bool, (frames, points)
        True where the foot joint is planted.
    """

    feet: Feet
    ground: Ground
    mask: np.ndarray

    @property
    def n_contacts(self) -> int:
        return len(self.intervals())

    def intervals(self) -> list[tuple[int, int, int]]:
        """(point, start, end) of every contact, end exclusive, sorted by point then start."""
        return [(p, s, e) for p in range(self.mask.shape[1]) for s, e in runs(self.mask[:, p])]

    def leg_intervals(self) -> list[tuple[int, int, int]]:
        """(leg, start, end) of every foot contact (ankle or toe planted), sorted by start."""
        out = []
        for leg in range(len(self.feet.sides)):
            m = self.mask[:, self.feet.leg == leg].any(axis=1)
            out += [(leg, s, e) for s, e in runs(m)]
        return sorted(out, key=lambda x: (x[1], x[0]))


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, end) of each run of True in a 1-D mask, end exclusive."""
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(), strict=True))


def _hysteresis(strict: np.ndarray, loose: np.ndarray, min_len: int) -> np.ndarray:
    """Runs of ``loose`` (frames, points) that contain a ``strict`` frame and last >= min_len frames."""
    loose = loose | strict
    n, k = loose.shape
    pad = np.zeros((1, k), dtype=bool)
    starts = np.concatenate([pad, loose]).astype(np.int8)
    label = np.cumsum(np.diff(starts, axis=0) == 1, axis=0) * loose  # run id per frame, 0 outside
    out = np.zeros_like(loose)
    for p in range(k):  # a handful of foot joints
        lab = label[:, p]
        count = np.bincount(lab, minlength=1)
        hit = np.bincount(lab, weights=strict[:, p], minlength=count.size) > 0
        good = hit & (count >= min_len)
        good[0] = False
        out[:, p] = good[lab]
    return out


def speeds(pos: np.ndarray, frame_time: float, span: float) -> np.ndarray:
    """Speed (units/s) of points (frames, points, 3) by a central difference over ~``span`` seconds."""
    k = max(1, int(round(0.5 * span / frame_time)))
    n = pos.shape[0]
    hi = np.minimum(np.arange(n) + k, n - 1)
    lo = np.maximum(np.arange(n) - k, 0)
    dt = np.maximum(hi - lo, 1)[:, None] * frame_time
    return np.linalg.norm(pos[hi] - pos[lo], axis=-1) / dt


def detect_contacts(
    motion: Motion,
    feet: Feet | None = None,
    ground: Ground | None = None,
    params: ContactParams | None = None,
) -> Contacts:
    """Contacts of every foot joint of a clip.

    Parameters
    ----------
    motion : Motion
    feet : Feet, optional
        ``find_feet(motion.skeleton)`` by default.
    ground : Ground, optional
        The floor to measure heights from (and the body height the thresholds scale with);
        estimated from ``motion`` by default. Pass B's ground to judge B' on B's floor.
    params : ContactParams, optional

    Returns
    -------
    Contacts
    """
    feet = feet or find_feet(motion.skeleton)
    ground = ground or estimate_ground(motion, feet)
    params = params or ContactParams()
    pos = positions(motion)[:, feet.joints]
    h = ground.scale
    v = speeds(pos, motion.frame_time, params.span) / h
    z = (pos[..., UP] - ground.rest) / h
    strict = (v < params.speed_enter) & (z < params.height_enter)
    loose = (v < params.speed_stay) & (z < params.height_stay)
    min_len = max(1, int(np.ceil(params.min_duration / motion.frame_time - 1e-9)))
    return Contacts(feet=feet, ground=ground, mask=_hysteresis(strict, loose, min_len))


def retime_contacts(contacts: Contacts, source_frames: np.ndarray) -> Contacts:
    """Contacts carried onto another timeline: frame i takes the contacts of source frame
    ``source_frames[i]`` (fractional, rounded to the nearest).

    B' slides where B was planted, which is why B' is cleaned at all: detected on B' itself,
    a sliding foot moves too fast to count as planted. So analogize detects contacts on B and
    carries them through the retiming (§3.6's ``b_of_b_prime``); the phase of the gait is B's.
    """
    n = contacts.mask.shape[0]
    idx = np.clip(np.rint(np.asarray(source_frames, dtype=float)).astype(np.int64), 0, n - 1)
    return Contacts(feet=contacts.feet, ground=contacts.ground, mask=contacts.mask[idx])
