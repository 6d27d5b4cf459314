"""Footskate cleanup (§3.7, engine/footskate.py) on real B' clips made from data_samples/ quadruples,
on captured clips, and on a synthetic drag."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from quadruples import QUADRUPLES

from engine import kinematics as K
from engine.analogy import analogize
from engine.config import AnalogyConfig
from engine.contacts import Contacts, detect_contacts, estimate_ground, find_feet, retime_contacts
from engine.footskate import CleanupParams, cleanup
from engine.metrics import foot_sliding, jerk, penetration, penetration_depths
from engine.motion import Motion

# The walk and run quadruples (the wave and hand-raise ones have no steps).
GAIT = [q for q in QUADRUPLES if q[2].split("_")[0] in {"run", "walk", "walk-turn-left"}]
ROOT = Path(__file__).resolve().parents[1]


def _leg_joints(feet, skeleton) -> set[int]:
    out = set()
    for a in feet.ankles:
        k = skeleton.parents[a]
        out |= {int(a), int(k), int(skeleton.parents[k])}
    return out


# A B' that slides: a walk's path and timing carried onto a run in full (the defaults trust a
# walk little on a run, and keep the run's own path, which its legs agree with).
SLIDING = AnalogyConfig(root="transfer", relevance="equal")
# A B' that outruns its legs: the same without §3.6 and half-way to the offset.
OUTRUNS = AnalogyConfig(root="transfer", relevance="equal", retime=False, shrink=0.5)


@pytest.fixture(scope="module")
def cleaned(clip):
    """label -> (B' without cleanup, B's contacts on B''s timeline, the cleanup of B')."""
    out = {}
    for quad in GAIT:
        a, ap, b = (clip(x) for x in quad[:3])
        # The paper's pipeline (full model, path transferred, retimed): B' clips that slide.
        r = analogize(a, ap, b, replace(SLIDING, cleanup=False))
        feet = find_feet(b.skeleton)
        contacts = retime_contacts(detect_contacts(b, feet, estimate_ground(b, feet)), r.retiming.b_of_b_prime)
        out[f"{quad[2]}->{quad[1].split('_')[1]}"] = (r.motion, contacts, cleanup(r.motion, contacts))
    return out


def test_sliding_falls_to_under_30_percent(cleaned):
    for label, (bp, contacts, result) in cleaned.items():
        before, after = foot_sliding(bp, contacts), foot_sliding(result.motion, contacts)
        print(
            f"{label}: {contacts.n_contacts} contacts, slide {before.per_frame:.2f} -> {after.per_frame:.3f} "
            f"cm/contact frame, total {before.total:.1f} -> {after.total:.1f} cm; "
            f"largest joint change {result.max_joint_change:.1f} deg, root shift {result.max_root_shift:.2f} cm"
        )
        assert contacts.n_contacts >= 4
        assert before.total > 20.0  # these B' clips do slide
        assert after.total <= 0.3 * before.total


def test_no_contact_slides_more_after(cleaned):
    """Not only in total: no single contact of any foot joint slides more than before."""
    for label, (bp, contacts, result) in cleaned.items():
        p0 = K.positions(bp)[:, contacts.feet.joints][..., [0, 2]]
        p1 = K.positions(result.motion)[:, contacts.feet.joints][..., [0, 2]]
        for p, s, e in contacts.intervals():
            d0 = np.linalg.norm(np.diff(p0[s:e, p], axis=0), axis=-1).sum()
            d1 = np.linalg.norm(np.diff(p1[s:e, p], axis=0), axis=-1).sum()
            assert d1 <= d0 + 0.05, f"{label}: contact {p} {s}:{e} slid {d0:.2f} -> {d1:.2f} cm"


def test_no_new_ground_penetration(cleaned):
    for label, (bp, contacts, result) in cleaned.items():
        feet, ground = contacts.feet, contacts.ground
        new = penetration_depths(result.motion, ground, feet) - penetration_depths(bp, ground, feet)
        deep = penetration(bp, ground, feet), penetration(result.motion, ground, feet)
        print(f"{label}: deepest {deep[0]:.2f} -> {deep[1]:.2f} cm")
        assert new.max() <= 1.0
        assert penetration(result.motion, ground, feet) <= penetration(bp, ground, feet) + 1e-9


def test_only_the_legs_and_the_root_height_change(cleaned):
    """Joints above the hips keep every channel bit for bit; the root keeps its ground path."""
    for bp, contacts, result in cleaned.values():
        sk = bp.skeleton
        legs = _leg_joints(contacts.feet, sk)
        root_cols = sk.position_columns[1]  # Hips
        for j in range(sk.n_joints):
            cols = np.arange(sk.channel_start[j], sk.channel_start[j + 1])
            if j in legs:
                cols = cols[~np.isin(cols, sk.rotation_columns[j])]  # their positions stay
            if j == 1:
                cols = cols[cols != root_cols[1]]  # the height may change
            np.testing.assert_array_equal(result.motion.channels[:, cols], bp.channels[:, cols], err_msg=sk.names[j])
        assert np.abs(result.motion.channels[:, root_cols[1]] - bp.channels[:, root_cols[1]]).max() == pytest.approx(
            result.max_root_shift
        )


def test_jerk_does_not_grow_by_more_than_20_percent(cleaned):
    for label, (bp, _, result) in cleaned.items():
        print(f"{label}: jerk {jerk(bp):.0f} -> {jerk(result.motion):.0f} cm/s^3")
        assert jerk(result.motion) <= 1.2 * jerk(bp)


def test_bone_lengths_are_the_skeletons(cleaned):
    for bp, _, result in cleaned.values():
        sk = bp.skeleton
        p = K.world_transforms(result.motion)[1]
        # Below the travelling root (Hips, whose "bone" from joint_Root is the root path).
        for j in range(2, sk.n_joints):
            bone = np.linalg.norm(p[:, j] - p[:, sk.parents[j]], axis=-1)
            np.testing.assert_allclose(bone, np.linalg.norm(sk.offsets[j]), atol=1e-6, err_msg=sk.names[j])


def test_frames_without_targets_are_untouched(cleaned):
    seen = 0
    for bp, _, result in cleaned.values():
        free = ~result.active.any(axis=1) & (result.root_shift == 0.0)
        seen += free.sum()
        np.testing.assert_array_equal(result.motion.channels[free], bp.channels[free])
        assert np.all(result.joint_change[free] == 0.0)
    assert seen >= 10  # gaits are mostly contacts and the fades around them


def test_pinned_joints_hold_still_on_the_floor(cleaned):
    """Inside each contact a planted joint stays within a few mm of one spot, on the floor."""
    for label, (_, contacts, result) in cleaned.items():
        p = K.positions(result.motion)[:, contacts.feet.joints]
        spreads, heights = [], []
        for q, s, e in contacts.intervals():
            xz = p[s:e, q][:, [0, 2]]
            spreads.append(np.linalg.norm(xz - xz.mean(axis=0), axis=-1).max())
            heights.append(np.abs(p[s:e, q, 1] - contacts.ground.rest[q]).max())
        print(f"{label}: median spread {np.median(spreads):.2f} cm, median height off floor {np.median(heights):.2f}")
        assert np.median(spreads) < 0.6
        assert np.median(heights) < 1.5  # within the 1.3 cm a rolling heel may keep


def test_a_captured_walk_is_left_almost_alone(clip):
    """A capture does not slide: its own contacts change it by a fraction of a degree on average."""
    for label in ("walk_normal_001", "walk_normal_002"):
        m = clip(label)
        result = cleanup(m, detect_contacts(m))
        legs = sorted(_leg_joints(find_feet(m.skeleton), m.skeleton))
        change = result.joint_change[:, legs]
        per_frame = change.max(axis=1)
        print(
            f"{label}: mean change {change.mean():.3f} deg, 90th percentile frame {np.percentile(per_frame, 90):.2f}, "
            f"worst {per_frame.max():.2f} deg; root {result.max_root_shift:.3f} cm"
        )
        # Planted joints are held still (CleanupParams.radius = 0), so a capture's rolling feet
        # move a little: 0.32 and 0.27 degrees on average, 32 % and 22 % of frames over 1 degree
        # (bench/RESULTS.md, "Foot sliding on a clip's own contacts").
        assert change.mean() < 0.4
        assert np.mean(per_frame > 1.0) < 0.4
        assert per_frame.max() < 5.0
        assert result.max_root_shift < 0.2
        assert foot_sliding(result.motion, detect_contacts(m)).total <= foot_sliding(m, detect_contacts(m)).total


def test_a_dragged_foot_is_pinned_to_one_spot(clip):
    """Synthetic footskate: during a known contact the whole body is dragged 15 cm forward
    (the root's X grows linearly through it), so the planted foot slides 15 cm. Cleanup holds it."""
    m = clip("walk_normal_001")
    c = detect_contacts(m)
    p, s, e = next((p, s, e) for p, s, e in c.intervals() if p == 0 and s > 20 and e - s >= 10)  # left ankle
    drag = np.clip((np.arange(m.n_frames) - s) / (e - 1 - s), 0.0, 1.0) * 15.0
    ch = m.channels.copy()
    ch[:, m.skeleton.position_columns[1][0]] += drag
    dragged = Motion(m.skeleton, ch, m.frame_time, "dragged")
    contacts = Contacts(feet=c.feet, ground=c.ground, mask=c.mask)  # the known contacts
    result = cleanup(dragged, contacts)
    ankle = lambda mo: K.positions(mo)[s:e, c.feet.joints[p]][:, [0, 2]]  # noqa: E731
    before, after = ankle(dragged), ankle(result.motion)
    spread = lambda xz: np.linalg.norm(xz - xz.mean(axis=0), axis=-1).max()  # noqa: E731
    print(f"left ankle over frames {s}:{e}: spread {spread(before):.2f} -> {spread(after):.3f} cm")
    assert spread(before) > 7.0
    assert spread(after) < 0.4
    # held where the dragged foot was on average, i.e. 7.5 cm ahead of the original spot
    np.testing.assert_allclose(after.mean(axis=0), before.mean(axis=0), atol=0.3)
    one = Contacts(feet=c.feet, ground=c.ground, mask=np.zeros_like(c.mask))
    one.mask[s:e, p] = True
    assert foot_sliding(result.motion, one).total < 0.1 * foot_sliding(dragged, one).total


def test_cmu_clip_at_120_fps(cmu_clip):
    c = detect_contacts(cmu_clip)
    result = cleanup(cmu_clip, c)
    before, after = foot_sliding(cmu_clip, c), foot_sliding(result.motion, c)
    print(
        f"CMU 131_01: {c.n_contacts} contacts, slide {before.total:.2f} -> {after.total:.2f} units, "
        f"largest change {result.max_joint_change:.1f} deg"
    )
    assert c.n_contacts >= 8 and set(c.feet.sides) == {"L", "R"}
    assert result.legs == ["L", "R"]
    assert after.total < 0.5 * before.total
    assert np.isfinite(result.motion.channels).all()
    p = K.world_transforms(result.motion)[1]
    sk = cmu_clip.skeleton
    for j in range(1, sk.n_joints):
        np.testing.assert_allclose(
            np.linalg.norm(p[:, j] - p[:, sk.parents[j]], axis=-1), np.linalg.norm(sk.offsets[j]), atol=1e-6
        )


def test_no_contacts_means_no_change_but_lifts(clip):
    """Without contacts only joints below the floor are touched (lifted onto it); without lifts,
    nothing."""
    m = clip("run_normal_001")
    c = detect_contacts(m)
    none = Contacts(feet=c.feet, ground=c.ground, mask=np.zeros_like(c.mask))
    np.testing.assert_array_equal(cleanup(m, none, CleanupParams(lift=False)).motion.channels, m.channels)
    lifted = cleanup(m, none)
    low = (K.positions(m)[:, c.feet.joints, 1] < c.ground.rest).any(axis=1)
    assert 0 < low.sum() and np.array_equal(lifted.active.any(axis=1), low)
    np.testing.assert_array_equal(lifted.motion.channels[~low], m.channels[~low])
    assert penetration(lifted.motion, c.ground, c.feet) < 0.05 * penetration(m, c.ground, c.feet)


def test_analogize_cleans_and_reports(clip):
    a, ap, b = clip("walk_normal_001"), clip("walk_elderly_001"), clip("run_normal_001")
    on = analogize(a, ap, b, SLIDING)
    off = analogize(a, ap, b, replace(SLIDING, cleanup=False))
    d, d_off = on.diagnostics, off.diagnostics
    assert "cleanup" in d.stage_ms and "cleanup" in d_off.stage_ms
    assert d.contacts == d_off.contacts >= 4
    assert d.foot_slide_before == d_off.foot_slide_before == d_off.foot_slide_after > 1.0
    assert d.foot_slide_after < 0.3 * d.foot_slide_before
    assert d.foot_slide_total_after < 0.3 * d.foot_slide_total_before
    assert d.penetration_after <= d.penetration_before
    assert 0.0 < d.cleanup_max_joint_change < 90.0 and d_off.cleanup_max_joint_change == 0.0
    # The report is the metrics of the returned clips.
    feet = find_feet(b.skeleton)
    contacts = retime_contacts(detect_contacts(b, feet, estimate_ground(b, feet)), on.retiming.b_of_b_prime)
    assert d.foot_slide_total_after == pytest.approx(foot_sliding(on.motion, contacts).total)
    assert d.foot_slide_total_before == pytest.approx(foot_sliding(off.motion, contacts).total)
    assert set(d.to_dict()) >= {"foot_slide_before", "foot_slide_after", "penetration_after", "contacts"}


def test_analogize_with_named_feet_and_bad_names(clip):
    from engine.errors import AnalogyError

    a, ap, b = clip("walk_normal_001"), clip("walk_elderly_001"), clip("walk-turn-left_normal_001")
    r = analogize(a, ap, b, AnalogyConfig(feet=(("Foot_L",), ("Foot_R",))))
    assert r.diagnostics.contacts == detect_contacts(b, find_feet(b.skeleton, [("Foot_L",), ("Foot_R",)])).n_contacts
    assert r.diagnostics.contacts >= 4  # the ankles only
    assert r.diagnostics.foot_slide_after < 0.3 * r.diagnostics.foot_slide_before
    with pytest.raises(AnalogyError, match="no joint named 'Ankle'"):
        analogize(a, ap, b, AnalogyConfig(feet=(("Ankle", "Toes_L"),)))


def test_cli_no_cleanup_and_slide_report(tmp_path):
    s = ROOT / "data_samples" / "bandai"
    args = [s / f"dataset-2_{x}.bvh" for x in ("walk_normal_001", "walk_elderly_001", "run_normal_001")]
    run = lambda *extra: subprocess.run(  # noqa: E731
        [sys.executable, "-m", "mana.cli", "analogize", *map(str, args), "-o", str(tmp_path / "o.bvh"), *extra],
        capture_output=True, text=True, timeout=120,
    )
    outruns = ("--root", "transfer", "--relevance", "equal", "--no-retime", "--shrink", "0.5")  # OUTRUNS
    on, off = run(*outruns), run(*outruns, "--no-cleanup")
    assert on.returncode == 0 and off.returncode == 0, on.stderr + off.stderr
    assert "foot slide" in on.stdout and "cm per contact frame" in on.stdout and "cleanup changed" in on.stdout
    assert "no cleanup (--no-cleanup)" in off.stdout and "cleanup changed" not in off.stdout
    # Without §3.6 the raw B' of this run slides too fast for a contact of its own: said, not 0.
    assert "own contacts (0 found" in off.stdout
    assert "not measured (no contacts) -> not measured (no contacts)\n" in off.stdout


def test_ik_reaches_a_pose_the_leg_can_take(clip):
    """Targets made by bending a real leg by known rotations are reached to a micrometre."""
    from engine.ik import solve_legs
    from engine.quat import exp_map

    m = clip("walk_normal_001")
    sk = m.skeleton
    h, k, a, t = (sk.index(n) for n in ("UpperLeg_L", "LowerLeg_L", "Foot_L", "Toes_L"))
    frames = np.arange(0, m.n_frames, 7)
    wr, wp = (x[frames] for x in K.world_transforms(m))
    rot, tr = K.local_rotations(m)[frames], K.local_translations(m)[frames]
    rng = np.random.default_rng(1)
    delta = rng.normal(0.0, np.deg2rad(10.0), (frames.size, 3, 3))
    new = rot[:, [h, k, a]] @ exp_map(delta)
    w_h = wr[:, sk.parents[h]] @ new[:, 0]
    w_k = w_h @ new[:, 1]
    ankle = wp[:, h] + np.einsum("fab,fb->fa", w_h, tr[:, k]) + np.einsum("fab,fb->fa", w_k, tr[:, a])
    toe = ankle + np.einsum("fab,fb->fa", w_k @ new[:, 2], tr[:, t])
    points = np.stack([np.zeros_like(tr[:, t]), tr[:, t]], axis=1)
    out = solve_legs(
        np.ascontiguousarray(wr[:, sk.parents[h]]), np.ascontiguousarray(wp[:, h]),
        np.ascontiguousarray(rot[:, [h, k, a]]), np.ascontiguousarray(tr[:, k]), np.ascontiguousarray(tr[:, a]),
        points, np.stack([ankle, toe], axis=1), np.full((frames.size, 2, 3), 1.0 / 80.0),
        1e-9 * np.eye(9), -np.ones(frames.size, dtype=np.int64), 30, 0.2,
    ).reshape(-1, 3, 3)
    got = rot[:, [h, k, a]] @ exp_map(out)
    g_h = wr[:, sk.parents[h]] @ got[:, 0]
    g_k = g_h @ got[:, 1]
    g_ankle = wp[:, h] + np.einsum("fab,fb->fa", g_h, tr[:, k]) + np.einsum("fab,fb->fa", g_k, tr[:, a])
    g_toe = g_ankle + np.einsum("fab,fb->fa", g_k @ got[:, 2], tr[:, t])
    assert np.abs(g_ankle - ankle).max() < 1e-4 and np.abs(g_toe - toe).max() < 1e-4


def test_sliding_on_b_primes_own_contacts_is_reported_and_at_the_captured_level(clip):
    """Measured the way a captured clip is (contacts detected on the clip itself), the cleaned
    B' slides no more than the captured truth for it (bench/RESULTS.md, "Foot sliding on a
    clip's own contacts": 0.023 against the truth's 0.154 cm per contact frame)."""
    from engine.footskate import own_foot_sliding

    b, truth = clip("run_normal_001"), clip("run_elderly_001")
    # Measured with §3.6 on (as in bench/RESULTS.md): on B's own timeline the transferred path
    # outruns the run's legs, and B''s own detector finds no contact to measure.
    config = AnalogyConfig(retime=True)
    r = analogize(clip("walk_normal_001"), clip("walk_elderly_001"), b, config)
    d = r.diagnostics
    captured = own_foot_sliding(truth)
    assert 0.1 < captured.per_frame < 0.2 and captured.contacts > 10
    assert d.contacts_own > 0
    assert d.foot_slide_own_after == pytest.approx(own_foot_sliding(r.motion).per_frame)
    assert d.foot_slide_own_after <= captured.per_frame
    raw = analogize(clip("walk_normal_001"), clip("walk_elderly_001"), b, AnalogyConfig(retime=True, cleanup=False))
    raw = raw.diagnostics
    assert raw.foot_slide_own_after == raw.foot_slide_own_before == d.foot_slide_own_before


def test_own_contact_sliding_is_not_measured_when_b_prime_has_no_contacts_of_its_own(clip):
    """With §3.6 off the elderly walk's path outruns the run's legs and B''s own detector finds
    no contact before cleanup (bench/RESULTS.md, "Foot sliding on a clip's own contacts"): the
    measure is None there, never a 0 that reads as "no sliding"."""
    from engine.footskate import own_foot_sliding

    b = clip("run_normal_001")
    raw = analogize(clip("walk_normal_001"), clip("walk_elderly_001"), b, replace(OUTRUNS, cleanup=False))
    assert own_foot_sliding(raw.motion).contacts == 0
    d = raw.diagnostics
    assert d.contacts_own == 0
    assert d.foot_slide_own_before is None and d.foot_slide_own_after is None
    assert d.to_dict()["foot_slide_own_after"] is None
    # Where contacts are found the value is a number again (the cleaned B' has some).
    cleaned = analogize(clip("walk_normal_001"), clip("walk_elderly_001"), b, OUTRUNS)
    own = own_foot_sliding(cleaned.motion)
    assert cleaned.diagnostics.foot_slide_own_before is None
    assert cleaned.diagnostics.contacts_own == own.contacts
    assert cleaned.diagnostics.foot_slide_own_after == (pytest.approx(own.per_frame) if own.contacts else None)
