"""Timing analogies and the inverse time warp (paper §3.6, Eqs. 8–10, NOTES 12, 14).

The alignment curves are functions of B's frame index j: S_A(j) is the A frame matched to B
frame j, S_A'(j) the A' frame. They are analogised like a DOF (Eq. 8) with the model of
``model.py`` and no prior toward a = 1 (NOTES 14); applied to S_B(j) = j (Eq. 9) this gives
the B' time of each B frame. That curve is refined into a strictly increasing uniform
quadratic B-spline (NOTES 12), inverted (Eq. 10), and B̃' is resampled at the B time of each
B' frame, so B' has its own length and rhythm.

The paper also aligns S_A to S_A' because the two curves can have different sample counts;
here both are sampled once per B frame by construction (alignments are composed, NOTES 13),
so that step is not needed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import BSpline
from scipy.optimize import lsq_linear

from .model import Weights, fit


@dataclass(frozen=True)
class Retiming:
    """B' timeline.

    Attributes
    ----------
    b_prime_of_b : ndarray, (b_frames,)
        The refined, strictly increasing B' time of each B frame (frames, starting at 0).
    b_of_b_prime : ndarray, (b_prime_frames,)
        The inverse: fractional B frame sampled by each B' frame.
    """

    b_prime_of_b: np.ndarray
    b_of_b_prime: np.ndarray

    @property
    def length_ratio(self) -> float:
        """B''s length over B's, in frames (they share a frame time): the one B'/B ratio."""
        return self.b_of_b_prime.size / self.b_prime_of_b.size


def timing_curve(
    s_a: list[np.ndarray], s_a_prime: list[np.ndarray], weights: Weights, pair_weights: np.ndarray | None = None
) -> np.ndarray:
    """Eqs. 8–9: B' time of each B frame (unrefined), (b_frames,).

    Parameters
    ----------
    s_a, s_a_prime : lists of ndarray, each (b_frames,)
        Fractional A / A' frame matched to each B frame, one per example pair.
    pair_weights : ndarray, (pairs, b_frames), optional
        How much each pair counts at each B frame, summing to 1 over the pairs
        (``relevance.py``); None: the same.
    """
    w = Weights(w_a=weights.w_a, w_b=weights.w_b, mu=0.0)
    pw = None if pair_weights is None else np.asarray(pair_weights, dtype=float)[:, :, None]
    model = fit([s[:, None] for s in s_a], [s[:, None] for s in s_a_prime], w, floor=1.0, pair_weights=pw)
    j = np.arange(s_a[0].size, dtype=float)[:, None]
    return model.apply(j)[:, 0]


def monotone_quadratic_fit(y: np.ndarray, slope_limit: float, knot_every: int = 6) -> np.ndarray:
    """Least-squares uniform quadratic B-spline fit to y(j), strictly increasing (NOTES 12).

    A quadratic B-spline is monotone iff its control points are; the local slope lies between
    the smallest and largest control-point increment divided by the knot spacing. The
    increments are bounded so the slope stays in [1/slope_limit, slope_limit].

    Parameters
    ----------
    y : ndarray, (n,)
        Samples at j = 0 … n−1.
    slope_limit : float
        The alignment's slope limit (3 in the paper).
    knot_every : int
        Knot spacing in frames.

    Returns
    -------
    ndarray, (n,): the fitted values at j = 0 … n−1.
    """
    n = y.size
    if n < 3:
        return np.linspace(y[0], max(y[-1], y[0] + (n - 1) / slope_limit), n)
    n_ctrl = int(np.clip(n // knot_every, 3, n))
    h = (n - 1) / (n_ctrl - 2)  # uniform knot spacing over [0, n − 1]
    knots = np.arange(-2, n_ctrl + 1) * h
    # (n_ctrl - 2)·h can round to just below n − 1 (n = 126, 224, …), and design_matrix refuses
    # a sample past the base interval: clip the last one by that ulp.
    x = np.minimum(np.arange(n, dtype=float), knots[n_ctrl])
    basis = BSpline.design_matrix(x, knots, 2).toarray()  # (n, n_ctrl)
    # control points c = L · [c0, δ1 … δ_{n_ctrl−1}], L lower-triangular ones
    design = np.cumsum(basis[:, ::-1], axis=1)[:, ::-1]
    lo, hi = h / slope_limit, h * slope_limit
    z, *_ = np.linalg.lstsq(design, y, rcond=None)
    if not (np.all(z[1:] >= lo) and np.all(z[1:] <= hi)):
        bounds = (np.r_[-np.inf, np.full(n_ctrl - 1, lo)], np.r_[np.inf, np.full(n_ctrl - 1, hi)])
        z = lsq_linear(design, y, bounds=bounds, method="bvls").x
    return design @ z


def invert(b_prime_of_b: np.ndarray) -> np.ndarray:
    """Eq. 10: the B frame (fractional) sampled by each B' frame.

    B' starts and ends with B: its frames are spread evenly from the curve's first to its last
    value, as many as the curve spans (rounded), at least two — except that a one-frame B (a
    rest pose) has a one-frame B', so ``A : A :: B`` gives B for it too.
    """
    y = b_prime_of_b - b_prime_of_b[0]
    if y.size == 1:
        return np.zeros(1)
    k = max(2, int(round(y[-1])) + 1)
    targets = np.linspace(0.0, y[-1], k)
    return np.interp(targets, y, np.arange(y.size, dtype=float))


def retime(
    s_a: list[np.ndarray],
    s_a_prime: list[np.ndarray],
    weights: Weights,
    slope_limit: float,
    pair_weights: np.ndarray | None = None,
) -> Retiming:
    """The whole of §3.6: analogise the timing curves (``pair_weights``: ``timing_curve``),
    refine, invert."""
    curve = timing_curve(s_a, s_a_prime, weights, pair_weights)
    refined = monotone_quadratic_fit(curve, slope_limit)
    refined = refined - refined[0]
    return Retiming(b_prime_of_b=refined, b_of_b_prime=invert(refined))
