"""The rotation helpers (engine/quat.py): against scipy's Rotation, and broadcasting."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from engine import quat

P = Rotation.random(60, random_state=3)
Q = Rotation.random(60, random_state=4)


def test_products_and_inverse_match_scipy():
    p, q = P.as_quat(), Q.as_quat()
    want = (P * Q).as_matrix()
    for unit in (False, True):
        assert np.abs(quat.to_matrix(quat.normalise(quat.mul(p, q, unit=unit))) - want).max() < 1e-12
    assert np.abs(quat.to_matrix(quat.inv(p)) - P.inv().as_matrix()).max() < 1e-15
    v = np.random.default_rng(0).normal(size=(60, 3))
    assert np.abs(quat.apply(p, v) - P.apply(v)).max() < 1e-12
    assert np.abs(quat.apply(p[7], v) - P[7].apply(v)).max() < 1e-12


def test_broadcasting_over_leading_axes():
    p = P.as_quat().reshape(6, 10, 4)
    q = Q.as_quat()[:10]  # (10, 4) against (6, 10, 4)
    for unit in (False, True):
        got = quat.mul(p, q, unit=unit)
        assert got.shape == (6, 10, 4)
        assert np.abs(quat.to_matrix(quat.normalise(got[2, 3])) - (P[23] * Q[3]).as_matrix()).max() < 1e-12
    assert quat.to_matrix(p).shape == (6, 10, 3, 3)
    assert quat.from_matrix(quat.to_matrix(p)).shape == (6, 10, 4)
    assert quat.to_rotvec(p).shape == quat.from_yaw(np.zeros((6, 10))).shape[:-1] + (3,)


def test_rotation_vectors_both_methods_are_principal_and_agree():
    q = P.as_quat()
    own, sp = quat.to_rotvec(q), quat.to_rotvec(q, method="scipy")
    assert np.abs(own - P.as_rotvec()).max() < 1e-12
    assert np.array_equal(sp, P.as_rotvec())
    assert np.linalg.norm(own, axis=-1).max() <= np.pi + 1e-12
    assert np.abs(quat.to_rotvec(quat.from_rotvec(own)) - own).max() < 1e-12
    assert np.abs(quat.exp_map(own) - P.as_matrix()).max() < 1e-12


def test_heading_split_recombines_and_leaves_no_turn_about_up():
    q = P.as_quat()
    psi, swing = quat.heading_split(q)
    assert np.abs(quat.to_matrix(quat.mul(quat.from_yaw(psi), swing)) - P.as_matrix()).max() < 1e-12
    assert np.abs(quat.heading(swing)).max() < 1e-12
    assert np.abs(quat.heading(quat.from_yaw(np.array([0.3, -2.0]))) - [0.3, -2.0]).max() < 1e-12


def test_mean_is_scipy_mean_per_trailing_index():
    q = np.stack([P.as_quat().reshape(30, 2, 4)[:, j] for j in range(2)], axis=1)  # (30, 2, 4)
    m = quat.mean(q)
    for j in range(2):
        want = Rotation.from_quat(q[:, j]).mean().as_matrix()
        assert np.abs(quat.to_matrix(m[j]) - want).max() < 1e-9


def test_continuous_rotvec_unwraps_a_turn_past_pi():
    angles = np.linspace(0.0, 3.0 * np.pi, 200)
    axis = np.array([0.0, 0.6, 0.8])
    principal = quat.to_rotvec(quat.from_rotvec(angles[:, None] * axis))
    assert np.abs(np.diff(principal, axis=0)).max() > 3.0
    assert np.abs(quat.continuous_rotvec(principal) - angles[:, None] * axis).max() < 1e-9


def test_axis_matrices_and_offsets_from_a_reference():
    angle = np.random.default_rng(1).uniform(-3.0, 3.0, size=(5, 3))  # (frames, axes X, Y, Z)
    m = quat.axis_matrices(np.array([0, 1, 2]), angle)
    want = Rotation.from_rotvec((angle[..., None] * np.eye(3)).reshape(-1, 3)).as_matrix().reshape(5, 3, 3, 3)
    assert np.abs(m - want).max() < 1e-12
    reference = P.as_quat()[:3]  # (joints, 4)
    offset = np.random.default_rng(2).uniform(-1.0, 1.0, size=(5, 3, 3))  # (frames, joints, 3), |r| < π
    rot = quat.to_matrix(quat.mul(reference, quat.from_rotvec(offset), unit=True))
    assert np.abs(quat.relative_rotvec(reference, rot) - offset).max() < 1e-12
