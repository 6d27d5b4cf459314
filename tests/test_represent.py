"""The DOF matrix (§3.1, NOTES 6–8, 15–16): exact round trips, root choice, heading invariance."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from engine import kinematics as K
from engine import quat
from engine import represent as R
from engine.motion import Motion, travelling_root


def _turn_and_shift(m: Motion, degrees: float, shift=(0.0, 0.0), spin: float = 0.0) -> Motion:
    """The clip rotated about +Y by ``degrees`` (plus ``spin`` degrees per frame) and moved
    horizontally, edited on the raw channels of the travelling root (not through represent)."""
    sk = m.skeleton
    root = travelling_root(sk, [m])
    psi = np.deg2rad(degrees + spin * np.arange(m.n_frames))
    turn = quat.from_yaw(psi)
    local = quat.from_matrix(K.local_rotations(m)[:, root])
    pos = K.local_translations(m)[:, root]
    ch = m.channels.copy()
    turned = quat.mul(turn, local, unit=True)
    ch[:, sk.rotation_columns[root]] = K.euler_channels(sk.rotation_orders[root], turned)[:, 0]
    new_pos = quat.apply(turn, pos) + np.array([shift[0], 0.0, shift[1]])
    ch[:, sk.position_columns[root]] = new_pos
    return Motion(sk, ch, m.frame_time, m.name)


@pytest.mark.parametrize("mode", ["local", "world"])
@pytest.mark.parametrize("label", ["walk_normal_001", "walk-turn-left_normal_001", "wave-right-hand_normal_001"])
def test_round_trip_is_exact(clip, label, mode):
    m = clip(label)
    layout = R.make_layout(m.skeleton, [m], root_mode=mode)
    x = R.to_matrix(m, layout)
    back = R.from_matrix(x, layout, template=m)
    assert np.abs(R.to_matrix(back, layout) - x).max() < 1e-9
    assert np.abs(K.positions(back) - K.positions(m)).max() < 1e-9 * K.body_height(m)


def test_round_trip_second_skeleton(cmu_clip):
    m = cmu_clip
    layout = R.make_layout(m.skeleton, [m])
    x = R.to_matrix(m, layout)
    back = R.from_matrix(x, layout, template=m)
    assert np.abs(R.to_matrix(back, layout) - x).max() < 1e-9
    assert np.abs(K.positions(back) - K.positions(m)).max() < 1e-9 * K.body_height(m)


def test_root_is_the_topmost_moving_joint(clip, cmu_clip):
    bandai = clip("walk_normal_001")
    assert bandai.skeleton.names[travelling_root(bandai.skeleton, [bandai])] == "Hips"
    assert travelling_root(cmu_clip.skeleton, [cmu_clip]) == 0
    layout = R.make_layout(bandai.skeleton, [bandai])
    assert layout.names[:6] == (
        "root.dheading", "root.tilt_x", "root.tilt_z", "root.height", "root.dx_local", "root.dz_local"
    )
    assert not any(n.startswith("joint_Root") for n in layout.names)


def test_direction_does_not_change_local_curves(clip):
    """A walk towards +Z and the same walk turned to face −X give the same curves (NOTES 7)."""
    m = clip("walk_normal_001")
    turned = _turn_and_shift(m, 90.0, shift=(300.0, -120.0))
    layout = R.make_layout(m.skeleton, [m])
    x, xt = R.to_matrix(m, layout), R.to_matrix(turned, layout)
    assert np.abs(x - xt).max() < 1e-9
    world = R.make_layout(m.skeleton, [m], root_mode="world")
    # the paper's world-frame deltas do change: that is why local is the default
    dx = world.column("root.dx")
    assert np.abs(R.to_matrix(m, world)[:, dx] - R.to_matrix(turned, world)[:, dx]).max() > 1.0


@pytest.mark.parametrize(("mode", "spin"), [("local", 2.0), ("world", 1.0)])
def test_turning_past_180_degrees_stays_continuous(clip, mode, spin):
    """Local mode: 273 frames × 2° ≈ 1.5 turns. World mode (an exp map of the whole root
    rotation) only up to a full turn: near 2π every axis maps to the identity, which is one
    reason the heading is split off in local mode."""
    m = _turn_and_shift(clip("walk_normal_001"), 0.0, spin=spin)
    layout = R.make_layout(m.skeleton, [m], root_mode=mode)
    x = R.to_matrix(m, layout)
    ang = layout.angular & ~layout.delta
    assert np.abs(np.diff(x[:, ang], axis=0)).max() < 1.0  # radians per frame; a wrap would be ~2π
    if mode == "local":
        assert np.allclose(x[1:, 0], x[1, 0], atol=0.1)  # the spin shows up as a steady dheading
        assert abs(x[1:, 0].sum() - np.deg2rad(spin * (m.n_frames - 1))) < 0.2
    back = R.from_matrix(x, layout, template=m)
    assert np.abs(K.positions(back) - K.positions(m)).max() < 1e-9 * K.body_height(m)


def test_continuous_rotvec_unwraps_past_pi():
    angles = np.linspace(0.0, 3.0 * np.pi, 200)
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    rot = Rotation.from_rotvec(angles[:, None] * axis)
    rv = quat.continuous_rotvec(rot.as_rotvec())
    assert np.abs(rv - angles[:, None] * axis).max() < 1e-9
    assert np.abs(np.diff(rot.as_rotvec(), axis=0)).max() > 3.0  # scipy's own wraps


def test_delta_dofs_integrate_back():
    x = np.random.default_rng(1).normal(size=(50, 3))
    delta = np.array([True, False, True])
    cum = R.integrate_deltas(x, delta)
    assert np.allclose(cum[:, 1], x[:, 1])
    assert cum[0, 0] == 0.0 and np.isclose(cum[-1, 0], x[1:, 0].sum())
    back = R.differentiate_deltas(cum, delta)
    assert np.allclose(back[1:], x[1:])
