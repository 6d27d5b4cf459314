"""Time alignment (paper §3.2): slope-limited dynamic time warping with a banded numba kernel.

The paper aligns clips by DTW with "slope limitation = 3". That is the classic Sakoe-Chiba
slope-constrained step pattern P = 1/2 (``symmetricP05`` in dtw-python), NOTES 9: the local
slope of the path stays in [1/3, 3], i.e. at most ``max_run = slope - 1`` consecutive
horizontal (or vertical) unit steps, and every such run is preceded by a diagonal step.

The path is a chain of *composite moves*, each ending at a cell (i, j):

* ``(i-1, j-1) -> (i, j)``: one diagonal step;
* ``(i-1, j-1-r) -> (i, j-r) -> ... -> (i, j)``: a diagonal step then r horizontal steps;
* ``(i-1-r, j-1) -> (i-r, j) -> ... -> (i, j)``: a diagonal step then r vertical steps;

with r = 1 .. max_run. Symmetric weighting: a diagonal unit step adds ``2 d(cell)``, a
horizontal or vertical unit step adds ``1 d(cell)``, where d is the squared Euclidean distance
between the two feature rows. Start and end frames are matched: the path runs from (0, 0) to
(n-1, m-1). The start cell counts once, ``D[0, 0] = d(0, 0)`` (dtw-python's convention, so the
two give the same cost); the weights along any path then sum to n + m - 1.

A general ``slope = k + 1`` (max_run = k) is supported because clips whose lengths differ by
more than 3x cannot be aligned under slope 3 (NOTES 19): :func:`required_slope` gives the
smallest limit that works, and the caller widens the limit and reports it.

Memory is O(n x W) with W the widest row of the band (int8 backpointers), plus O(m) rolling
cost rows; the n x m distance or cost matrix is never allocated.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

__all__ = ["Alignment", "AlignmentError", "dtw", "required_slope", "band_rows"]


class AlignmentError(ValueError):
    """No warping path exists under the slope limit (and band) for the given lengths."""


@dataclass(frozen=True, eq=False)
class Alignment:
    """A DTW alignment of x (n frames) to y (m frames).

    Attributes
    ----------
    path_x, path_y : ndarray of int64, (L,)
        Frame indices into x and y of every cell on the path, intermediate cells of composite
        moves included, from (0, 0) to (n-1, m-1). Consecutive cells differ by a unit step
        (1, 1), (0, 1) or (1, 0); n + m - 1 >= L >= max(n, m).
    cost : float
        Total accumulated cost: sum of w * d(cell) along the path, w = 2 for the cell a diagonal
        step enters, 1 for a horizontal or vertical step, 1 for the start cell.
    slope : int
        The slope limit the path obeys (at most ``slope - 1`` consecutive non-diagonal steps).
    """

    path_x: np.ndarray
    path_y: np.ndarray
    cost: float
    slope: int

    @property
    def normalized_cost(self) -> float:
        """``cost / (n + m)``: dtw-python's "N+M" normalisation for this step pattern.

        The weights along every path sum to n + m - 1, so this is (almost exactly) the weighted
        mean local distance, comparable across pairs of different lengths.
        """
        n = int(self.path_x[-1]) + 1
        m = int(self.path_y[-1]) + 1
        return self.cost / (n + m)


def required_slope(n: int, m: int) -> int:
    """Smallest integer slope limit >= 3 under which lengths n and m can be aligned (NOTES 19).

    A path from (0, 0) to (n-1, m-1) exists under limit s iff (n-1) <= s (m-1) and
    (m-1) <= s (n-1) (or n = m = 1).

    Parameters
    ----------
    n, m : int
        Clip lengths in frames, >= 1.

    Raises
    ------
    AlignmentError
        If exactly one clip has a single frame: no slope limit aligns it.
    """
    if n < 1 or m < 1:
        raise ValueError(f"lengths must be >= 1, got {n} and {m}")
    if n == 1 and m == 1:
        return 3
    short, long_ = sorted((n - 1, m - 1))
    if short == 0:
        raise AlignmentError(f"cannot align lengths {n} and {m}: a single frame has no slope-limited path")
    return max(3, -(-long_ // short))


def band_rows(n: int, m: int, slope: int, band: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Per-row column range [lo_i, hi_i] of the cells the kernel evaluates.

    The intersection of (1) the cells reachable from (0, 0) under the slope limit,
    (2) the cells from which (n-1, m-1) can still be reached, and (3) the optional Sakoe-Chiba
    window of half-width ``band`` columns around the straight line from (0, 0) to (n-1, m-1).

    Each composite move advances (1, 1..s) or (1..s, 1), so the move endpoints reachable from
    (0, 0) are (0, 0) and the cells with i, j >= 1, i / s <= j <= s i; every cell of a path is
    such an endpoint (a run's inner cells end shorter moves), so (1) is exact. Going forward,
    a cell may sit inside a run, i.e. up to k = s - 1 unit steps before the next move endpoint
    on the way to (n-1, m-1); (2) allows for that and is a slight superset (it ignores how
    much of the run was already used), which the DP resolves with infinite costs.

    Returns
    -------
    lo, hi : ndarray of int64, (n,)
        Non-decreasing; a row with lo_i > hi_i is empty (no path).
    """
    s = slope
    k = s - 1
    i = np.arange(n, dtype=np.int64)
    rest = n - 1 - i  # rows still to go
    # From the start: exact. To the end: endpoints (i, j) with m-1-s*rest <= j <= m-1-rest/s,
    # widened by a horizontal run (k columns to the left) and a vertical run (rows up to k
    # below may be endpoints, which raises the right edge).
    lo = np.maximum(-(-i // s), (m - 1) - s * rest - k)
    hi = np.minimum(s * i, (m - 1) - (-(-np.maximum(rest - k, 0) // s)))
    if band is not None and n > 1:
        # Integer form of |j - i (m-1)/(n-1)| <= band, so no row is lost to rounding.
        lo = np.maximum(lo, -((band * (n - 1) - i * (m - 1)) // (n - 1)))
        hi = np.minimum(hi, (i * (m - 1) + band * (n - 1)) // (n - 1))
    return np.maximum(lo, 0), np.minimum(hi, m - 1)


@numba.njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def _sqdist(x: np.ndarray, i: int, y: np.ndarray, j: int) -> float:
    # reassoc only (no nnan/ninf): lets LLVM vectorise the feature sum while the DP's inf
    # sentinels keep their IEEE meaning.
    acc = 0.0
    for f in range(x.shape[1]):
        t = x[i, f] - y[j, f]
        acc += t * t
    return acc


@numba.njit(cache=True, nogil=True)
def _dtw_kernel(
    x: np.ndarray, y: np.ndarray, lo: np.ndarray, hi: np.ndarray, max_run: int, back: np.ndarray
) -> float:
    """Fill backpointers inside the band and return the accumulated cost at (n-1, m-1).

    Parameters
    ----------
    x : (n, k) float64, C-contiguous
    y : (m, k) float64, C-contiguous
    lo, hi : (n,) int64, non-decreasing per-row column ranges, lo[0] = hi[0] = 0
    max_run : int >= 0, longest horizontal/vertical run (slope - 1)
    back : (n, W) int8 (int16 for slope > 64), out
        back[i, j - lo[i]] = 0 for a diagonal move into (i, j), r for a diagonal + r horizontal
        steps, max_run + r for a diagonal + r vertical steps.

    Notes
    -----
    A run move costs E(i, j-r) + d(i, j-r+1) + ... + d(i, j), where E(i, c) = D(i-1, c-1) +
    2 d(i, c) is "entered (i, c) by a diagonal". So with A_0 = B_0 = E, A_r(i, j) =
    A_{r-1}(i, j-1) + d(i, j) and B_r(i, j) = B_{r-1}(i-1, j) + d(i, j), D = min(E, A_1..A_k,
    B_1..B_k). Each cell's distance is needed only at that cell, computed once, and the
    costs only from the previous row: rolling rows of length m + 1 (index = column + 1, so
    column -1 is an inf sentinel) replace an (n, W) cost array.
    """
    n = x.shape[0]
    m = y.shape[0]
    inf = np.inf
    kb = max(max_run, 1)
    d_prev = np.full(m + 1, inf)
    d_cur = np.full(m + 1, inf)
    b_prev = np.full((kb, m + 1), inf)
    b_cur = np.full((kb, m + 1), inf)
    a = np.empty(kb + 1)

    # The start cell is not entered by a diagonal, so no run may leave it: B_0 = A_0 = inf there.
    d_prev[1] = _sqdist(x, 0, y, 0)
    back[0, 0] = 0
    for i in range(1, n):
        lo_i = lo[i]
        hi_i = hi[i]
        # Columns < lo_i - 1 may hold values from two rows back; the next row reads from
        # column lo_{i+1} - 1 >= lo_i - 1 on, so one sentinel suffices. Columns > hi_i were
        # never written (hi is non-decreasing) and are still inf.
        d_cur[lo_i] = inf
        for r in range(kb + 1):
            a[r] = inf
        row_back = back[i]
        for j in range(lo_i, hi_i + 1):
            dd = _sqdist(x, i, y, j)
            e = d_prev[j] + 2.0 * dd
            best = e
            code = 0
            for r in range(max_run, 0, -1):
                a[r] = a[r - 1] + dd
            a[0] = e
            for r in range(1, max_run + 1):
                if a[r] < best:
                    best = a[r]
                    code = r
            for r in range(1, max_run + 1):
                v = b_prev[r - 1, j + 1] + dd
                if v < best:
                    best = v
                    code = max_run + r
                if r < max_run:
                    b_cur[r, j + 1] = v
            b_cur[0, j + 1] = e
            d_cur[j + 1] = best
            row_back[j - lo_i] = code
        d_prev, d_cur = d_cur, d_prev
        b_prev, b_cur = b_cur, b_prev
    return d_prev[m]


@numba.njit(cache=True, nogil=True)
def _dtw_kernel_run2(
    x: np.ndarray, y: np.ndarray, lo: np.ndarray, hi: np.ndarray, back: np.ndarray
) -> float:
    """:func:`_dtw_kernel` specialised to max_run = 2 (the paper's slope 3) with scalar state.

    The generic kernel keeps the run chains in small arrays with runtime-length loops; here
    they are registers, which roughly doubles the throughput on 1-D features.
    """
    n = x.shape[0]
    m = y.shape[0]
    inf = np.inf
    d_prev = np.full(m + 1, inf)
    d_cur = np.full(m + 1, inf)
    b0_prev = np.full(m + 1, inf)
    b0_cur = np.full(m + 1, inf)
    b1_prev = np.full(m + 1, inf)
    b1_cur = np.full(m + 1, inf)
    d_prev[1] = _sqdist(x, 0, y, 0)
    back[0, 0] = 0
    for i in range(1, n):
        lo_i = lo[i]
        hi_i = hi[i]
        d_cur[lo_i] = inf
        a0 = inf  # E at the previous column
        a1 = inf  # A_1 at the previous column
        row_back = back[i]
        for j in range(lo_i, hi_i + 1):
            dd = _sqdist(x, i, y, j)
            e = d_prev[j] + 2.0 * dd
            h2 = a1 + dd
            h1 = a0 + dd
            v1 = b0_prev[j + 1] + dd
            v2 = b1_prev[j + 1] + dd
            best = e
            code = 0
            if h1 < best:
                best = h1
                code = 1
            if h2 < best:
                best = h2
                code = 2
            if v1 < best:
                best = v1
                code = 3
            if v2 < best:
                best = v2
                code = 4
            a1 = h1
            a0 = e
            b0_cur[j + 1] = e
            b1_cur[j + 1] = v1
            d_cur[j + 1] = best
            row_back[j - lo_i] = code
        d_prev, d_cur = d_cur, d_prev
        b0_prev, b0_cur = b0_cur, b0_prev
        b1_prev, b1_cur = b1_cur, b1_prev
    return d_prev[m]


@numba.njit(cache=True, nogil=True)
def _traceback(back: np.ndarray, lo: np.ndarray, m: int, max_run: int) -> tuple[np.ndarray, np.ndarray]:
    """Walk the backpointers from (n-1, m-1) to (0, 0), emitting every unit-step cell."""
    n = back.shape[0]
    px = np.empty(n + m - 1, dtype=np.int64)
    py = np.empty(n + m - 1, dtype=np.int64)
    i = n - 1
    j = m - 1
    p = 0
    px[p] = i
    py[p] = j
    p += 1
    while i > 0 or j > 0:
        code = back[i, j - lo[i]]
        if code > max_run:
            for _ in range(code - max_run):
                i -= 1
                px[p] = i
                py[p] = j
                p += 1
        else:
            for _ in range(code):
                j -= 1
                px[p] = i
                py[p] = j
                p += 1
        i -= 1
        j -= 1
        px[p] = i
        py[p] = j
        p += 1
    return px[:p][::-1].copy(), py[:p][::-1].copy()


def _as_features(a: np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2 or arr.shape[0] < 1:
        raise ValueError(f"{name} must be (frames,) or (frames, features), got shape {np.shape(a)}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} contains NaN or inf")
    return np.ascontiguousarray(arr)


def dtw(x: np.ndarray, y: np.ndarray, *, slope: int = 3, band: int | None = None) -> Alignment:
    """Slope-limited DTW of x to y with the full warping path (paper §3.2, NOTES 9).

    Parameters
    ----------
    x : ndarray, (n, k) or (n,)
        Features of the first clip, one row per frame (NOTES 10: many z-normalised features
        are more robust than the paper's single DOF; scaling is the caller's choice).
    y : ndarray, (m, k) or (m,)
        Features of the second clip; same k.
    slope : int, default 3
        Slope limit s: local slope in [1/s, s], at most s - 1 consecutive horizontal or vertical
        steps. The paper uses 3; use :func:`required_slope` for clips more than 3x apart
        (NOTES 19).
    band : int or None
        Optional Sakoe-Chiba half-width, in columns (frames of y), around the straight line
        from (0, 0) to (n-1, m-1). Cells outside are not evaluated or stored.

    Returns
    -------
    Alignment

    Raises
    ------
    AlignmentError
        If no path exists: the lengths differ by more than the slope limit allows, or the band
        is too narrow.
    """
    if isinstance(slope, bool) or not isinstance(slope, int | np.integer) or slope < 1:
        raise ValueError(f"slope must be an int >= 1, got {slope!r}")
    slope = int(slope)
    if band is not None:
        if isinstance(band, bool) or not isinstance(band, int | np.integer) or band < 0:
            raise ValueError(f"band must be None or an int >= 0, got {band!r}")
        band = int(band)
    xf = _as_features(x, "x")
    yf = _as_features(y, "y")
    if xf.shape[1] != yf.shape[1]:
        raise ValueError(f"x has {xf.shape[1]} features and y has {yf.shape[1]}")
    n, m = xf.shape[0], yf.shape[0]
    if xf.shape[1] > 8 and xf.shape[1] % 8:
        # Zero feature columns leave every distance unchanged, and a multiple of 8 lets the
        # vectorised feature sum run without a scalar tail (60 -> 64 features: ~20% faster).
        pad = 8 - xf.shape[1] % 8
        xf = np.pad(xf, ((0, 0), (0, pad)))
        yf = np.pad(yf, ((0, 0), (0, pad)))

    if (n == 1) != (m == 1) or (n > 1 and (n - 1 > slope * (m - 1) or m - 1 > slope * (n - 1))):
        try:
            need = f"needs slope >= {required_slope(n, m)}"
        except AlignmentError:
            need = "a single frame cannot be aligned to several"
        raise AlignmentError(f"cannot align lengths {n} and {m} under slope limit {slope}: {need}")

    lo, hi = band_rows(n, m, slope, band)
    width = hi - lo + 1
    if (width < 1).any():
        row = int(np.flatnonzero(width < 1)[0])
        raise AlignmentError(
            f"no alignment of lengths {n} and {m} under slope limit {slope} within band={band}"
            f" (row {row} is empty); widen the band"
        )
    max_run = slope - 1
    # Codes go up to 2 * max_run; int8 covers every slope up to 64.
    code_type = np.int8 if 2 * max_run <= np.iinfo(np.int8).max else np.int16
    back = np.empty((n, int(width.max())), dtype=code_type)
    if max_run == 2:
        cost = _dtw_kernel_run2(xf, yf, lo, hi, back)
    else:
        cost = _dtw_kernel(xf, yf, lo, hi, max_run, back)
    if not np.isfinite(cost):
        raise AlignmentError(
            f"no alignment of lengths {n} and {m} under slope limit {slope} within band={band}; widen the band"
        )
    px, py = _traceback(back, lo, m, max_run)
    return Alignment(path_x=px, path_y=py, cost=float(cost), slope=slope)
