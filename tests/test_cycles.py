"""Cycle-aware alignment of locomotion (engine/cycles.py) on real Bandai clips."""

from __future__ import annotations

import numpy as np
import pytest
from test_analogy import _retimed

from engine import kinematics as K
from engine import represent as R
from engine.analogy import analogize
from engine.config import AnalogyConfig
from engine.cycles import a_cycles, cycle_map, follow, foot_strikes, is_cyclic, unwrap


@pytest.mark.parametrize(
    ("label", "lo", "hi"),
    [
        # 9.1 s of walking at ~1.6 steps per second (SOURCES.md: about 10 m); 14 found.
        ("walk_normal_001", 12, 17),
        # 13.8 s of a slow elderly walk: 25 found.
        ("walk_elderly_001", 22, 30),
        # 2.3 s of running, ~2.5 gait cycles: 5 steps found; the shortest run, 3.
        ("run_normal_001", 3, 7),
        ("run_active_001", 3, 5),
    ],
)
def test_steps_of_real_walks_and_runs(clip, label, lo, hi):
    s = foot_strikes(clip(label))
    assert lo <= s.n_steps <= hi, s.frames
    assert np.all(np.diff(s.frames) > 0) and np.all(s.legs[1:] != s.legs[:-1])  # alternating feet
    assert s.frames.min() > 0
    steps = np.diff(s.frames) / 30.0  # seconds
    assert 0.2 < steps.min() and steps.max() < 1.5
    assert is_cyclic(s)


@pytest.mark.parametrize("label", ["wave-right-hand_normal_001", "raise-up-left-hand_normal_001"])
def test_in_place_motions_have_no_cycles(clip, label):
    s = foot_strikes(clip(label))
    assert s.n_steps == 0 and not is_cyclic(s)


def test_cycle_map_matches_strike_to_strike_and_is_monotone(clip):
    a, b = clip("walk_normal_001"), clip("run_normal_001")
    sa, sb = foot_strikes(a), foot_strikes(b)
    cycles = a_cycles(sa)
    n_cycles = (sa.frames.size - 1) // 2
    assert len(cycles) == n_cycles - 2 and cycles[0] == 2  # first and last cycle of A left out
    assert a_cycles(sa, 1) == [cycles[len(cycles) // 2]] and a_cycles(sa, 99) == cycles
    for c in cycles:
        times, rate = cycle_map(sb, b.n_frames, sa, c, a.n_frames)
        assert np.all(rate > 0)
        # Each B strike lands on the strike of the same foot in the chosen A cycle.
        for f, leg in zip(sb.frames[:-1], sb.legs[:-1], strict=True):
            i = c if sa.legs[c] == leg else c + 1
            assert times[f] == pytest.approx(sa.frames[i])
        # Within each B step the A time increases; across strikes it starts the cycle again.
        k = np.searchsorted(sb.frames, np.arange(b.n_frames), side="right")
        same_step = k[1:] == k[:-1]
        assert np.all(np.diff(times)[same_step] > 0)
        # The phase (A time elapsed) is strictly increasing over the whole of B.
        assert np.all(np.diff(unwrap(times, rate)) > 0)
        assert times.min() >= 0 and times.max() <= a.n_frames - 1
    ident = np.arange(a.n_frames, dtype=float)
    t2, r2 = follow(times, rate, ident)
    np.testing.assert_allclose(t2, times) and np.testing.assert_allclose(r2, rate)


def test_analogize_chooses_cycles_for_locomotion_only(clip):
    a, ap = clip("walk_normal_001"), clip("walk_masculine_001")
    run = analogize(a, ap, clip("run_normal_001"), AnalogyConfig(cycles="auto", cleanup=False))
    assert run.diagnostics.alignment == "cycles"
    assert run.diagnostics.steps == {"a": [14], "b": 5, "a_cycles": [5]}
    assert set(run.diagnostics.alignment_costs) == {"A'0->A0"}
    wave = analogize(a, ap, clip("wave-right-hand_normal_001"), AnalogyConfig(cycles="auto", cleanup=False))
    assert wave.diagnostics.alignment == "dtw" and wave.diagnostics.steps["b"] == 0
    off = analogize(a, ap, clip("run_normal_001"), AnalogyConfig(cleanup=False))
    assert off.diagnostics.alignment == "dtw" and off.diagnostics.steps == {}


def test_cycles_keep_the_exact_checks(clip):
    """A : A :: B gives B; A' = A retimed by s gives B retimed by s (NOTES, exact checks)."""
    a, b = clip("walk_normal_001"), clip("walk-turn-left_normal_001")
    config = AnalogyConfig(cycles="auto", cleanup=False, retime=True)  # the retiming check needs §3.6 on
    same = analogize(a, a, b, config)
    assert same.diagnostics.alignment == "cycles" and same.motion.n_frames == b.n_frames
    assert np.abs(K.positions(same.motion) - K.positions(b)).max() < 1e-6 * K.body_height(b)
    assert np.abs(R.to_matrix(same.motion, same.layout) - R.to_matrix(b, same.layout)).max() < 1e-9
    for s in (0.6, 1.5):
        r = analogize(a, _retimed(a, s), b, config)
        assert abs(r.motion.n_frames / (s * b.n_frames) - 1.0) < 0.05, (s, r.motion.n_frames)


def test_a_120_fps_walk(cmu_clip):
    """CMU's start-walk-stop at 120 fps: one contact found twice 3 frames apart is one strike."""
    s = foot_strikes(cmu_clip)
    assert 6 <= s.n_steps <= 10 and np.all(np.diff(s.frames) >= 0.2 * 120)
    r = analogize(cmu_clip, cmu_clip, cmu_clip, AnalogyConfig(cycles="auto", cleanup=False))
    assert r.diagnostics.alignment == "cycles"
    assert np.abs(K.positions(r.motion) - K.positions(cmu_clip)).max() < 1e-9
