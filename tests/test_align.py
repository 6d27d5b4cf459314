"""Tests for engine.align: slope-limited DTW (paper §3.2, NOTES 9, 19).

The reference is a brute force: enumerate every path made of the composite moves (a diagonal
step, then up to slope - 1 horizontal or vertical steps) and take the cheapest.
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

from engine.align import (
    CONSTANT_SLOPES,
    Alignment,
    AlignmentError,
    _banded_dp,
    band_rows,
    dtw,
    dtw_kernel,
    required_slope,
)


def local_distances(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    x = x.reshape(len(x), -1)
    y = y.reshape(len(y), -1)
    return ((x[:, None, :] - y[None, :, :]) ** 2).sum(-1)


def all_paths(n: int, m: int, slope: int) -> list[list[tuple[int, int]]]:
    """Every cell sequence from (0, 0) to (n-1, m-1) built from composite moves."""
    k = slope - 1
    out: list[list[tuple[int, int]]] = []

    def extend(path: list[tuple[int, int]]) -> None:
        i, j = path[-1]
        if (i, j) == (n - 1, m - 1):
            out.append(path)
            return
        if i + 1 >= n or j + 1 >= m:
            return
        diag = (i + 1, j + 1)
        extend([*path, diag])
        for r in range(1, k + 1):
            if j + 1 + r < m:
                extend([*path, diag, *[(i + 1, j + 1 + t) for t in range(1, r + 1)]])
            if i + 1 + r < n:
                extend([*path, diag, *[(i + 1 + t, j + 1) for t in range(1, r + 1)]])

    extend([(0, 0)])
    return out


def path_cost(px: np.ndarray, py: np.ndarray, d: np.ndarray) -> float:
    """Symmetric weighting: start cell 1, a diagonal step 2, a horizontal/vertical step 1."""
    cost = d[px[0], py[0]]
    for t in range(1, len(px)):
        w = 2.0 if (px[t] - px[t - 1], py[t] - py[t - 1]) == (1, 1) else 1.0
        cost += w * d[px[t], py[t]]
    return float(cost)


def steps(px: np.ndarray, py: np.ndarray) -> list[str]:
    """'D', 'H' or 'V' per unit step; fails on anything that is not a unit step."""
    out = []
    for di, dj in zip(np.diff(px), np.diff(py), strict=True):
        out.append({(1, 1): "D", (0, 1): "H", (1, 0): "V"}[(int(di), int(dj))])
    return out


def check_slope_limited(al: Alignment, n: int, m: int, slope: int) -> list[tuple[str, int]]:
    """Assert the path is a valid slope-limited path; return its runs of non-diagonal steps."""
    assert al.path_x.dtype.kind == "i" and al.path_y.dtype.kind == "i"
    assert len(al.path_x) == len(al.path_y)
    assert (al.path_x[0], al.path_y[0]) == (0, 0)
    assert (al.path_x[-1], al.path_y[-1]) == (n - 1, m - 1)
    s = steps(al.path_x, al.path_y)
    runs = []
    pos = 0
    for kind, group in itertools.groupby(s):
        length = len(list(group))
        if kind != "D":
            assert length <= slope - 1, f"run of {length} {kind} steps at step {pos}"
            # Every run is preceded by a diagonal and followed by one (or ends the path).
            assert pos > 0 and s[pos - 1] == "D"
            assert pos + length == len(s) or s[pos + length] == "D"
            runs.append((kind, length))
        pos += length
    return runs


def random_walk(rng: np.random.Generator, n: int, k: int) -> np.ndarray:
    return rng.standard_normal((n, k)).cumsum(axis=0)


# --- brute force -------------------------------------------------------------------------


@pytest.mark.parametrize("slope", [2, 3, 4])
@pytest.mark.parametrize("dim", [1, 3, 13])
def test_matches_brute_force(slope: int, dim: int) -> None:
    checked = 0
    for seed in range(3):
        rng = np.random.default_rng(1000 * slope + 10 * dim + seed)
        for n, m in itertools.product(range(2, 8), repeat=2):
            x = rng.standard_normal((n, dim))
            y = rng.standard_normal((m, dim))
            if dim == 1:
                x, y = x[:, 0], y[:, 0]  # also exercise the (n,) input form
            d = local_distances(x, y)
            paths = all_paths(n, m, slope)
            if not paths:
                assert max(n - 1, m - 1) > slope * min(n - 1, m - 1)
                with pytest.raises(AlignmentError):
                    dtw(x, y, slope=slope)
                continue
            best = min(path_cost(np.array(p)[:, 0], np.array(p)[:, 1], d) for p in paths)
            al = dtw(x, y, slope=slope)
            assert al.slope == slope
            assert al.cost == pytest.approx(best, rel=1e-9, abs=1e-12)
            assert path_cost(al.path_x, al.path_y, d) == pytest.approx(best, rel=1e-9, abs=1e-12)
            cells = list(zip(al.path_x.tolist(), al.path_y.tolist(), strict=True))
            assert cells in paths
            checked += 1
    assert checked > 50


def test_brute_force_includes_3x_length_ratio() -> None:
    # (3, 7) and (7, 3): 2 x 6 steps, exactly the slope-3 limit; (3, 8) is beyond it.
    rng = np.random.default_rng(7)
    for n, m in [(3, 7), (7, 3), (2, 4), (4, 10)]:
        x, y = rng.standard_normal(n), rng.standard_normal(m)
        d = local_distances(x, y)
        best = min(path_cost(np.array(p)[:, 0], np.array(p)[:, 1], d) for p in all_paths(n, m, 3))
        assert dtw(x, y).cost == pytest.approx(best, rel=1e-9)
    assert all_paths(3, 8, 3) == []
    with pytest.raises(AlignmentError):
        dtw(np.zeros(3), np.zeros(8))


@pytest.mark.parametrize("slope", [3, 4])
def test_band_matches_brute_force(slope: int) -> None:
    rng = np.random.default_rng(slope)
    seen_refusal = seen_path = False
    for n, m in itertools.product(range(2, 8), repeat=2):
        paths = all_paths(n, m, slope)
        if not paths:
            continue
        x, y = rng.standard_normal((n, 2)), rng.standard_normal((m, 2))
        d = local_distances(x, y)
        for band in range(0, 3):
            # The window of the spec: |j - i (m-1)/(n-1)| <= band on every cell of the path.
            inside = [
                p for p in paths if all(abs(j * (n - 1) - i * (m - 1)) <= band * (n - 1) for i, j in p)
            ]
            if not inside:
                with pytest.raises(AlignmentError):
                    dtw(x, y, slope=slope, band=band)
                seen_refusal = True
                continue
            best = min(path_cost(np.array(p)[:, 0], np.array(p)[:, 1], d) for p in inside)
            al = dtw(x, y, slope=slope, band=band)
            assert al.cost == pytest.approx(best, rel=1e-9, abs=1e-12)
            seen_path = True
    assert seen_refusal and seen_path


# --- slope limit -------------------------------------------------------------------------


@pytest.mark.parametrize("slope", [3, 4])
def test_slope_limit_on_long_unequal_clips(slope: int) -> None:
    rng = np.random.default_rng(42)
    n, m = 200, 350
    x, y = random_walk(rng, n, 1), random_walk(rng, m, 1)
    al = dtw(x, y, slope=slope)
    runs = check_slope_limited(al, n, m, slope)
    # The limit must actually bind on random walks, or this test could not catch its absence.
    assert max(length for _, length in runs) == slope - 1
    assert {kind for kind, _ in runs} == {"H", "V"}
    assert path_cost(al.path_x, al.path_y, local_distances(x, y)) == pytest.approx(al.cost, rel=1e-12)


def test_slope_one_is_the_diagonal() -> None:
    rng = np.random.default_rng(3)
    x, y = rng.standard_normal(9), rng.standard_normal(9)
    al = dtw(x, y, slope=1)
    assert np.array_equal(al.path_x, np.arange(9)) and np.array_equal(al.path_y, np.arange(9))
    assert al.cost == pytest.approx((x[0] - y[0]) ** 2 + 2 * ((x[1:] - y[1:]) ** 2).sum())
    with pytest.raises(AlignmentError):
        dtw(x, y[:8], slope=1)


def test_one_frame_each() -> None:
    al = dtw(np.array([1.0]), np.array([3.0]))
    assert al.path_x.tolist() == [0] and al.path_y.tolist() == [0]
    assert al.cost == 4.0
    with pytest.raises(AlignmentError, match="lengths 1 and 4"):
        dtw(np.array([1.0]), np.zeros(4))


# --- band --------------------------------------------------------------------------------


def test_wide_band_equals_unbanded() -> None:
    rng = np.random.default_rng(5)
    n, m = 300, 420
    x, y = random_walk(rng, n, 4), random_walk(rng, m, 4)
    free = dtw(x, y)
    # A band that just contains the free optimum must find it again (it is still admissible
    # and nothing cheaper can appear in a subset); a huge band is the same problem.
    dev = np.abs(free.path_y * (n - 1) - free.path_x * (m - 1)) / (n - 1)
    for band in (int(np.ceil(dev.max())), 10 * m):
        banded = dtw(x, y, band=band)
        assert banded.cost == free.cost
        assert np.array_equal(banded.path_x, free.path_x)
        assert np.array_equal(banded.path_y, free.path_y)
    # A band narrower than the free path's excursion must cost more (here it does).
    tight = dtw(x, y, band=max(int(dev.max()) // 4, 3))
    assert tight.cost > free.cost
    check_slope_limited(tight, n, m, 3)


@pytest.mark.parametrize("band", [None, 0, 5])
def test_identical_sequences_align_on_the_diagonal(band: int | None) -> None:
    x = random_walk(np.random.default_rng(11), 150, 3)
    al = dtw(x, x.copy(), band=band)
    assert np.array_equal(al.path_x, np.arange(150))
    assert np.array_equal(al.path_y, np.arange(150))
    assert al.cost == 0.0 and al.normalized_cost == 0.0


def test_narrow_band_without_a_path_raises() -> None:
    rng = np.random.default_rng(2)
    x, y = rng.standard_normal(100), rng.standard_normal(290)  # 99 x 289 steps: slope ~2.92
    dtw(x, y)  # fine without a band
    for band in (0, 1):
        with pytest.raises(AlignmentError, match="band"):
            dtw(x, y, band=band)


def test_band_rows_contain_every_path_cell() -> None:
    for n, m, slope in [(5, 9, 3), (7, 7, 3), (6, 4, 4), (7, 3, 3)]:
        lo, hi = band_rows(n, m, slope)
        assert lo[0] == hi[0] == 0 and hi[-1] == m - 1
        assert (np.diff(lo) >= 0).all() and (np.diff(hi) >= 0).all()
        used = {c for p in all_paths(n, m, slope) for c in p}
        assert all(lo[i] <= j <= hi[i] for i, j in used)
        # The band may over-cover by less than one run per row, never more.
        for i in range(n):
            cols = [j for r, j in used if r == i]
            assert min(cols) - lo[i] < slope and hi[i] - max(cols) < slope


# --- lengths beyond the limit (NOTES 19) -------------------------------------------------


def test_lengths_beyond_slope_limit() -> None:
    x, y = np.zeros(10), np.linspace(0, 1, 35)
    with pytest.raises(AlignmentError, match=r"lengths 10 and 35 under slope limit 3.*slope >= 4"):
        dtw(x, y)
    assert required_slope(10, 35) == 4
    al = dtw(x, y, slope=required_slope(10, 35))
    check_slope_limited(al, 10, 35, 4)
    assert issubclass(AlignmentError, ValueError)


@pytest.mark.parametrize(
    ("n", "m", "expected"),
    [(10, 35, 4), (35, 10, 4), (10, 28, 3), (10, 29, 4), (50, 50, 3), (2, 9, 8), (1, 1, 3), (101, 2, 100)],
)
def test_required_slope(n: int, m: int, expected: int) -> None:
    assert required_slope(n, m) == expected
    x, y = np.zeros(n), np.zeros(m)
    dtw(x, y, slope=expected)
    if expected > 3:
        with pytest.raises(AlignmentError):
            dtw(x, y, slope=expected - 1)


def test_required_slope_single_frame() -> None:
    with pytest.raises(AlignmentError):
        required_slope(1, 5)


# --- memory ------------------------------------------------------------------------------


def test_band_keeps_memory_linear() -> None:
    # An n x m float64 matrix here would be 3.2 GB; the band stores 20000 x 21 int8.
    rng = np.random.default_rng(0)
    n = 20000
    x, y = rng.standard_normal(n).cumsum(), rng.standard_normal(n).cumsum()
    lo, hi = band_rows(n, n, 3, 10)
    assert (hi - lo + 1).max() == 21
    al = dtw(x, y, band=10)
    check_slope_limited(al, n, n, 3)
    assert np.abs(al.path_x - al.path_y).max() <= 10
    d = (x[al.path_x] - y[al.path_y]) ** 2
    w = np.where((np.diff(al.path_x) == 1) & (np.diff(al.path_y) == 1), 2.0, 1.0)
    assert al.cost == pytest.approx(d[0] + (w * d[1:]).sum(), rel=1e-12)


# --- larger inputs against an independent DP -------------------------------------------


def reference_dp(d: np.ndarray, slope: int, allowed: np.ndarray) -> float:
    """Plain O(n m slope^2) DP over composite-move endpoints, no band bookkeeping, no tricks."""
    n, m = d.shape
    k = slope - 1
    big = np.full((n, m), np.inf)
    big[0, 0] = d[0, 0]
    for i in range(1, n):
        for j in range(1, m):
            if not allowed[i, j]:
                continue
            cands = [big[i - 1, j - 1] + 2 * d[i, j]]
            for r in range(1, k + 1):
                if j - 1 - r >= 0 and allowed[i, j - r : j + 1].all():
                    cands.append(big[i - 1, j - 1 - r] + 2 * d[i, j - r] + d[i, j - r + 1 : j + 1].sum())
                if i - 1 - r >= 0 and allowed[i - r : i + 1, j].all():
                    cands.append(big[i - 1 - r, j - 1] + 2 * d[i - r, j] + d[i - r + 1 : i + 1, j].sum())
            big[i, j] = min(cands)
    return float(big[n - 1, m - 1])


@pytest.mark.parametrize(
    ("n", "m", "k", "slope", "band"),
    [(60, 90, 1, 3, None), (70, 50, 5, 3, None), (60, 65, 2, 3, 6), (40, 100, 1, 4, None), (50, 55, 3, 5, 4),
     (45, 45, 9, 2, None)],
)
def test_matches_reference_dp(n: int, m: int, k: int, slope: int, band: int | None) -> None:
    rng = np.random.default_rng(n * m + k)
    x, y = random_walk(rng, n, k), random_walk(rng, m, k)
    d = local_distances(x, y)
    ii, jj = np.indices((n, m))
    allowed = np.ones((n, m), bool) if band is None else np.abs(jj * (n - 1) - ii * (m - 1)) <= band * (n - 1)
    al = dtw(x, y, slope=slope, band=band)
    assert al.cost == pytest.approx(reference_dp(d, slope, allowed), rel=1e-12)
    check_slope_limited(al, n, m, slope)
    assert allowed[al.path_x, al.path_y].all()


def test_kernels_are_compiled_once_per_slope() -> None:
    assert dtw_kernel(2) is dtw_kernel(2)
    assert dtw_kernel(2) is not dtw_kernel(3)


@pytest.mark.parametrize("slope", CONSTANT_SLOPES)
@pytest.mark.parametrize("band", [None, 5])
def test_the_any_slope_kernel_gives_the_constant_kernels_bits(slope: int, band: int | None) -> None:
    """dtw() runs a kernel of its own at CONSTANT_SLOPES and one shared kernel at every other
    slope: the same DP, so the same costs and backpointers to the bit (ties too)."""
    rng = np.random.default_rng(slope)
    for n, m, k in [(40, 55, 1), (60, 47, 7), (33, 33, 60)]:
        x, y = random_walk(rng, n, k), random_walk(rng, m, k)
        if k == 7:
            x, y = np.round(x), np.round(y)  # many equal costs
        lo, hi = band_rows(n, m, slope, band)
        yt = np.ascontiguousarray(y.reshape(m, -1).T)
        x = np.ascontiguousarray(x.reshape(n, -1))
        backs = [np.zeros((n, int((hi - lo).max()) + 1), np.int8) for _ in range(2)]
        own = dtw_kernel(slope - 1)(x, yt, lo, hi, backs[0])
        shared = _banded_dp(x, yt, lo, hi, slope - 1, backs[1], np.int8)
        assert np.float64(own).tobytes() == np.float64(shared).tobytes()
        assert np.array_equal(backs[0], backs[1])


def test_very_wide_slope_uses_wide_codes() -> None:
    # 2 x 141 frames need one run of 139 horizontal steps: codes up to 278 need int16.
    x, y = np.array([0.0, 1.0]), np.linspace(0.0, 1.0, 141)
    assert required_slope(2, 141) == 140
    al = dtw(x, y, slope=140)
    assert steps(al.path_x, al.path_y) == ["D"] + ["H"] * 139
    assert al.cost == pytest.approx(((x[1] - y[1:]) ** 2).sum() + (x[1] - y[1]) ** 2)


def test_overflowing_features_are_refused() -> None:
    with pytest.raises(ValueError, match="overflow"):
        dtw(np.full(5, 1e200), np.full(5, -1e200))


# --- API ---------------------------------------------------------------------------------


def test_alignment_api() -> None:
    rng = np.random.default_rng(9)
    x, y = rng.standard_normal(30), rng.standard_normal(45)
    al = dtw(x, y)
    assert al.normalized_cost == pytest.approx(al.cost / 75)
    assert al.path_x.dtype == np.int64
    with pytest.raises(dataclasses.FrozenInstanceError):
        al.cost = 0.0  # type: ignore[misc]
    col = dtw(x[:, None], y[:, None])
    assert col.cost == al.cost and np.array_equal(col.path_y, al.path_y)


def test_input_validation() -> None:
    with pytest.raises(ValueError, match="features"):
        dtw(np.zeros((5, 2)), np.zeros((5, 3)))
    with pytest.raises(ValueError, match="NaN"):
        dtw(np.array([0.0, np.nan, 1.0]), np.zeros(3))
    with pytest.raises(ValueError, match="slope"):
        dtw(np.zeros(5), np.zeros(5), slope=0)
    with pytest.raises(ValueError, match="band"):
        dtw(np.zeros(5), np.zeros(5), band=-1)
