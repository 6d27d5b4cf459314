"""Cycle-aware alignment of locomotion: phase to phase, step by step (extends paper §3.2).

The paper aligns A to B by one end-to-end DTW (§3.2, Eq. 2), after the user has picked start
and end frames. For locomotion with different numbers of cycles (a walk of 7 gait cycles
against a run of 2.5, a long walk against a short dash) no monotone end-to-end path can match
phase to phase: it must stretch a few of A's strides over all of B's, or squeeze many into
few. NOTES 20 measured the cost (gain 1.02 with all of A, 1.16 with a hand-picked stretch of
B's number of strides from the middle of A) and pointed here: cut the clips into cycles and
match them phase to phase; the start and end of a capture are not typical.

Here a clip is cut at its *foot strikes*: the first frame of each foot contact
(``contacts.detect_contacts``, B's and A's own), except contacts already under way at the
first frame. Consecutive strikes of alternating feet bound a *step*; two steps make a gait
cycle. Each B step is matched to the A step that starts with the same foot in one chosen A
cycle, linearly in time between the strikes (the strikes themselves match exactly), and every
A cycle away from A's start and end is used in turn: each gives A sampled once per B frame, and
the fit (``model.py``) takes them all as example pairs, so the style change is averaged over
all cycles of all takes. A' follows A through the A'→A DTW (NOTES 13: same content, so the
DTW is reliable), composed with the cycle map. B frames before B's first strike or after its
last continue the neighbouring step's map.

The decision is automatic (``is_cyclic``): both A and B must show at least ``MIN_STEPS``
alternating steps; in-place motions (waves, raises: no strikes) and short clips keep the DTW.

Units: frames (fractional where sampled), rates in A frames per B frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .align import AlignmentError
from .contacts import Feet, detect_contacts
from .motion import Motion
from .warp import interpolate

# A step shorter than this is not a step: on the 120 fps CMU walk one contact was found twice,
# 3 frames apart. Bandai steps last 0.35-0.55 s walking, 0.37-0.45 s running.
MIN_STEP_SECONDS = 0.2

# 3 steps = 1.5 gait cycles. The shortest captured run in data_samples/ (run_active_001, 68
# frames, 2.3 s) has 4 strikes, i.e. 3 steps; the waves and raises have none. With fewer than
# 3 steps a clip has no complete cycle away from its ends to take its phase from.
MIN_STEPS = 3


@dataclass(frozen=True)
class Strikes:
    """Foot strikes of a clip, alternating between feet.

    Attributes
    ----------
    frames : ndarray of int, (strikes,)
        First frame of each foot contact, increasing; contacts under way at frame 0 are left out.
    legs : ndarray of int, (strikes,)
        Which leg (index into ``Feet.sides``) struck; consecutive entries differ.
    """

    frames: np.ndarray
    legs: np.ndarray

    @property
    def n_steps(self) -> int:
        return max(int(self.frames.size) - 1, 0)


def foot_strikes(motion: Motion, feet: Feet | None = None) -> Strikes:
    """Foot strikes from the clip's own contacts (``contacts.detect_contacts``).

    Where one leg strikes twice with no strike of the other between (a shuffle, a missed
    contact), the later strike is kept, so steps always alternate; a strike less than
    ``MIN_STEP_SECONDS`` after the previous one is dropped.
    """
    contacts = detect_contacts(motion, feet)
    found = sorted((s, leg) for leg, s, _ in contacts.leg_intervals() if s > 0)
    gap = MIN_STEP_SECONDS / motion.frame_time
    frames: list[int] = []
    legs: list[int] = []
    for s, leg in found:
        if legs and legs[-1] == leg:
            frames[-1] = s
        elif not frames or s - frames[-1] >= gap:
            frames.append(s)
            legs.append(leg)
    return Strikes(frames=np.array(frames, dtype=np.int64), legs=np.array(legs, dtype=np.int64))


def is_cyclic(strikes: Strikes) -> bool:
    """Enough alternating steps (``MIN_STEPS``) for phase-to-phase alignment."""
    return strikes.n_steps >= MIN_STEPS


def a_cycles(strikes: Strikes, most: int | None = None) -> list[int]:
    """Index of the first strike of each A cycle to align B against.

    A cycle is two steps, strikes j, j+1, j+2. Non-overlapping cycles from the first strike on;
    with three or more, the first and last are left out (NOTES 20: the start and end of a
    capture are not typical). ``most``: keep at most that many, the ones nearest A's middle.
    """
    starts = list(range(0, strikes.frames.size - 2, 2))
    starts = starts[1:-1] if len(starts) >= 3 else starts
    if most is not None and len(starts) > most:
        drop = (len(starts) - most) // 2
        starts = starts[drop : drop + most]
    return starts


def cycle_map(b: Strikes, n_b: int, a: Strikes, cycle: int, n_a: int) -> tuple[np.ndarray, np.ndarray]:
    """Where each B frame samples A, step by step against one A cycle.

    Parameters
    ----------
    b : Strikes
        B's strikes, at least one step.
    n_b : int
        B's length, frames.
    a : Strikes
        A's strikes.
    cycle : int
        First strike of the A cycle (``a_cycles``): its steps start at strikes ``cycle`` and
        ``cycle + 1``, with different feet.
    n_a : int
        A's length, frames.

    Returns
    -------
    times : ndarray, (n_b,)
        Fractional A frame sampled by each B frame, in [0, n_a - 1]. Increasing within each B
        step; it starts again at each B strike (every B step goes to the same A cycle).
    rate : ndarray, (n_b,)
        A frames per B frame (d times / dt within the step), > 0.
    """
    if b.n_steps < 1:
        raise AlignmentError("B needs at least one step (two strikes) for a cycle map")
    if not 0 <= cycle <= a.frames.size - 3:
        raise AlignmentError(f"A cycle {cycle} needs strikes {cycle}..{cycle + 2}; A has {a.frames.size}")
    t = np.arange(n_b, dtype=float)
    k = np.clip(np.searchsorted(b.frames, t, side="right") - 1, 0, b.n_steps - 1)  # B step of each frame
    b0, b1 = b.frames[k].astype(float), b.frames[k + 1].astype(float)
    same = a.legs[cycle] == b.legs[k]
    i = np.where(same, cycle, cycle + 1)  # the A step starting with B's step's foot
    a0, a1 = a.frames[i].astype(float), a.frames[i + 1].astype(float)
    rate = (a1 - a0) / (b1 - b0)
    times = a0 + (t - b0) * rate
    return np.clip(times, 0.0, n_a - 1.0), rate


def follow(times: np.ndarray, rate: np.ndarray, times_of: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Carry a map onto another clip through a per-frame correspondence (A' through A'→A).

    Parameters
    ----------
    times, rate : ndarray, (n_b,)
        Fractional A frame and A frames per B frame (``cycle_map``).
    times_of : ndarray, (n_a,)
        Fractional A' frame of each A frame (``warp.source_times`` of the A'→A DTW path).

    Returns
    -------
    times, rate : ndarray, (n_b,)
        Fractional A' frame and A' frames per B frame.
    """
    grid = np.arange(times_of.size, dtype=float)
    slope = np.gradient(times_of) if times_of.size > 1 else np.ones(1)
    return np.interp(times, grid, times_of), np.interp(times, grid, slope) * rate


def unwrap(times: np.ndarray, rate: np.ndarray) -> np.ndarray:
    """A monotone timing curve with the map's local rate: the A time elapsed at each B frame,
    from ``times[0]`` (the S_{A→B} of §3.6 for a map that starts again every step), (n_b,)."""
    return times[0] + np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]))])


def sample(x: np.ndarray, times: np.ndarray, rate: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """A DOF matrix sampled along a cycle map, (n_b, dofs).

    Poses are interpolated (``warp.interpolate``: an interpolating spline, NOTES 11). A
    per-frame increment DOF (root deltas, ``delta``) is the increment per A frame there, times
    the map's rate, so that B covers the ground A covers in the matched stretch (NOTES 15 warps
    integrated positions instead; a map that starts again every step has no position to warp).

    Parameters
    ----------
    x : ndarray, (n_a, dofs)
    times, rate : ndarray, (n_b,)
    delta : ndarray of bool, (dofs,)
    """
    out = interpolate(x, times)
    out[:, delta] *= rate[:, None]
    return out
