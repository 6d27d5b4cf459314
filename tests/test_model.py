"""The a(t)·x + b(t) fit (§3.3–3.5, NOTES 1–5): banded solve, exact checks, several pairs."""

from __future__ import annotations

import numpy as np
import pytest

from engine.model import Weights, fit


def _dense(an_list, apn_list, w: Weights):
    """Eq. 6 as corrected by NOTES 1–2, assembled densely, on already-normalised 1-DOF data."""
    n = an_list[0].size
    s = np.zeros((n, n))
    s[0, :2] = [-1.0, 1.0]
    s[-1, -2:] = [-1.0, 1.0]
    for i in range(1, n - 1):
        s[i, i - 1], s[i, i + 1] = -0.5, 0.5
    ss, eye = s.T @ s, np.eye(n)
    an, apn = np.stack(an_list), np.stack(apn_list)
    haa = np.diag((an**2).mean(0)) + w.w_a * ss + w.mu * eye
    hab = np.diag(an.mean(0))
    hbb = eye + w.w_b * ss
    h = np.block([[haa, hab], [hab, hbb]])
    z = np.linalg.solve(h, np.concatenate([(an * apn).mean(0) + w.mu, apn.mean(0)]))
    return z[:n], z[n:]


def _curves(seed: int, n: int = 120, d: int = 5) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.cumsum(rng.normal(size=(n, d)), axis=0)


@pytest.mark.parametrize("w", [Weights(2.0, 2.0, 0.01), Weights(8.0, 0.5, 1.0), Weights(0.0, 30.0, 0.1)])
def test_banded_solution_equals_dense(w):
    a, ap = _curves(0), _curves(1)
    model = fit([a], [ap], w, floor=1e-12)
    for k in range(a.shape[1]):
        c, sd = a[:, k].mean(), a[:, k].std()
        ra, rb = _dense([(a[:, k] - c) / sd], [(ap[:, k] - c) / sd], w)
        assert np.abs(model.a[:, k] - ra).max() < 1e-9
        assert np.abs(model.b[:, k] - (sd * rb + c * (1 - ra))).max() < 1e-8


def test_several_pairs_add_their_data_terms():
    w = Weights(3.0, 3.0, 0.5)
    a1, a2, ap1, ap2 = (_curves(s, d=1)[:, 0] for s in range(4))
    model = fit([a1[:, None], a2[:, None]], [ap1[:, None], ap2[:, None]], w, floor=1e-12)
    pooled = np.concatenate([a1, a2])
    c, sd = pooled.mean(), pooled.std()
    ra, _ = _dense([(a1 - c) / sd, (a2 - c) / sd], [(ap1 - c) / sd, (ap2 - c) / sd], w)
    assert np.abs(model.a[:, 0] - ra).max() < 1e-9
    single = fit([a1[:, None]], [ap1[:, None]], w, floor=1e-12)
    assert np.abs(single.a[:, 0] - ra).max() > 1e-3  # the second pair does change the fit


@pytest.mark.parametrize("w", [Weights(0.01, 0.01, 0.0), Weights(2.0, 2.0, 0.01), Weights(8.0, 8.0, 10.0)])
def test_identity_analogy_is_exact_for_any_weights(w):
    a, b = _curves(2), _curves(3)
    model = fit([a], [a], w)
    assert np.abs(model.apply(b) - b).max() < 1e-10


def test_affine_analogy_gives_affine_result():
    """A : (cA + d) :: B → cB + d: exact without the prior, within O(mu) with it."""
    a, b = _curves(4), _curves(5)
    c, d = np.array([1.7, -0.4, 1.0, 2.5, 0.9]), np.array([3.0, -20.0, 0.5, 0.0, 7.0])
    target = c * b + d
    exact = fit([a], [c * a + d], Weights(2.0, 2.0, 0.0))
    assert np.abs(exact.apply(b) - target).max() < 1e-6 * np.abs(target).max()
    errors = [np.abs(fit([a], [c * a + d], Weights(2.0, 2.0, mu)).apply(b) - target).max() for mu in (1.0, 0.1, 0.01)]
    assert errors[0] > errors[1] > errors[2]


def test_still_dof_becomes_a_pure_offset():
    """NOTES 4: where A does not move, a → 1 and b carries the change; B keeps its motion."""
    n = 100
    a = np.full((n, 1), 0.3)
    ap = np.full((n, 1), 0.5)
    b = np.sin(np.linspace(0, 6, n))[:, None]
    out = fit([a], [ap], Weights(2.0, 2.0, 0.01), floor=1e-2).apply(b)
    assert np.abs(out - (b + 0.2)).max() < 1e-6


def test_offset_baseline_is_a_constant_shift():
    a, ap, b = _curves(6), _curves(7), _curves(8)
    model = fit([a], [ap], kind="offset")
    assert np.all(model.a == 1.0)
    assert np.allclose(model.b, (ap - a).mean(axis=0))
    assert np.allclose(model.apply(b), b + (ap - a).mean(axis=0))


def test_residual_measures_misfit():
    a = _curves(9)
    assert fit([a], [a]).residual < 1e-12
    assert fit([a], [_curves(10)]).residual > 0.1
