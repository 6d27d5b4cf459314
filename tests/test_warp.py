"""Warping along alignments (§3.2, NOTES 11, 13, 15)."""

from __future__ import annotations

import numpy as np
from scipy.interpolate import make_interp_spline

from engine.warp import compose, resample, source_times, warp


def test_one_to_one_copies():
    x = np.random.default_rng(0).normal(size=(10, 3))
    i = np.arange(10)
    assert np.array_equal(warp(x, i, i, 10), x)


def test_many_to_one_averages():
    x = np.arange(12.0).reshape(6, 2)
    src = np.array([0, 1, 2, 3, 4, 5])
    dst = np.array([0, 0, 1, 1, 1, 2])
    out = warp(x, src, dst, 3)
    assert np.allclose(out, [x[0:2].mean(0), x[2:5].mean(0), x[5]])


def test_one_to_many_uses_an_interpolating_spline():
    """A source frame spread over several destination frames samples the cubic interpolating
    spline across it; the peaks of a short period survive (NOTES 11)."""
    n = 40
    t = np.arange(n)
    x = np.sin(2 * np.pi * t / 8.0)[:, None]  # period of 8 frames
    src = np.repeat(t, 3)  # every source frame → 3 destination frames
    dst = np.arange(3 * n)
    out = warp(x, src, dst, 3 * n)
    times, many = source_times(src, dst, n, 3 * n)
    assert not many.any()
    assert np.allclose(times[3:6], [1 - 1 / 3, 1.0, 1 + 1 / 3])
    spline = make_interp_spline(t.astype(float), x, k=3, axis=0)
    assert np.allclose(out, spline(np.clip(times, 0, n - 1)))
    assert np.allclose(out[1::3], x)  # the middle copy is the sample itself
    assert out.max() > 0.98


def test_delta_dofs_are_warped_as_running_sums():
    """NOTES 15: a retimed clip covers the same ground, it does not double its speed."""
    n = 50
    step = np.full((n, 1), 2.0)  # 2 cm per frame
    src = np.repeat(np.arange(n), 2)
    dst = np.arange(2 * n)
    out = warp(step, src, dst, 2 * n, delta=np.array([True]))
    assert abs(out[1:, 0].sum() - step[1:, 0].sum()) < 1e-9
    assert np.allclose(out[2:-2, 0], 1.0)


def test_resample_identity_and_half_speed():
    x = np.random.default_rng(3).normal(size=(30, 2))
    assert np.array_equal(resample(x, np.arange(30.0)), x)
    slow = resample(x, np.linspace(0, 29, 59))
    assert np.allclose(slow[::2], x)


def test_compose_through_identity_and_sorted():
    path = (np.array([0, 1, 1, 2, 3, 4]), np.array([0, 0, 1, 2, 3, 3]))
    ident = (np.arange(4), np.arange(4))
    got = compose(path, ident)
    assert np.array_equal(got[0], path[0]) and np.array_equal(got[1], path[1])
    twice = compose((np.array([0, 1, 2]), np.array([0, 1, 1])), (np.array([0, 1]), np.array([0, 1])))
    assert np.array_equal(twice[0], [0, 1, 2]) and np.array_equal(twice[1], [0, 1, 1])
