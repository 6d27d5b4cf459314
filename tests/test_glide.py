"""The cleanup's root glide (engine/glide.py): the path follows the planted feet before they are pinned."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from engine.analogy import analogize
from engine.config import AnalogyConfig
from engine.contacts import detect_contacts, find_feet
from engine.errors import ConfigError
from engine.glide import glide_offsets, glide_root
from engine.metrics import foot_sliding, gain


def test_a_single_planted_foot_stands_still_and_the_rest_keeps_its_offset():
    n = 10
    pos = np.zeros((n, 2, 3))
    pos[:, 0, 0] = 2.0 * np.arange(n)  # planted on frames 2..6 yet moving 2 units a frame along X
    pos[:, 1, 2] = 1.0 * np.arange(n)  # never planted
    pos[:, :, 1] = 5.0
    mask = np.zeros((n, 2), dtype=bool)
    mask[2:7, 0] = True
    off = glide_offsets(pos, mask)
    moved = pos + off[:, None]
    assert np.allclose(np.diff(moved[2:7, 0], axis=0), 0.0)  # held still inside the contact
    assert np.allclose(off[:3], 0.0)  # nothing changes before it
    assert np.allclose(off[6:], [-8.0, 0.0, 0.0])  # after it the root keeps the 4 steps it lost
    assert np.allclose(off[:, 1], 0.0)  # heights untouched
    half = glide_offsets(pos, mask, share=0.5)
    assert np.allclose(half, 0.5 * off)


def test_glide_moves_only_the_roots_ground_channels_and_stills_the_planted_feet(clip):
    # On B's timeline, so that B's contacts are B''s.
    r = analogize(clip("walk_normal_001"), clip("walk_elderly_001"), clip("walk-turn-left_normal_001"),
                  AnalogyConfig(cleanup=False, retime=False))
    bp = r.motion
    feet = find_feet(bp.skeleton)
    contacts = detect_contacts(clip("walk-turn-left_normal_001"), feet)
    glided, off = glide_root(bp, contacts)
    changed = np.flatnonzero(np.any(glided.channels != bp.channels, axis=0))
    assert changed.size == 2  # the travelling root's X and Z position channels
    assert np.abs(off[:, 1]).max() == 0.0 and np.abs(off).max() > 1.0
    before, after = foot_sliding(bp, contacts).per_frame, foot_sliding(glided, contacts).per_frame
    assert after < 0.5 * before


def test_cleanup_with_glide_keeps_the_turning_walks_pose_gain(clip):
    """walk_normal -> walk_masculine onto a turning walk: pinning the feet where the transferred
    path slid them bends the legs and costs gain; the glide keeps the gain at the uncleaned
    level and slides no more (bench/RESULTS.md, "Cleanup that keeps the poses")."""
    a, ap = clip("walk_normal_001"), clip("walk_masculine_001")
    b, truth = clip("walk-turn-left_normal_001"), clip("walk-turn-left_masculine_001")
    raw = analogize(a, ap, b, AnalogyConfig(cleanup=False))
    pin = analogize(a, ap, b, AnalogyConfig(cleanup_glide=0.0, cleanup_root_height=True))
    glide = analogize(a, ap, b, AnalogyConfig(cleanup_glide=1.0, cleanup_root_height=False))
    g_raw, g_pin, g_glide = (gain(b, x.motion, truth) for x in (raw, pin, glide))
    assert g_glide > g_pin + 0.02
    assert g_glide > g_raw - 0.02
    assert glide.diagnostics.foot_slide_after <= pin.diagnostics.foot_slide_after + 0.02
    assert glide.diagnostics.foot_slide_after < 0.1 * raw.diagnostics.foot_slide_before
    assert glide.diagnostics.cleanup_max_root_shift == 0.0
    assert glide.diagnostics.cleanup_max_joint_change < pin.diagnostics.cleanup_max_joint_change


def test_a_kept_path_does_not_glide(clip):
    """An in-place target keeps B's path, which B's legs agree with: no glide. With root "auto"
    the path is kept as far as the walk examples are not trusted on a wave, which is all but
    wholly; the glide takes the same share."""
    a, ap, b = clip("walk_normal_001"), clip("walk_elderly_001"), clip("wave-right-hand_normal_001")
    for config in (AnalogyConfig(root="keep"), AnalogyConfig()):
        on = analogize(a, ap, b, replace(config, cleanup_glide=1.0))
        off = analogize(a, ap, b, replace(config, cleanup_glide=0.0))
        if config.root == "keep":
            assert on.diagnostics.root == "keep"
            assert np.array_equal(on.motion.channels, off.motion.channels)
        else:
            assert on.diagnostics.root == "trust" and on.diagnostics.trust["path"] < 0.01
            assert np.abs(on.motion.channels - off.motion.channels).max() < 0.05  # cm, degrees


@pytest.mark.parametrize("bad", [-0.1, 1.5, float("nan"), "1", True])
def test_glide_share_is_checked(bad):
    with pytest.raises(ConfigError, match="cleanup_glide must be a finite number in"):
        AnalogyConfig(cleanup_glide=bad)


def test_root_height_switch_is_checked():
    with pytest.raises(ConfigError, match="cleanup_root_height must be true or false"):
        AnalogyConfig(cleanup_root_height="no")
