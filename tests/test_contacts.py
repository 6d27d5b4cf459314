"""Foot contacts (engine/contacts.py) on real captures: Bandai at 30 fps in cm, CMU at 120 fps."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import SHARED

from engine import kinematics as K
from engine.bvh import read_bvh
from engine.contacts import (
    Contacts,
    FootError,
    _hysteresis,
    detect_contacts,
    estimate_ground,
    find_feet,
    retime_contacts,
)
from engine.motion import Motion

WALKS_AND_RUNS = [
    "walk_normal_001",
    "walk_normal_002",
    "walk_elderly_001",
    "walk_masculine_001",
    "walk_exhausted_001",
    "walk-turn-left_normal_001",
    "run_normal_001",
    "run_elderly_001",
    "run_feminine_001",
    "run_youthful_001",
]


def _gait(motion: Motion) -> tuple[list[str], np.ndarray]:
    """Sides of the foot contacts in order, and the times between their starts (s); contacts cut
    by the clip's first or last frame are left out (their true start is unknown)."""
    c = detect_contacts(motion)
    inner = [(leg, s) for leg, s, e in c.leg_intervals() if s > 0 and e < motion.n_frames]
    sides = [c.feet.sides[leg] for leg, _ in inner]
    return sides, np.diff([s for _, s in inner]) * motion.frame_time


def _assert_alternating_rhythm(motion: Motion) -> None:
    sides, steps = _gait(motion)
    print(f"{motion.name}: {''.join(sides)}, steps {np.round(steps, 2)} s")
    assert len(sides) >= 3, sides
    alternate = all(x != y for x, y in zip(sides[:-1], sides[1:], strict=True))
    assert alternate, f"contacts do not alternate: {''.join(sides)}"
    # One contact per step, at a steady beat: human steps take ~0.25-0.8 s.
    assert 0.2 < np.median(steps) < 0.9
    assert steps.std() < 0.3 * steps.mean()


def test_feet_are_found_by_name(clip, cmu_clip):
    b = clip("walk_normal_001")
    feet = find_feet(b.skeleton)
    assert feet.names(b.skeleton) == ["Foot_L", "Toes_L", "Foot_R", "Toes_R"]
    assert feet.sides == ("L", "R") and feet.part == ("ankle", "toe", "ankle", "toe")
    c = find_feet(cmu_clip.skeleton)
    assert c.names(cmu_clip.skeleton) == ["LeftAnkle", "LeftToe", "RightAnkle", "RightToe"]
    assert [cmu_clip.skeleton.names[cmu_clip.skeleton.parents[cmu_clip.skeleton.parents[a]]] for a in c.ankles] == [
        "LeftHip",
        "RightHip",
    ]


def test_feet_can_be_named_explicitly(clip):
    sk = clip("walk_normal_001").skeleton
    feet = find_feet(sk, [("Foot_R",), ("Foot_L", "Toes_L")])
    assert feet.names(sk) == ["Foot_R", "Foot_L", "Toes_L"]
    assert feet.sides == ("R", "L") and list(feet.toes) == [-1, sk.index("Toes_L")]
    with pytest.raises(FootError, match="no joint named 'Heel_L'"):
        find_feet(sk, [("Heel_L", "Toes_L")])
    with pytest.raises(FootError, match="not a child"):
        find_feet(sk, [("Foot_L", "Toes_R")])


def test_contacts_alternate_on_real_walks_and_runs(clip):
    for label in WALKS_AND_RUNS:
        _assert_alternating_rhythm(clip(label))


def test_contacts_alternate_on_the_whole_developer_set():
    folder = SHARED / "bandai_namco_dataset2"
    files = sorted(folder.glob("*_walk_*.bvh")) + sorted(folder.glob("*_run_*.bvh")) if folder.is_dir() else []
    if not files:
        pytest.skip(f"{folder} is not present")
    for path in files:
        _assert_alternating_rhythm(read_bvh(path))


def test_running_contacts_are_short_and_walking_ones_long(clip):
    """Stance lasts ~0.5 s in these walks and ~0.1 s in these runs: the thresholds catch both."""
    for label, lo, hi in (("walk_normal_001", 0.3, 0.8), ("run_normal_001", 0.05, 0.25)):
        m = clip(label)
        c = detect_contacts(m)
        lengths = [(e - s) * m.frame_time for _, s, e in c.leg_intervals() if s > 0 and e < m.n_frames]
        print(label, np.round(lengths, 2))
        assert lo < np.median(lengths) < hi


def test_thresholds_do_not_depend_on_the_frame_rate(cmu_clip):
    """The 120 fps CMU clip and the same clip at 30 fps find the same contacts."""
    fast = cmu_clip
    slow = fast.decimate(4)  # 30 fps
    c_fast, c_slow = detect_contacts(fast), detect_contacts(slow)
    assert c_fast.n_contacts >= 8 and c_fast.mask.any(axis=0).all()
    agree = (c_fast.mask[::4] == c_slow.mask).mean()
    print(f"120 vs 30 fps agreement {agree:.3f}; contacts {c_fast.n_contacts} vs {c_slow.n_contacts}")
    assert agree > 0.95


def test_cmu_walk_contacts_alternate_while_walking(cmu_clip):
    """131_01 is "start, walk, stop": between standing still at both ends the feet take turns."""
    c = detect_contacts(cmu_clip)
    legs = c.leg_intervals()
    walking = [c.feet.sides[leg] for leg, s, e in legs if 0 < s and e < cmu_clip.n_frames]
    assert len(walking) >= 6
    changes = sum(a != b for a, b in zip(walking[:-1], walking[1:], strict=True))
    assert changes >= 0.6 * (len(walking) - 1), walking


def test_floor_is_estimated_not_assumed(clip):
    """The same walk 50 cm higher: the floor (rest heights) rises with it, contacts do not change."""
    m = clip("walk_normal_001")
    ch = m.channels.copy()
    ch[:, m.skeleton.position_columns[1][1]] += 50.0  # Hips Yposition
    up = Motion(m.skeleton, ch, m.frame_time, "raised")
    g, g_up = estimate_ground(m, find_feet(m.skeleton)), estimate_ground(up, find_feet(m.skeleton))
    np.testing.assert_allclose(g_up.rest, g.rest + 50.0, atol=1e-9)
    assert abs(g.rest[0] - 11.74) < 0.05 and abs(g.rest[1] - 4.25) < 0.05  # Bandai ankle and toe joints
    np.testing.assert_array_equal(detect_contacts(up).mask, detect_contacts(m).mask)


def test_planted_joints_are_slow_and_low(clip):
    m = clip("walk_normal_001")
    c = detect_contacts(m)
    p = K.positions(m)[:, c.feet.joints]
    speed = np.linalg.norm(np.gradient(p, axis=0), axis=-1) / m.frame_time / c.ground.scale
    height = p[..., 1] - c.ground.rest
    assert speed[c.mask].max() < 0.2 + 1e-9 and np.median(speed[~c.mask]) > 0.5
    assert height[c.mask].max() < 0.03 * c.ground.scale


def test_hysteresis_keeps_runs_that_touch_the_strict_threshold():
    strict = np.array([0, 0, 1, 0, 0, 0, 0, 0, 0, 1, 0], dtype=bool)[:, None]
    loose = np.array([0, 1, 1, 1, 0, 1, 1, 0, 1, 1, 0], dtype=bool)[:, None]
    out = _hysteresis(strict, loose, min_len=2)[:, 0].astype(int).tolist()
    assert out == [0, 1, 1, 1, 0, 0, 0, 0, 1, 1, 0]  # frames 5-6 never go under the strict threshold
    assert _hysteresis(strict, loose, min_len=3)[:, 0].astype(int).tolist() == [0, 1, 1, 1, 0, 0, 0, 0, 0, 0, 0]


def test_contacts_are_carried_through_a_retiming(clip):
    m = clip("run_normal_001")
    c = detect_contacts(m)
    half = retime_contacts(c, np.linspace(0, m.n_frames - 1, 2 * m.n_frames))
    assert isinstance(half, Contacts) and half.mask.shape == (2 * m.n_frames, 4)
    assert abs(half.mask.sum() - 2 * c.mask.sum()) <= 2 * c.n_contacts
    assert half.n_contacts == c.n_contacts

