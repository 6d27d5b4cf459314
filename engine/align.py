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

Memory is O(n x W) with W the widest row of the band (int8 backpointers), plus O(m x slope)
rolling cost rows and a transposed copy of y; no n x m distance or cost matrix is allocated,
and local distances are computed inside the kernel, row by row, for the band cells only.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass

import numba
import numpy as np

from .errors import EngineError

__all__ = ["CONSTANT_SLOPES", "Alignment", "AlignmentError", "band_rows", "dtw", "dtw_kernel", "required_slope"]


# The slope limits with a kernel of their own (max_run a compile-time constant, dtw_kernel):
# the paper's 3 and the first widened one (NOTES 19). Every other slope runs the one kernel
# that takes max_run at run time (_banded_dp), so no slope compiles anything on first use
# once `python -m engine.compile` has run (engine/compile.py).
CONSTANT_SLOPES = (3, 4)

# Backpointers and run rows of one alignment; past this a long pair would end the process in
# MemoryError (or the OOM killer) instead of a message. 2 GiB is two unbanded 50 000-frame clips.
MAX_DTW_BYTES = 2 * 2**30


class AlignmentError(EngineError):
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
        raise AlignmentError(f"lengths must be >= 1, got {n} and {m}")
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


@numba.njit(cache=True, nogil=True)
def _row_distances(x: np.ndarray, i: int, yt: np.ndarray, lo: int, w: int, dd: np.ndarray) -> None:
    """dd[t] = |x[i] - y[lo + t]|^2 for t < w, with y given transposed, yt = y.T, (k, m).

    Looping over features outside and columns inside makes every inner loop a contiguous,
    branch-free pass that LLVM vectorises whatever k is (a per-cell feature sum leaves a scalar
    tail, e.g. 60 = 7 x 8 + 4). Features are added in order, so the sum is exactly
    sum_f (x_if - y_jf)^2 evaluated left to right, with no fast-math reassociation.
    """
    k = x.shape[1]
    for t in range(w):
        dd[t] = 0.0
    f = 0
    while f + 4 <= k:
        x0 = x[i, f]
        x1 = x[i, f + 1]
        x2 = x[i, f + 2]
        x3 = x[i, f + 3]
        r0 = yt[f, lo : lo + w]
        r1 = yt[f + 1, lo : lo + w]
        r2 = yt[f + 2, lo : lo + w]
        r3 = yt[f + 3, lo : lo + w]
        for t in range(w):
            u0 = x0 - r0[t]
            u1 = x1 - r1[t]
            u2 = x2 - r2[t]
            u3 = x3 - r3[t]
            dd[t] = (((dd[t] + u0 * u0) + u1 * u1) + u2 * u2) + u3 * u3
        f += 4
    while f < k:
        xf = x[i, f]
        r = yt[f, lo : lo + w]
        for t in range(w):
            u = xf - r[t]
            dd[t] += u * u
        f += 1


@numba.njit(cache=True, nogil=True, inline="always")
def _banded_dp(
    x: np.ndarray, yt: np.ndarray, lo: np.ndarray, hi: np.ndarray, K: int, back: np.ndarray, code_t: type
) -> float:
    """The banded DP: cost at (n-1, m-1) of the slope-limited DTW, backpointers into ``back``.

    x : (n, k) float64, C-contiguous
    yt : (k, m) float64, C-contiguous; y transposed
    lo, hi : (n,) int64, the non-decreasing per-row column ranges of :func:`band_rows`
    K : int, max_run = slope - 1
    back : (n, W) int8 (int16 for slope > 64), out
        back[i, j - lo[i]] = 0 for a diagonal move into (i, j), r for a diagonal + r horizontal
        steps, K + r for a diagonal + r vertical steps; cells past hi[i] are not touched.
    code_t : the type of ``back``'s elements (np.int8 or np.int16)
    returns the accumulated cost at (n-1, m-1), inf if no path lies inside the band.

    A run move costs E(i, j-r) + d(i, j-r+1) + ... + d(i, j), where E(i, c) = D(i-1, c-1) +
    2 d(i, c) is "entered (i, c) by a diagonal". So with A_0 = B_0 = E, A_r(i, j) =
    A_{r-1}(i, j-1) + d(i, j) and B_r(i, j) = B_{r-1}(i-1, j) + d(i, j), D = min(E, A_1..A_k,
    B_1..B_k), ties going to the first in that order. Each cell's distance is needed only at
    that cell, and costs only from the previous row, so the costs live in rolling rows of
    length m + 1 (index = column + 1: column -1 is an inf sentinel) instead of an (n, W) array.

    Called from Python, K is a run-time value (any slope, one compiled function). Inlined into
    :func:`dtw_kernel`'s kernels (``inline="always"``: at numba's IR level), K and code_t are
    constants there, so the loops over run lengths unroll.
    """
    KB = max(K, 1)  # rows B_0..B_{K-1}; one (unused) row when K = 0
    n = x.shape[0]
    m = yt.shape[1]
    width = back.shape[1]
    inf = np.inf
    d_prev = np.full(m + 1, inf)
    d_cur = np.full(m + 1, inf)
    b_prev = np.full((KB, m + 1), inf)
    b_cur = np.full((KB, m + 1), inf)
    dd = np.empty(width)
    # A_r of the current row at offset K: the first K entries are never written and stay
    # inf, so reads of column t - r at the row's left edge mean "outside the band".
    a = np.full((K + 1, width + K), inf)

    # The start cell is not entered by a diagonal, so no run may leave it: A_0 = B_0 = inf.
    _row_distances(x, 0, yt, 0, 1, dd)
    d_prev[1] = dd[0]
    back[0, 0] = 0
    for i in range(1, n):
        lo_i = lo[i]
        w = hi[i] - lo_i + 1
        # Columns < lo_i - 1 may hold values from two rows back; the next row reads from
        # column lo_{i+1} - 1 >= lo_i - 1 on, so one sentinel suffices. Columns > hi_i were
        # never written (hi is non-decreasing) and are still inf.
        d_cur[lo_i] = inf
        _row_distances(x, i, yt, lo_i, w, dd)
        dp = d_prev[lo_i : lo_i + w]  # D(i-1, j-1)
        a0 = a[0, K : K + w]
        for t in range(w):
            a0[t] = dp[t] + 2.0 * dd[t]
        for r in range(1, K + 1):
            src = a[r - 1, K - 1 : K - 1 + w]
            dst = a[r, K : K + w]
            for t in range(w):
                dst[t] = src[t] + dd[t]
        av = a[:, K : K + w]
        bp = b_prev[:, lo_i + 1 : lo_i + 1 + w]
        bc = b_cur[:, lo_i + 1 : lo_i + 1 + w]
        dc = d_cur[lo_i + 1 : lo_i + 1 + w]
        row_back = back[i]
        for t in range(w):
            d = dd[t]
            best = av[0, t]
            code = code_t(0)
            # Branch-free first minimum (selects, not jumps: the winner is unpredictable).
            for r in range(1, K + 1):
                v = av[r, t]
                c = v < best
                best = v if c else best
                code = code_t(r) if c else code
            for r in range(1, K + 1):
                v = bp[r - 1, t] + d
                c = v < best
                best = v if c else best
                code = code_t(K + r) if c else code
                if r < K:
                    bc[r, t] = v
            bc[0, t] = av[0, t]
            dc[t] = best
            row_back[t] = code
        d_prev, d_cur = d_cur, d_prev
        b_prev, b_cur = b_cur, b_prev
    return d_prev[m]


@functools.cache
def dtw_kernel(max_run: int) -> Callable[..., float]:
    """The banded DP kernel for ``max_run = slope - 1``, compiled with max_run as a constant.

    With max_run fixed at compile time the per-cell loops over run lengths unroll and each row
    becomes a few contiguous, branch-free passes that LLVM vectorises: 1.3-3x faster (1-D,
    slopes 3 and 4) than :func:`_banded_dp` taking max_run at run time. Each is a compilation
    of its own (~3 s), so :func:`dtw` uses these only for ``CONSTANT_SLOPES`` (compiled at
    install by ``python -m engine.compile``) and :func:`_banded_dp` for every other slope.
    numba's on-disk cache keys closures by the values they capture, so every slope is compiled
    once per machine.

    The returned kernel is ``kernel(x, yt, lo, hi, back) -> cost``: :func:`_banded_dp` with K
    and code_t fixed.
    """
    if max_run < 0:
        raise AlignmentError(f"max_run must be >= 0, got {max_run}")
    K = max_run  # a compile-time constant inside the kernel
    code_t = np.int8 if 2 * K <= np.iinfo(np.int8).max else np.int16

    @numba.njit(cache=True, nogil=True)
    def kernel(x: np.ndarray, yt: np.ndarray, lo: np.ndarray, hi: np.ndarray, back: np.ndarray) -> float:
        return _banded_dp(x, yt, lo, hi, K, back, code_t)

    return kernel


@numba.njit(cache=True, nogil=True)
def _traceback(back: np.ndarray, lo: np.ndarray, m: int, max_run: int) -> tuple[np.ndarray, np.ndarray]:
    """Walk the backpointers from (n-1, m-1) to (0, 0), emitting every unit-step cell.

    A valid path has at most n + m - 1 cells and every move ends inside the band; the checks
    make a kernel bug an exception instead of a write past the end of an array.
    """
    n = back.shape[0]
    width = back.shape[1]
    cap = n + m - 1
    px = np.empty(cap, dtype=np.int64)
    py = np.empty(cap, dtype=np.int64)
    i = n - 1
    j = m - 1
    p = 0
    px[p] = i
    py[p] = j
    p += 1
    while i > 0 or j > 0:
        col = j - lo[i]
        if col < 0 or col >= width:
            raise RuntimeError("DTW traceback left the band")
        code = back[i, col]
        run = code - max_run if code > max_run else code
        if code < 0 or run > max_run or i - (code > max_run) * run < 1 or j - (code <= max_run) * run < 1:
            raise RuntimeError("DTW traceback found an invalid move")
        if p + run + 1 > cap:
            raise RuntimeError("DTW traceback is longer than n + m - 1")
        for _ in range(run):
            if code > max_run:
                i -= 1
            else:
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
        raise AlignmentError(f"{name} must be (frames,) or (frames, features), got shape {np.shape(a)}")
    if not np.isfinite(arr).all():
        raise AlignmentError(f"{name} contains NaN or inf")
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
        is too narrow; or if the alignment would need more than ``MAX_DTW_BYTES`` of memory.
    ValueError
        On malformed input (shapes, NaN/inf, bad slope or band) or a float64 overflow.

    Notes
    -----
    Only the cells of :func:`band_rows` are evaluated (about half of n x m for equal lengths
    under slope 3, fewer with a band). Memory: (n, W) int8 backpointers, W the widest band row,
    plus O(m k) for a transposed copy of y and O(m slope) rolling cost rows; no n x m array.
    Ties between equal-cost moves go to the diagonal, then shorter horizontal runs, then
    shorter vertical runs, so the result is deterministic.
    """
    if isinstance(slope, bool) or not isinstance(slope, int | np.integer) or slope < 1:
        raise AlignmentError(f"slope must be an int >= 1, got {slope!r}")
    slope = int(slope)
    if band is not None:
        if isinstance(band, bool) or not isinstance(band, int | np.integer) or band < 0:
            raise AlignmentError(f"band must be None or an int >= 0, got {band!r}")
        band = int(band)
    xf = _as_features(x, "x")
    yf = _as_features(y, "y")
    if xf.shape[1] != yf.shape[1]:
        raise AlignmentError(f"x has {xf.shape[1]} features and y has {yf.shape[1]}")
    n, m = xf.shape[0], yf.shape[0]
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
    need = n * int(width.max()) * np.dtype(code_type).itemsize + 8 * (slope + 1) * (int(width.max()) + slope)
    if need > MAX_DTW_BYTES:
        raise AlignmentError(
            f"aligning lengths {n} and {m} under slope limit {slope} needs {need / 2**30:.1f} GiB"
            f" (the limit is {MAX_DTW_BYTES / 2**30:g} GiB): trim the clips or give a band"
        )
    back = np.empty((n, int(width.max())), dtype=code_type)
    yt = np.ascontiguousarray(yf.T)
    if slope in CONSTANT_SLOPES:
        cost = dtw_kernel(max_run)(xf, yt, lo, hi, back)
    else:
        cost = _banded_dp(xf, yt, lo, hi, max_run, back, code_type)
    if not np.isfinite(cost):
        if band is None:  # the parallelogram always holds a path, so the sums overflowed
            raise AlignmentError(
                f"accumulated cost overflows float64 aligning lengths {n} and {m}; rescale the features"
            )
        raise AlignmentError(
            f"no alignment of lengths {n} and {m} under slope limit {slope} within band={band}; widen the band"
        )
    px, py = _traceback(back, lo, m, max_run)
    return Alignment(path_x=px, path_y=py, cost=float(cost), slope=slope)


@numba.njit(cache=True, nogil=True)
def _plain_kernel(x: np.ndarray, yt: np.ndarray, back: np.ndarray) -> float:
    """Unconstrained DTW: D(i, j) = d(i, j) + min(D(i-1, j-1), D(i, j-1), D(i-1, j)).

    back[i, j] = 0 for a diagonal step into (i, j), 1 for a horizontal one (from (i, j-1)),
    2 for a vertical one (from (i-1, j)); ties go in that order. Costs live in two rolling rows.
    """
    n = x.shape[0]
    m = yt.shape[1]
    prev = np.empty(m)
    cur = np.empty(m)
    dd = np.empty(m)
    _row_distances(x, 0, yt, 0, m, dd)
    prev[0] = dd[0]
    back[0, 0] = 0
    for j in range(1, m):
        prev[j] = prev[j - 1] + dd[j]
        back[0, j] = 1
    for i in range(1, n):
        _row_distances(x, i, yt, 0, m, dd)
        cur[0] = prev[0] + dd[0]
        back[i, 0] = 2
        for j in range(1, m):
            best = prev[j - 1]
            code = 0
            if cur[j - 1] < best:
                best = cur[j - 1]
                code = 1
            if prev[j] < best:
                best = prev[j]
                code = 2
            cur[j] = best + dd[j]
            back[i, j] = code
        prev, cur = cur, prev
    return prev[m - 1]


@numba.njit(cache=True, nogil=True)
def _plain_traceback(back: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n, m = back.shape
    px = np.empty(n + m - 1, dtype=np.int64)
    py = np.empty(n + m - 1, dtype=np.int64)
    i, j, p = n - 1, m - 1, 0
    while True:
        px[p] = i
        py[p] = j
        p += 1
        if i == 0 and j == 0:
            break
        code = back[i, j]
        if code != 1:
            i -= 1
        if code != 2:
            j -= 1
    return px[:p][::-1].copy(), py[:p][::-1].copy()


def plain_dtw(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """DTW with unit steps (1, 0), (0, 1), (1, 1), no slope limit and no band, each cell weighted 1.

    The alignment of the score (NOTES "How a result is scored"); analogies use :func:`dtw`.

    Parameters
    ----------
    x : ndarray, (n, k) or (n,)
    y : ndarray, (m, k) or (m,)
        Features, one row per frame; the local cost is the squared Euclidean distance.

    Returns
    -------
    path_x, path_y : ndarray of int64, (L,)
        Frame indices of every path cell from (0, 0) to (n-1, m-1).
    cost : float
        Sum of the local costs along the path.

    Memory is (n, m) int8 backpointers plus O(m k).
    """
    xf = _as_features(x, "x")
    yf = _as_features(y, "y")
    if xf.shape[1] != yf.shape[1]:
        raise AlignmentError(f"x has {xf.shape[1]} features and y has {yf.shape[1]}")
    back = np.empty((xf.shape[0], yf.shape[0]), dtype=np.int8)
    cost = _plain_kernel(xf, np.ascontiguousarray(yf.T), back)
    if not np.isfinite(cost):
        raise AlignmentError(f"accumulated cost overflows float64 aligning lengths {len(xf)} and {len(yf)}")
    px, py = _plain_traceback(back)
    return px, py, float(cost)
