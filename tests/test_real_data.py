"""Real quadruples with captured truth: B' must come closer to the truth than B.

Score: engine.metrics.pose_distance, exactly NOTES.md "How a result is scored" (joints from the
travelling root down, heading from the upper legs, plain DTW, mean per-joint distance in cm).
The constant-offset baseline (a = 1, b constant) is printed beside the full model: it is what the full model must beat.
"""

from __future__ import annotations

import pytest
from quadruples import QUADRUPLES

from engine.analogy import analogize
from engine.config import AnalogyConfig
from engine.metrics import gain, pose_distance
from engine.model import Weights

# Quadruples on which the default model must beat B (see bench/RESULTS.md for all of them).
MUST_GAIN = [q for q in QUADRUPLES if q[2] in {"run_normal_001", "run_active_001", "run_youthful_001"} and (
    q[2] != "run_normal_001" or q[1] == "walk_elderly_001"
)]


@pytest.mark.parametrize("quad", MUST_GAIN, ids=lambda q: f"{q[2]}->{q[1].split('_')[1]}")
def test_b_prime_is_closer_to_the_captured_truth(clip, quad):
    a, ap, b, truth = (clip(x) for x in quad)
    d_b = pose_distance(b, truth)
    d_full = pose_distance(analogize(a, ap, b).motion, truth)
    d_offset = pose_distance(analogize(a, ap, b, AnalogyConfig(model="offset")).motion, truth)
    print(
        f"\n{quad[2]} with {quad[0]} -> {quad[1]}: d(B,T)={d_b:.2f} cm, d(B',T)={d_full:.2f} cm, "
        f"gain {d_b / d_full:.3f} (offset baseline gain {d_b / d_offset:.3f})"
    )
    assert d_b / d_full > 1.05
    assert d_full < d_offset


def test_neutral_takes_change_little(clip):
    """SOURCES.md #9: two neutral takes as the example: B' stays near B."""
    b = clip("run_normal_001")
    out = analogize(clip("walk_normal_001"), clip("walk_normal_002"), b).motion
    styled = analogize(clip("walk_normal_001"), clip("walk_elderly_001"), b).motion
    print(f"\nneutral takes: d(B',B)={pose_distance(out, b):.2f} cm; elderly: {pose_distance(styled, b):.2f} cm")
    assert pose_distance(out, b) < 0.6 * pose_distance(styled, b)


# Two gains known from an independent implementation of the definition, with the settings mana
# had then (w_a = w_b = 8, mu = 0.1, no shrink, root transfer, retiming on, no cleanup); pinned here so that they do not
# move with later defaults.
KNOWN = [
    (("raise-up-right-hand_normal_001", "raise-up-left-hand_normal_001",
      "raise-up-right-hand_elderly_001", "raise-up-left-hand_elderly_001"), 0.81),
    (("walk_active_001", "walk_elderly_001", "run_active_001", "run_elderly_001"), 1.76),
]


@pytest.mark.parametrize("quad,expected", KNOWN, ids=["raise-right-elderly->left", "run-active->elderly"])
def test_gain_reproduces_the_definition(clip, quad, expected):
    a, ap, b, truth = (clip(x) for x in quad)
    config = AnalogyConfig(
        weights=Weights(w_a=8.0, w_b=8.0, mu=0.1), shrink=0.0, root="transfer", retime=True, cleanup=False,
        model="full", relevance="equal",
    )
    g = gain(b, analogize(a, ap, b, config).motion, truth)
    print(f"\n{quad[2]} -> {quad[3]}: gain {g:.3f} (definition: {expected})")
    assert g == pytest.approx(expected, abs=0.015)
