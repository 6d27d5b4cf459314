"""Quality metrics (engine/metrics.py), each checked against a value known by construction."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from test_represent import _turn_and_shift

from engine import kinematics as K
from engine.align import plain_dtw
from engine.contacts import Contacts, detect_contacts, estimate_ground, find_feet
from engine.metrics import (
    foot_sliding,
    gain,
    jerk,
    joint_limit_excursion,
    penetration,
    penetration_depths,
    pose_distance,
    score_points,
)
from engine.motion import Motion, travelling_root


def _still(m: Motion, frame: int = 0, n: int = 40) -> Motion:
    """One pose of a real clip held for n frames."""
    return Motion(m.skeleton, np.repeat(m.channels[frame : frame + 1], n, axis=0), m.frame_time, "still")


def _with(m: Motion, column: int, values: np.ndarray) -> Motion:
    ch = m.channels.copy()
    ch[:, column] = values
    return Motion(m.skeleton, ch, m.frame_time, m.name)


def test_pose_distance_is_zero_on_itself_and_counts_offsets(clip):
    b = clip("run_normal_001")
    assert pose_distance(b, b) == 0.0
    # Raise the body 3 cm: every joint below the root moves 3 cm (heights are not normalised).
    hips_y = b.skeleton.position_columns[1][1]
    up = _with(b, hips_y, b.channels[:, hips_y] + 3.0)
    assert pose_distance(up, b) == pytest.approx(3.0, abs=1e-9)
    assert gain(b, up, b) == 0.0
    assert gain(up, b, b) == np.inf


def _direct_dtw(x: np.ndarray, y: np.ndarray) -> float:
    """Textbook DTW with unit steps and no constraint, by a Python double loop."""
    n, m = len(x), len(y)
    d = ((x[:, None, :] - y[None, :, :]) ** 2).sum(-1)
    acc = np.full((n + 1, m + 1), np.inf)
    acc[0, 0] = 0.0
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            acc[i, j] = d[i - 1, j - 1] + min(acc[i - 1, j - 1], acc[i - 1, j], acc[i, j - 1])
    return float(acc[n, m])


@pytest.mark.parametrize("n,m", [(1, 1), (1, 7), (9, 2), (23, 61), (40, 40)])
def test_plain_dtw_matches_the_textbook_recursion(n, m):
    rng = np.random.default_rng(n * 100 + m)
    x, y = rng.normal(size=(n, 3)), rng.normal(size=(m, 3))
    px, py, cost = plain_dtw(x, y)
    assert cost == pytest.approx(_direct_dtw(x, y), rel=1e-12)
    # The path is a chain of unit steps from (0, 0) to the end, and its cells sum to the cost.
    assert (px[0], py[0], px[-1], py[-1]) == (0, 0, n - 1, m - 1)
    steps = {tuple(s) for s in np.diff(np.stack([px, py], 1), axis=0)}
    assert steps <= {(1, 0), (0, 1), (1, 1)}
    assert ((x[px] - y[py]) ** 2).sum() == pytest.approx(cost, rel=1e-12)


def test_plain_dtw_has_no_slope_limit():
    """A 3-frame clip against a 40-frame one (slope > 13): plain DTW aligns it."""
    x = np.array([[0.0], [5.0], [10.0]])
    y = np.concatenate([np.zeros(18), np.full(4, 5.0), np.full(18, 10.0)])[:, None]
    px, py, cost = plain_dtw(x, y)
    assert cost == 0.0 and len(px) == 40


def test_score_points_follow_the_definition(clip):
    """Joints from Hips down (no joint_Root, no End Sites), Hips over the origin, and the line
    from the right to the left upper leg along +X on every frame."""
    m = clip("walk-turn-left_normal_001")
    sk = m.skeleton
    root = travelling_root(sk, [m])
    assert sk.names[root] == "Hips"
    p = score_points(m, root)
    assert p.shape == (m.n_frames, sk.n_joints - root, 3)
    assert np.abs(p[:, 0, [0, 2]]).max() < 1e-9
    across = p[:, sk.index("UpperLeg_L") - root] - p[:, sk.index("UpperLeg_R") - root]
    assert np.abs(across[:, 2]).max() < 1e-9 and across[:, 0].min() > 0
    # Heights are kept: the Hips' own height is its world height.
    assert np.allclose(p[:, 0, 1], K.positions(m)[:, root, 1])


def test_pose_distance_ignores_place_and_heading_per_frame(clip):
    """A copy turned 70 degrees, spun 2 degrees more each frame and moved 3 m scores 0."""
    m = clip("walk_normal_001")
    moved = _turn_and_shift(m, 70.0, shift=(300.0, -120.0), spin=2.0)
    assert pose_distance(moved, m) == pytest.approx(0.0, abs=1e-9)
    assert pose_distance(m, clip("walk_elderly_001")) > 3.0


def test_foot_sliding_of_a_pose_dragged_at_constant_speed(clip):
    """A held pose whose root moves 2 cm per frame along X: every planted joint slides 2 cm a frame."""
    m = _still(clip("walk_normal_001"))
    x = m.skeleton.position_columns[1][0]
    dragged = _with(m, x, m.channels[0, x] + 2.0 * np.arange(m.n_frames))
    feet = find_feet(m.skeleton)
    mask = np.zeros((m.n_frames, feet.n_points), dtype=bool)
    mask[5:15, 0] = True  # one contact of 10 frames: 9 steps
    mask[20:40, 3] = True  # another of 20: 19 steps
    c = Contacts(feet=feet, ground=estimate_ground(m, feet), mask=mask)
    s = foot_sliding(dragged, c)
    assert s.frames == 9 + 19
    assert s.total == pytest.approx(2.0 * 28, rel=1e-9)
    assert s.per_frame == pytest.approx(2.0, rel=1e-9)
    assert foot_sliding(m, c).total == pytest.approx(0.0, abs=1e-9)


def test_foot_sliding_ignores_height(clip):
    """Sliding is along the ground: a foot moving only up and down does not slide."""
    m = _still(clip("walk_normal_001"))
    y = m.skeleton.position_columns[1][1]
    bob = _with(m, y, m.channels[0, y] + 3.0 * np.sin(np.arange(m.n_frames)))
    c = Contacts(feet=find_feet(m.skeleton), ground=estimate_ground(m, find_feet(m.skeleton)),
                 mask=np.ones((m.n_frames, 4), dtype=bool))
    assert foot_sliding(bob, c).total == pytest.approx(0.0, abs=1e-9)


def test_penetration_of_a_lowered_walk(clip):
    m = clip("walk_normal_001")
    feet = find_feet(m.skeleton)
    ground = estimate_ground(m, feet)
    y = m.skeleton.position_columns[1][1]
    low = _with(m, y, m.channels[:, y] - 3.0)
    base = penetration(m, ground, feet)
    assert 0.0 <= base < 0.05  # the 2nd percentile: the captured feet sit on it
    assert penetration(low, ground, feet) == pytest.approx(3.0 + base, abs=1e-6)
    depths = penetration_depths(low, ground, feet)
    planted = detect_contacts(m).mask
    assert np.median(depths[planted]) == pytest.approx(3.0, abs=0.15)  # planted: on the floor, within mm


def test_joint_limit_excursion_is_zero_inside_the_range_and_measures_a_bent_joint(clip):
    a, b = clip("walk_normal_001"), clip("walk_elderly_001")
    assert max(joint_limit_excursion(a, [a]).values()) == 0.0
    assert max(joint_limit_excursion(a, [a, b]).values()) == 0.0
    # Bend the left elbow 40 degrees further than it ever goes, on one frame.
    sk = a.skeleton
    j = sk.index("LowerArm_L")
    rot = Rotation.from_matrix(K.local_rotations(a)[:, j])
    widest = np.rad2deg(np.ptp(rot.as_rotvec(), axis=0).max())
    bent = rot[50] * Rotation.from_rotvec([0.0, 0.0, np.deg2rad(widest + 40.0)])
    ch = a.channels.copy()
    ch[50, sk.rotation_columns[j]] = bent.as_euler(sk.rotation_orders[j], degrees=True)
    out = joint_limit_excursion(Motion(sk, ch, a.frame_time, "bent"), [a])
    print(f"excursion of the bent elbow: {out['LowerArm_L']:.1f} deg (range {widest:.1f} deg wide)")
    assert out["LowerArm_L"] > 20.0
    assert all(v == 0.0 for k, v in out.items() if k != "LowerArm_L")


def test_jerk_of_a_spike(clip):
    """Constant velocity has no jerk; a 1 cm one-frame spike adds 8 cm / dt³ over the n - 3 windows."""
    m = _still(clip("walk_normal_001"))
    x, y = m.skeleton.position_columns[1][0], m.skeleton.position_columns[1][1]
    moving = _with(m, x, m.channels[0, x] + 4.0 * np.arange(m.n_frames))
    assert jerk(moving) == pytest.approx(0.0, abs=1e-3)
    spike = moving.channels[:, y].copy()
    spike[20] += 1.0
    spiky = _with(moving, y, spike)
    expected = 8.0 / ((m.n_frames - 3) * m.frame_time**3)
    assert jerk(spiky) == pytest.approx(expected, rel=1e-6)


def test_jerk_sees_capture_jitter(clip):
    """Real walk vs the same walk with 0.5 cm of noise on the root height: jitter shows."""
    m = clip("walk_normal_001")
    y = m.skeleton.position_columns[1][1]
    noisy = _with(m, y, m.channels[:, y] + np.random.default_rng(0).normal(0, 0.5, m.n_frames))
    print(f"jerk: captured {jerk(m):.0f}, jittered {jerk(noisy):.0f} cm/s^3")
    assert jerk(noisy) > 2.0 * jerk(m)


