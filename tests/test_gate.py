"""Per-joint share of the examples' change by how alike B and A move each joint (engine/gate.py)."""

from __future__ import annotations

import numpy as np
import pytest

from engine.analogy import analogize
from engine.config import AnalogyConfig
from engine.errors import ConfigError
from engine.gate import mismatch, shares
from engine.represent import make_layout, to_matrix


def _matrices(*motions):
    layout = make_layout(motions[0].skeleton, list(motions), reference_motions=[motions[0]])
    return layout, [to_matrix(m, layout) for m in motions]


def test_standing_legs_and_an_idle_arm_take_less_of_a_walks_change_than_the_trunk(clip):
    """Waving with the right hand: the legs stand and the left arm hangs where the walk strides
    and swings them (spread far from the walk's); the spine, neck and head move about as in the
    walk, so they keep most of the change."""
    walk, wave = clip("walk_normal_001"), clip("wave-right-hand_normal_001")
    layout, (xa, xb) = _matrices(walk, wave)
    k = shares([xa], xb, layout, 2.0)
    joint = {n.rsplit(".", 1)[0]: k[i] for i, n in enumerate(layout.names)}
    trunk = min(joint[j] for j in ("Spine", "Neck", "Head"))
    assert trunk > 0.9
    for j in ("UpperLeg_L", "LowerLeg_L", "UpperLeg_R", "LowerLeg_R", "UpperArm_L", "LowerArm_L"):
        assert joint[j] < 0.6, j
    assert np.all((k > 0.0) & (k <= 1.0))
    col = {n: i for i, n in enumerate(layout.names)}
    # Every DOF of one joint shares the joint's value.
    assert k[col["LowerArm_R.rx"]] == k[col["LowerArm_R.ry"]] == k[col["LowerArm_R.rz"]]


def test_b_moving_as_a_does_takes_all_of_the_change(clip):
    walk = clip("walk_normal_001")
    layout, (xa, xb) = _matrices(walk, walk)
    assert np.array_equal(mismatch([xa], xb, layout), np.zeros(layout.n_dofs))
    assert np.array_equal(shares([xa], xb, layout, 1.0), np.ones(layout.n_dofs))


def test_gate_leaves_a_walk_onto_itself_as_without_it_and_moves_a_wave_less(clip):
    a, ap = clip("walk_normal_001"), clip("walk_elderly_001")
    same = [analogize(a, ap, a, AnalogyConfig(cleanup=False, gate=g)).motion.channels for g in (None, 2.0)]
    assert np.allclose(same[0], same[1], atol=1e-9)
    b = clip("wave-right-hand_normal_001")
    change = [
        np.abs(analogize(a, ap, b, AnalogyConfig(cleanup=False, gate=g)).motion.channels - b.channels).mean()
        for g in (None, 2.0)
    ]
    assert change[1] < 0.9 * change[0]


@pytest.mark.parametrize("bad", [0.0, -1.0, 1e4, float("inf"), "2", True])
def test_gate_is_checked(bad):
    with pytest.raises(ConfigError, match="gate must be a finite number in"):
        AnalogyConfig(gate=bad)
