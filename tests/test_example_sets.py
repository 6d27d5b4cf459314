"""The paper's properties under the default settings, and example sets whose pairs count by how
well they match the target (engine/relevance.py), on real Bandai clips."""

from __future__ import annotations

import numpy as np
import pytest
from test_analogy import _retimed

from engine import represent as R
from engine.analogy import analogize, transfer
from engine.config import AnalogyConfig
from engine.examples import prepare
from engine.metrics import pose_distance
from engine.relevance import LEAVE_OUT, relevance


@pytest.mark.parametrize("style", ["elderly", "masculine", "youthful"])
def test_a_to_a_prime_applied_to_a_gives_a_prime_timing_included(clip, style):
    """A : A' :: A gives A' by default: B = A matches its example exactly, so it is trusted
    fully (the retiming and the path included)."""
    a, ap = clip("walk_normal_001"), clip(f"walk_{style}_001")
    r = analogize(a, ap, a)
    d = r.diagnostics
    assert d.trust == {"pose": 1.0, "timing": 1.0, "path": 1.0}
    assert abs(r.motion.n_frames / ap.n_frames - 1.0) < 0.02  # A' is 1.52x, 0.99x, 0.98x A's length
    ratio = pose_distance(r.motion, ap) / pose_distance(a, ap)
    print(f"{style}: d(B', A') / d(A, A') = {ratio:.3f}, frames {r.motion.n_frames} vs A' {ap.n_frames}")
    assert ratio < 0.35


@pytest.mark.parametrize("s", [0.6, 1.5])
@pytest.mark.parametrize("target", ["walk_normal_002", "walk-turn-left_normal_001"])
def test_a_retimed_example_retimes_b_by_default(clip, s, target):
    """A' = A played at speed s gives B' at B's length × s (§3.6), with no flags: a walk
    example is trusted on walks and turning walks."""
    a, b = clip("walk_normal_001"), clip(target)
    r = analogize(a, _retimed(a, s), b)
    print(f"{target} s={s}: len(B')={r.motion.n_frames}, s*len(B)={s * b.n_frames:.1f}, trust {r.diagnostics.trust}")
    assert abs(r.motion.n_frames / (s * b.n_frames) - 1.0) < 0.05


def test_a_walk_example_on_a_wave_keeps_the_waves_timing_and_path(clip):
    """Little trust where B does not move as the examples do: B's own length and rhythm, B's
    own path (the elderly walk is 1.52x the walk's length and slower over the ground)."""
    a, ap, b = clip("walk_normal_001"), clip("walk_elderly_001"), clip("wave-right-hand_normal_001")
    r = analogize(a, ap, b)
    d = r.diagnostics
    assert d.trust["timing"] < 0.05 and d.trust["path"] < 0.05 and d.trust["pose"] < 0.5
    assert abs(r.motion.n_frames / b.n_frames - 1.0) < 0.02
    xb, xbp = R.to_matrix(b, r.layout), R.to_matrix(r.motion, r.layout)
    ground = [r.layout.column(n) for n in ("root.dx_local", "root.dz_local")]
    n = min(len(xb), len(xbp))
    assert np.abs(np.cumsum(xbp[:n, ground] - xb[:n, ground], axis=0)).max() < 2.0  # cm of drift over the clip
    # The paper's pipeline, every pair trusted in full, makes the wave 1.5x as long.
    full = analogize(a, ap, b, AnalogyConfig(relevance="equal"))
    assert full.motion.n_frames > 1.3 * b.n_frames


def test_the_pair_that_moves_as_b_does_counts_most(clip):
    """An example set of a walk and a raise: a walk target learns from the walk pair, a raise
    target from the raise pair; each pair's weight is in the diagnostics, summing to 1."""
    a = [clip("walk_normal_001"), clip("raise-up-right-hand_normal_001")]
    ap = [clip("walk_elderly_001"), clip("raise-up-right-hand_elderly_001")]
    examples = prepare(a, ap, AnalogyConfig())
    walk = transfer(examples, clip("walk_normal_002")).diagnostics
    wave = transfer(examples, clip("wave-right-hand_normal_001")).diagnostics
    print("walk target:", walk.pair_weights, walk.pair_spread, "wave target:", wave.pair_weights, wave.pair_spread)
    assert sum(walk.pair_weights) == pytest.approx(1.0) and sum(wave.pair_weights) == pytest.approx(1.0)
    assert walk.pair_weights[0] > 0.9
    assert wave.pair_weights[1] > 0.6  # both stand and move the right arm
    assert walk.pair_spread[0] < 0.2 < walk.pair_spread[1]


def test_prepared_examples_give_what_a_single_call_gives(clip):
    """Examples prepared once and reused for several targets give each target exactly the B'
    of its own ``analogize`` call."""
    a = [clip("walk_normal_001"), clip("raise-up-right-hand_normal_001")]
    ap = [clip("walk_elderly_001"), clip("raise-up-right-hand_elderly_001")]
    examples = prepare(a, ap, AnalogyConfig())
    for name in ("walk-turn-left_normal_001", "wave-right-hand_normal_001"):
        b = clip(name)
        once = transfer(examples, b)
        alone = analogize(a, ap, b)
        np.testing.assert_array_equal(once.motion.channels, alone.motion.channels)
        assert once.diagnostics.pair_weights == alone.diagnostics.pair_weights


def test_a_pair_that_does_not_match_is_left_out_and_named():
    """A pair whose share stays under LEAVE_OUT gets no weight at all; the others share 1."""
    rng = np.random.default_rng(0)
    r = np.concatenate([rng.uniform(0.0, 0.02, (1, 30, 4)), rng.uniform(0.3, 0.4, (1, 30, 4))])
    z = np.array([[0.1] * 4, [2.0] * 4])
    rel = relevance(r, z, np.array([0, 1, 2, 3, 3]), root=0, sigma=0.05, zeta=0.6, tau=0.6)
    assert rel.left_out == [1] and rel.weights[1].max() == 0.0
    np.testing.assert_allclose(rel.weights.sum(axis=0), 1.0)
    assert rel.pair_weights[0] == pytest.approx(1.0) and LEAVE_OUT > 0
    assert np.all(rel.trust == pytest.approx(np.exp(-((0.1 / 0.6) ** 2))))
