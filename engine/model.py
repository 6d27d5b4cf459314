"""The per-DOF linear analogy model a(t)·x + b(t) (paper §3.3–3.5, NOTES 1–5, 17).

Per DOF, on example curves already warped onto B's timeline, minimise (Eq. 4 as corrected by
NOTES 1, summed over the example pairs p and divided by their number)

    E(a, b) = mean_p ||diag(A_p) a + b − A'_p||² + w_a ||S a||² + w_b ||S b||² + μ ||a − 1||²

with S the first-difference matrix of Eq. 5. Setting the gradient to zero gives Eq. 6 with
``M^T M = diag(A)²`` (NOTES 2). Interleaving the unknowns (a0, b0, a1, b1, …) makes it a
symmetric positive-definite band matrix of half-bandwidth 4 (NOTES 3), solved here by a
banded Cholesky factorisation in O(N) per DOF, all DOFs in one numba kernel.

Units (NOTES 5): each DOF is centred and scaled by the mean and standard deviation of A
(pooled over pairs) before the fit, so the weights mean the same for radians and
centimetres; the scale has a floor per DOF so a DOF that A barely moves is not blown up.
The affine normalisation is undone exactly: the returned ``a``, ``b`` act on raw units, and
B̃' = a·B + b is Eq. 7.

The prior μ pulls a toward 1 (NOTES 4): where A is still, a scale is unidentifiable and the
DOF becomes a pure offset. ``A : A :: B`` still gives B exactly for any weights; ``A : cA + d
:: B`` gives cB + d exactly with μ = 0 and within O(μ) otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Literal

import numba
import numpy as np
from scipy import sparse

from .errors import AnalogyError, ConfigError

BAND = 4  # half-bandwidth of the interleaved system: S^T S couples t with t ± 2, i.e. ±4 unknowns
# With mu = 0 the system is singular for a DOF that A never moves (NOTES 4), and for every DOF
# when a smoothness weight is 0. There, and only there, this much prior keeps it solvable; it
# is not applied elsewhere because even 1e-8 visibly biases a timing curve (NOTES 14).
MIN_PRIOR = 1e-8


@dataclass(frozen=True)
class Weights:
    """Fit weights (dimensionless, on normalised DOFs).

    Defaults chosen on the quality benchmark's tuning half (``bench/tune_weights.py``, NOTES 17):
    with shrink 0.5 toward the offset (``AnalogyConfig.shrink``), w = 8, μ = 0.1 gave the best
    median gain of the grid (bench/RESULTS.md, "Quality benchmark", finding 3).
    """

    w_a: float = 8.0
    w_b: float = 8.0
    mu: float = 0.1


@dataclass(frozen=True)
class LinearModel:
    """Fitted a(t), b(t) in raw units, (frames, dofs) each, and the data residual.

    ``residual`` is the RMS of ``a·Â + b − Â'`` over frames, DOFs and pairs, in normalised
    (dimensionless) units: 0 means the examples are explained exactly.
    """

    a: np.ndarray
    b: np.ndarray
    residual: float

    def apply(self, x: np.ndarray) -> np.ndarray:
        """Eq. 7: B̃'(t) = a(t)·B(t) + b(t), (frames, dofs)."""
        return self.a * x + self.b


@lru_cache(maxsize=64)
def _smoothness_gram(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Diagonals 0, 1, 2 of SᵀS for Eq. 5's S (central differences, one-sided at the ends)."""
    if n == 1:
        return np.zeros(1), np.zeros(0), np.zeros(0)
    rows = np.concatenate([[0, 0], np.repeat(np.arange(1, n - 1), 2), [n - 1, n - 1]])
    cols = np.concatenate([[0, 1], np.stack([np.arange(0, n - 2), np.arange(2, n)], 1).ravel(), [n - 2, n - 1]])
    vals = np.concatenate([[-1.0, 1.0], np.tile([-0.5, 0.5], n - 2), [-1.0, 1.0]])
    s = sparse.csr_matrix((vals, (rows, cols)), shape=(n, n))
    g = (s.T @ s).todia()
    diag = {int(o): g.data[k] for k, o in enumerate(g.offsets)}

    def band(o: int) -> np.ndarray:
        # dia_matrix stores offset o > 0 starting at column o
        d = diag.get(o)
        return np.zeros(max(n - o, 0)) if d is None else d[o:n].copy()

    return band(0), band(1), band(2)


@numba.njit(cache=True, nogil=True)
def _solve_banded_spd(lower: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve many SPD band systems in place by Cholesky.

    Parameters
    ----------
    lower : (systems, n, BAND + 1) — lower[s, i, k] = H[i, i - k]
    rhs : (systems, n)
    """
    ns, n, w = lower.shape
    u = w - 1
    out = np.empty_like(rhs)
    for s in range(ns):
        L = lower[s]
        for i in range(n):
            for j in range(max(0, i - u), i):
                acc = L[i, i - j]
                for m in range(max(0, i - u), j):
                    acc -= L[i, i - m] * L[j, j - m]
                L[i, i - j] = acc / L[j, 0]
            acc = L[i, 0]
            for m in range(max(0, i - u), i):
                acc -= L[i, i - m] * L[i, i - m]
            L[i, 0] = np.sqrt(acc)
        y = out[s]
        for i in range(n):
            acc = rhs[s, i]
            for m in range(max(0, i - u), i):
                acc -= L[i, i - m] * y[m]
            y[i] = acc / L[i, 0]
        for i in range(n - 1, -1, -1):
            acc = y[i]
            for m in range(i + 1, min(n, i + u + 1)):
                acc -= L[m, m - i] * y[m]
            y[i] = acc / L[i, 0]
    return out


def normalisation(a_list: list[np.ndarray], floor: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """Per-DOF centre and scale from the A examples (NOTES 5), each (dofs,)."""
    pooled = np.concatenate(a_list, axis=0)
    return pooled.mean(axis=0), np.maximum(pooled.std(axis=0), floor)


def fit(
    a_list: list[np.ndarray],
    a_prime_list: list[np.ndarray],
    weights: Weights = Weights(),
    floor: np.ndarray | float = 1e-6,
    kind: Literal["full", "offset"] = "full",
    shrink: float = 0.0,
    pair_weights: np.ndarray | None = None,
    trust: np.ndarray | None = None,
) -> LinearModel:
    """Fit the analogy model from example pairs warped onto one timeline.

    Parameters
    ----------
    a_list, a_prime_list : lists of ndarray, each (frames, dofs)
        Warped A_p and A'_p (same frames for all pairs: B's).
    weights : Weights
    floor : float or ndarray (dofs,)
        Smallest scale used to normalise a DOF, in its raw units.
    kind : "full" or "offset"
        "offset" is the baseline a = 1, b constant (the mean of A' − A).
    shrink : float in [0, 1]
        For "full": pull a(t), b(t) this far toward the offset model, (1 − shrink)·full +
        shrink·offset (0: the paper's model, 1: the offset). B̃' is linear in a and b, so this
        is the same blend of the two models' outputs.
    pair_weights : ndarray, (pairs, frames, dofs), optional
        w_p(t, d) >= 0 summing to 1 over the pairs (``relevance.py``): the data term of Eq. 4
        becomes Σ_p w_p(t) (a·A_p + b − A'_p)² instead of the mean over pairs, and the
        offset the weighted mean of A'_p − A_p. None: every pair counts the same.
    trust : ndarray, (frames, dofs), optional
        c(t, d) in [0, 1]: the full model is kept by c and pulled toward the offset by 1 − c
        (after ``shrink``), frame by frame. None: 1.

    Returns
    -------
    LinearModel
    """
    if len(a_list) != len(a_prime_list) or not a_list:
        raise AnalogyError("need the same number (≥ 1) of A and A' examples")
    centre, scale = normalisation(a_list, floor)
    an = np.stack([(x - centre) / scale for x in a_list])  # (pairs, frames, dofs)
    apn = np.stack([(x - centre) / scale for x in a_prime_list])
    n, d = an.shape[1:]
    pw = np.full(an.shape, 1.0 / an.shape[0]) if pair_weights is None else np.asarray(pair_weights, dtype=float)
    if pw.shape != an.shape:
        raise AnalogyError(f"pair weights are {pw.shape}, the examples {an.shape}")
    offset = (pw * (apn - an)).sum(axis=0).mean(axis=0)  # (dofs,)
    if kind == "offset":
        a = np.ones((n, d))
        bn = np.broadcast_to(offset, (n, d)).copy()
    else:
        if not 0.0 <= shrink <= 1.0:
            raise ConfigError("shrink", f"must be in [0, 1], got {shrink!r}")
        a, bn = _fit_normalised(an, apn, weights, pw)
        keep = (1.0 - shrink) * (1.0 if trust is None else np.clip(trust, 0.0, 1.0))
        if np.any(keep < 1.0):
            a = keep * a + (1.0 - keep)
            bn = keep * bn + (1.0 - keep) * offset
    residual = float(np.sqrt(np.sum(pw * (a * an + bn - apn) ** 2) / (n * d)))
    # Undo the normalisation: a·(x − c)/s + b̂ = (x' − c)/s  ⇒  x' = a·x + (s·b̂ + c·(1 − a)).
    b = scale * bn + centre * (1.0 - a)
    return LinearModel(a=a, b=b, residual=residual)


def _fit_normalised(an: np.ndarray, apn: np.ndarray, w: Weights, pw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Solve Eq. 6 (corrected) per DOF on normalised data; an, apn and the pair weights pw
    (summing to 1 over the pairs) are (pairs, frames, dofs)."""
    _, n, d = an.shape
    g0, g1, g2 = _smoothness_gram(n)
    lower = np.zeros((d, 2 * n, BAND + 1))
    singular = (an.std(axis=(0, 1)) < 1e-6) | (min(w.w_a, w.w_b) == 0.0)
    mu = np.where(singular, max(w.mu, MIN_PRIOR), w.mu)[:, None]  # (dofs, 1)
    lower[:, 0::2, 0] = (pw * an**2).sum(axis=0).T + mu + w.w_a * g0
    lower[:, 1::2, 0] = 1.0 + w.w_b * g0
    lower[:, 1::2, 1] = (pw * an).sum(axis=0).T
    lower[:, 2::2, 2] = w.w_a * g1
    lower[:, 3::2, 2] = w.w_b * g1
    lower[:, 4::2, 4] = w.w_a * g2
    lower[:, 5::2, 4] = w.w_b * g2
    rhs = np.empty((d, 2 * n))
    rhs[:, 0::2] = (pw * an * apn).sum(axis=0).T + mu
    rhs[:, 1::2] = (pw * apn).sum(axis=0).T
    z = _solve_banded_spd(lower, rhs)
    return z[:, 0::2].T.copy(), z[:, 1::2].T.copy()
