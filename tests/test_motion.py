"""The operations on a Motion (engine/motion.py) on a real clip."""

from __future__ import annotations

import numpy as np
import pytest

from engine.kinematics import body_height, positions, vertical_extent
from engine.motion import GROUND, UP, travelling_root


def test_decimate_keeps_every_step_th_frame_at_the_lower_rate(cmu_clip):
    slow = cmu_clip.decimate(4)
    assert slow.n_frames == -(-cmu_clip.n_frames // 4)
    assert np.array_equal(slow.channels, cmu_clip.channels[::4])
    assert slow.frame_time == cmu_clip.frame_time * 4 and slow.name == cmu_clip.name
    assert slow.duration == pytest.approx(cmu_clip.duration, abs=4 * cmu_clip.frame_time)
    with pytest.raises(ValueError, match="step"):
        cmu_clip.decimate(0)


def test_with_channels_and_copy_are_new_clips(clip):
    m = clip("walk_normal_001")
    positions(m)
    fresh = m.copy()
    assert fresh is not m and not fresh.has_derived("world") and np.array_equal(fresh.channels, m.channels)
    half = m.with_channels(m.channels * 0.5, "half")
    assert half.name == "half" and half.frame_time == m.frame_time and half.skeleton is m.skeleton
    assert np.array_equal(half.channels, m.channels * 0.5)
    assert m.duration == m.n_frames * m.frame_time


def test_up_axis_and_body_sizes(clip):
    m = clip("walk_normal_001")  # Bandai: a still joint_Root at the origin above Hips
    assert UP == 1 and list(GROUND) == [0, 2]
    p = positions(m)
    assert body_height(m) == vertical_extent(p)
    root = travelling_root(m.skeleton, [m])
    assert m.skeleton.names[root] == "Hips"
    # from_root: Hips and what hangs below it, joints and End Sites, as measured by hand.
    sk = m.skeleton
    below = np.r_[np.arange(root, sk.n_joints), sk.n_joints + np.flatnonzero(sk.end_parents >= root)]
    assert body_height(m, from_root=True) == vertical_extent(p[:, below])
    assert 100.0 < body_height(m, from_root=True) <= body_height(m)
