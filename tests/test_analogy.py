"""NOTES.md's exact checks on the whole pipeline, on real Bandai clips."""

from __future__ import annotations

import numpy as np
import pytest
from test_represent import _turn_and_shift

from engine import kinematics as K
from engine import quat
from engine import represent as R
from engine.analogy import analogize
from engine.config import AnalogyConfig
from engine.errors import AnalogyError
from engine.metrics import pose_distance
from engine.model import Weights
from engine.motion import travelling_root
from engine.warp import resample


@pytest.mark.parametrize("w", [Weights(0.5, 0.5, 0.0), Weights(8.0, 8.0, 0.1), Weights(50.0, 2.0, 5.0)])
def test_identity_pair_returns_b(clip, w):
    """A : A :: B gives B, for any weights (before footskate cleanup, which B's own contacts
    would move by a fraction of a degree)."""
    a, b = clip("walk_normal_001"), clip("run_normal_001")
    r = analogize(a, a, b, AnalogyConfig(weights=w, cleanup=False))
    assert r.motion.n_frames == b.n_frames
    assert np.abs(R.to_matrix(r.motion, r.layout) - R.to_matrix(b, r.layout)).max() < 1e-9
    assert np.abs(K.positions(r.motion) - K.positions(b)).max() < 1e-9 * K.body_height(b)


def test_pair_reproduces_a_prime_as_weights_vanish(clip):
    """A : A' :: A gives A' up to the smoothing; the error shrinks with the weights (the fit's
    property, so without the footskate cleanup, which changes the legs after it)."""
    a, ap = clip("walk_normal_001"), clip("walk_masculine_001")
    errors = []
    for w in (Weights(32.0, 32.0, 1.0), Weights(2.0, 2.0, 0.1), Weights(0.01, 0.01, 0.0)):
        cfg = AnalogyConfig(weights=w, shrink=0.0, retime=True, cleanup=False)  # the paper's model
        errors.append(pose_distance(analogize(a, ap, a, cfg).motion, ap))
    print("d(B', A') cm as weights shrink:", [round(e, 3) for e in errors])
    assert errors[0] > errors[1] > errors[2]
    # Measured: 0.68 cm against d(A, A') = 6.25 cm. What is left is the retiming's resampling
    # of A' onto the aligned timeline, not the fit.
    assert errors[2] < 0.12 * pose_distance(a, ap)


def _retimed(m, s: float):
    """The clip played s times as long (no pose change), by resampling its DOF matrix."""
    layout = R.make_layout(m.skeleton, [m])
    x = R.to_matrix(m, layout)
    times = np.linspace(0, m.n_frames - 1, int(round(s * (m.n_frames - 1))) + 1)
    return R.from_matrix(resample(x, times, layout.delta), layout, template=m)


@pytest.mark.parametrize("s", [0.6, 1.5])
def test_retimed_example_retimes_b(clip, s):
    a, b = clip("walk_normal_001"), clip("walk-turn-left_normal_001")
    # Without cleanup: B' travels ~10% short of B's path here, so cleanup rightly re-poses the
    # legs to stop the feet sliding, and B' would no longer be B's poses retimed.
    r = analogize(a, _retimed(a, s), b, AnalogyConfig(retime=True, cleanup=False))
    assert abs(r.motion.n_frames / (s * b.n_frames) - 1.0) < 0.05
    # B's poses, played at the new rate: compare with B retimed the same way
    d = pose_distance(r.motion, _retimed(b, r.motion.n_frames / b.n_frames))
    print(f"s={s}: len(B')={r.motion.n_frames}, s*len(B)={s * b.n_frames:.1f}, pose distance {d:.3f} cm")
    assert d < 1.0


@pytest.mark.parametrize("cleanup, tolerance", [(False, 1e-6), (True, 1e-3)])
def test_turning_and_moving_b_turns_and_moves_b_prime(clip, cleanup, tolerance):
    """Exactly, up to rounding, without the cleanup; with it, to a thousandth of the body's
    height: its foot contacts are thresholded decisions on heights and speeds, and rounding
    noise of the turned input can move a contact's edge by a frame (seen: 0.08 cm on five
    frames of one foot, with numpy 2.4 and scipy 1.17)."""
    a, ap, b = clip("walk_normal_001"), clip("walk_elderly_001"), clip("run_normal_001")
    config = AnalogyConfig(cleanup=cleanup)
    base = analogize(a, ap, b, config).motion
    moved = analogize(a, ap, _turn_and_shift(b, 120.0, shift=(250.0, -80.0)), config).motion
    root = travelling_root(b.skeleton, [b])  # the still joint_Root above it is not moved
    p, q = K.positions(base)[:, root:], K.positions(moved)[:, root:]
    # Expected: the same rigid motion about +Y through the world origin, then the shift.
    expected = quat.from_yaw(np.full(p.shape[0], np.deg2rad(120.0)))
    rotated = np.stack([quat.apply(expected, p[:, k]) for k in range(p.shape[1])], axis=1)
    rotated[..., [0, 2]] += [250.0, -80.0]
    assert np.abs(rotated - q).max() < tolerance * K.body_height(b)


def test_keep_root_keeps_b_path_shape(clip):
    a, ap, b = clip("walk_normal_001"), clip("walk_elderly_001"), clip("walk-turn-left_normal_001")
    kept = analogize(a, ap, b, AnalogyConfig(root="keep")).motion
    moved = analogize(a, ap, b).motion
    root = travelling_root(b.skeleton, [b])

    def end_point(m):
        p = K.positions(m)[:, root]
        return p[-1, [0, 2]] - p[0, [0, 2]]

    assert np.linalg.norm(end_point(kept) - end_point(b)) < 0.02 * np.linalg.norm(end_point(b))
    assert np.linalg.norm(end_point(moved) - end_point(b)) > 0.05 * np.linalg.norm(end_point(b))


def test_several_pairs_are_fitted_together(clip):
    a1, a2 = clip("walk_normal_001"), clip("walk_normal_002")
    ap = clip("walk_elderly_001")
    b = clip("run_normal_001")
    one = analogize(a1, ap, b)
    two = analogize([a1, a2], [ap, ap], b, AnalogyConfig(retime=True))
    assert set(two.diagnostics.alignment_costs) == {"A0->B", "A'0->A0", "A1->B", "A'1->A1"}
    assert not np.allclose(one.model.b, two.model.b)
    assert two.motion.n_frames > b.n_frames  # elderly is slower: B' is longer


def test_single_channel_alignment_and_ranges(clip):
    a, ap, b = clip("walk_normal_001"), clip("walk_elderly_001"), clip("run_normal_001")
    r = analogize(a, ap, b, AnalogyConfig(align="Hips.Xrotation", retime=True), range_a=(10, 200), range_b=(5, 60))
    assert r.diagnostics.frames == {"a": [190], "a_prime": [414], "b": 55}
    assert r.motion.n_frames > 55
    with pytest.raises(AnalogyError, match="Hips.Nope"):
        analogize(a, ap, b, AnalogyConfig(align="Hips.Nope"))
    with pytest.raises(AnalogyError, match="outside its 68 frames"):
        analogize(a, ap, b, range_b=(0, 500))


def test_lengths_beyond_the_slope_limit_widen_it_and_say_so(clip):
    a, b = clip("walk_elderly_001"), clip("run_normal_001")  # 414 vs 68 frames: 6×
    r = analogize(a, a, b)
    assert r.diagnostics.widened == ["A0->B"]
    assert r.diagnostics.slopes["A0->B"] >= 7


def test_mismatched_skeletons_are_refused(clip, cmu_clip):
    with pytest.raises(AnalogyError, match="skeletons do not match"):
        analogize(clip("walk_normal_001"), cmu_clip, clip("run_normal_001"))


def test_diagnostics_report_every_stage(clip):
    r = analogize(clip("walk_normal_001"), clip("walk_elderly_001"), clip("run_normal_001"))
    d = r.diagnostics
    assert set(d.stage_ms) == {"represent", "align_warp", "fit_transform", "retime", "cleanup"}
    assert all(v > 0 for v in d.stage_ms.values())
    assert d.length_ratio == r.motion.n_frames / 68
    assert 0 < d.fit_residual < 1
    assert d.to_dict()["frames"]["b"] == 68
