"""Warping a motion onto another's timeline along an alignment (paper §3.2, NOTES 11, 13, 15).

An alignment is a monotone relation between source frames and destination frames, given as
two equal-length integer arrays (``src``, ``dst``) sorted by ``dst`` then ``src`` — a DTW path.
Per destination frame, per DOF:

* one source frame ↔ one destination frame: the source value is copied;
* several source frames → one destination frame: they are averaged;
* one source frame → several destination frames: an interpolating cubic spline through the
  source samples is evaluated at times spread evenly across that source frame (NOTES 11: a
  B-spline with the samples as control points would flatten peaks).
"""

from __future__ import annotations

import numpy as np
from scipy import sparse
from scipy.interpolate import make_interp_spline

from .align import AlignmentError
from .represent import differentiate_deltas, integrate_deltas

Pairs = tuple[np.ndarray, np.ndarray]


def compose(first: Pairs, second: Pairs) -> Pairs:
    """Compose alignments X→Y and Y→Z into X→Z (NOTES 13).

    Parameters
    ----------
    first : (x_frames, y_frames) int arrays — pairs of the X→Y path
    second : (y_frames, z_frames) int arrays — pairs of the Y→Z path

    Returns
    -------
    (x_frames, z_frames) : every pair (i, k) with some j such that (i, j) and (j, k) are matched,
    sorted by k then i.
    """
    xi, yj = first
    yj2, zk = second
    ny = max(int(yj.max()), int(yj2.max())) + 1
    m1 = sparse.csr_matrix((np.ones(xi.size), (xi, yj)), shape=(int(xi.max()) + 1, ny))
    m2 = sparse.csr_matrix((np.ones(zk.size), (yj2, zk)), shape=(ny, int(zk.max()) + 1))
    coo = (m1 @ m2).tocoo()
    order = np.lexsort((coo.row, coo.col))
    return coo.row[order].astype(np.int64), coo.col[order].astype(np.int64)


def source_times(src: np.ndarray, dst: np.ndarray, n_src: int, n_dst: int) -> tuple[np.ndarray, np.ndarray]:
    """Where each destination frame samples the source.

    Returns
    -------
    times : ndarray, (n_dst,)
        Fractional source frame per destination frame: the mean of its source frames, or, for a
        source frame matched to several destination frames, times spread across that frame.
    many : ndarray of bool, (n_dst,)
        Destination frames fed by several source frames (to be averaged, not interpolated).
    """
    count = np.bincount(dst, minlength=n_dst)
    if (count == 0).any():
        raise AlignmentError("alignment does not cover every destination frame")
    times = np.bincount(dst, weights=src, minlength=n_dst) / count
    many = count > 1
    single = np.flatnonzero(~many)
    if single.size:
        # src of each single destination frame, and how many destination frames that src feeds
        first_pair = np.searchsorted(dst, single)
        i = src[first_pair]
        fan = np.bincount(src, minlength=n_src)[i]
        # first destination frame matched to src i: pairs are sorted by dst, so take the minimum
        first_dst = np.full(n_src, n_dst, dtype=np.int64)
        np.minimum.at(first_dst, src, dst)
        times[single] = i + (single - first_dst[i] + 0.5) / fan - 0.5
    return np.clip(times, 0.0, n_src - 1.0), many


def interpolate(x: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Evaluate an interpolating cubic spline through the rows of ``x`` at fractional frames.

    Parameters
    ----------
    x : ndarray, (frames, dofs)
    times : ndarray, (k,)

    Returns
    -------
    ndarray, (k, dofs); exactly the rows of ``x`` at integer times.
    """
    n = x.shape[0]
    if n == 1:
        return np.repeat(x, times.size, axis=0)
    spline = make_interp_spline(np.arange(n, dtype=float), x, k=min(3, n - 1), axis=0)
    out = spline(times)
    whole = np.isclose(times, np.round(times), rtol=0.0, atol=1e-9)
    out[whole] = x[np.round(times[whole]).astype(np.int64)]
    return out


def warp(
    x: np.ndarray,
    src: np.ndarray,
    dst: np.ndarray,
    n_dst: int,
    delta: np.ndarray | None = None,
) -> np.ndarray:
    """Warp a DOF matrix onto the destination timeline along the alignment (src, dst).

    Parameters
    ----------
    x : ndarray, (n_src, dofs)
    src, dst : ndarray of int, (pairs,)
    n_dst : int
    delta : ndarray of bool, (dofs,), optional
        Per-frame increment DOFs: integrated, warped, differenced (NOTES 15).

    Returns
    -------
    ndarray, (n_dst, dofs)
    """
    if delta is not None:
        x = integrate_deltas(x, delta)
    times, many = source_times(src, dst, x.shape[0], n_dst)
    out = interpolate(x, times)
    if many.any():
        sums = np.zeros((n_dst, x.shape[1]))
        np.add.at(sums, dst, x[src])
        counts = np.bincount(dst, minlength=n_dst)[:, None]
        out[many] = (sums / counts)[many]
    if delta is not None:
        out = differentiate_deltas(out, delta)
    return out


def resample(x: np.ndarray, times: np.ndarray, delta: np.ndarray | None = None) -> np.ndarray:
    """Sample a DOF matrix at fractional frames (the inverse time warp of §3.6).

    Delta DOFs are integrated, sampled and differenced so speed is not double-counted (NOTES 15).
    """
    if delta is not None:
        x = integrate_deltas(x, delta)
    out = interpolate(x, times)
    return differentiate_deltas(out, delta) if delta is not None else out
