"""Timing curves (§3.6, NOTES 12, 14): monotone refinement and inversion."""

from __future__ import annotations

import numpy as np
import pytest

from engine.model import Weights
from engine.timing import invert, monotone_quadratic_fit, retime


def test_linear_curves_are_kept_exactly():
    y = 1.5 * np.arange(80.0)
    assert np.abs(monotone_quadratic_fit(y, 3.0) - y).max() < 1e-9
    times = invert(y)
    assert times.size == round(1.5 * 79) + 1
    assert times[0] == 0.0 and abs(times[-1] - 79.0) < 1e-9


def test_noisy_curve_becomes_strictly_increasing_within_the_slope_limit():
    rng = np.random.default_rng(0)
    j = np.arange(200.0)
    y = j + 6.0 * np.sin(j / 5.0) + rng.normal(scale=2.0, size=j.size)  # not monotone
    assert (np.diff(y) < 0).any()
    fitted = monotone_quadratic_fit(y, 3.0)
    slopes = np.diff(fitted)
    assert slopes.min() > 1 / 3 - 1e-6 and slopes.max() < 3 + 1e-6
    assert np.abs(fitted - y).mean() < 4.0


def test_retiming_factor_is_recovered_exactly():
    """A' = A retimed by s (S_A' = s·S_A) gives B' = s·len(B) with a = s (no prior, NOTES 14)."""
    n_b = 90
    s_a = np.linspace(0, 150, n_b)
    for s in (0.6, 1.5):
        r = retime([s_a], [s * s_a], Weights(8.0, 8.0, 1.0), slope_limit=3)
        assert np.abs(r.b_prime_of_b - s * np.arange(n_b)).max() < 1e-6
        assert r.b_of_b_prime.size == round(s * (n_b - 1)) + 1


@pytest.mark.parametrize("n", [126, 224, 249, 456])
def test_lengths_whose_knots_round_short_are_fitted(n):
    """(n_ctrl - 2)·h rounds to just below n - 1 for these n: the fit must still cover every sample."""
    y = 1.3 * np.arange(n, dtype=float)
    fitted = monotone_quadratic_fit(y, 3.0)
    assert np.allclose(fitted, y, atol=1e-6)
