"""Tests for engine.bvh: real-file round trips, hand-checked edge cases, gimbal lock, errors."""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from engine.bvh import BvhError, parse_bvh, read_bvh
from engine.bvh_write import format_bvh, write_bvh
from engine.kinematics import body_height, forward_kinematics, local_rotations, motion_from_local, positions
from engine.motion import Motion, Skeleton

REPO = Path(__file__).parents[1]
SRC_DIR = REPO.parent / "shared" / "data_samples_src"
SAMPLES_DIR = REPO / "data_samples"
CMU_FILE = SRC_DIR / "cmu_subject131_via_bvh11" / "131_02.bvh"


def _bvh_params(folder: Path) -> list:
    files = sorted(folder.rglob("*.bvh")) if folder.is_dir() else []
    if not files:
        return [pytest.param(None, marks=pytest.mark.skip(reason=f"no .bvh files in {folder}"))]
    return [pytest.param(f, id=str(f.relative_to(folder))) for f in files]


def _assert_same_skeleton(a: Skeleton, b: Skeleton) -> None:
    assert a.names == b.names
    np.testing.assert_array_equal(a.parents, b.parents)
    np.testing.assert_array_equal(a.offsets, b.offsets)
    assert a.channels == b.channels
    np.testing.assert_array_equal(a.end_parents, b.end_parents)
    np.testing.assert_array_equal(a.end_offsets, b.end_offsets)


def _assert_round_trip(motion: Motion, tmp_path: Path) -> Motion:
    """Write, re-read and compare: structure identical, FK within 1e-4 × body height."""
    out = tmp_path / f"rt_{motion.name or 'motion'}"
    write_bvh(motion, out)
    back = read_bvh(out)
    _assert_same_skeleton(motion.skeleton, back.skeleton)
    assert back.frame_time == motion.frame_time
    assert back.n_frames == motion.n_frames
    tol = 1e-4 * body_height(motion)
    assert tol > 0
    np.testing.assert_allclose(positions(back), positions(motion), rtol=0, atol=tol)
    return back


def _first_and_last_rows(text: str) -> tuple[list[float], list[float]]:
    """The first and last frame rows, parsed independently of engine.bvh."""
    lines = [ln for ln in text.splitlines() if ln.strip()]
    k = next(i for i, ln in enumerate(lines) if ln.strip().lower().startswith("frame time"))
    return [float(v) for v in lines[k + 1].split()], [float(v) for v in lines[-1].split()]


def _round_trip_file(path: Path, tmp_path: Path) -> None:
    motion = read_bvh(path)
    assert motion.name == path.name
    first, last = _first_and_last_rows(path.read_text())
    np.testing.assert_array_equal(motion.channels[0], first)
    np.testing.assert_array_equal(motion.channels[-1], last)
    back = _assert_round_trip(motion, tmp_path)
    # The writer is lossless, not just within tolerance.
    np.testing.assert_array_equal(back.channels, motion.channels)


@pytest.mark.parametrize("path", _bvh_params(SRC_DIR))
def test_round_trip_source_samples(path: Path, tmp_path: Path) -> None:
    _round_trip_file(path, tmp_path)


@pytest.mark.parametrize("path", _bvh_params(SAMPLES_DIR))
def test_round_trip_repo_samples(path: Path, tmp_path: Path) -> None:
    _round_trip_file(path, tmp_path)


# --- hand-checked synthetic files -------------------------------------------------------------

# Root listed rotation-first, mixed orders (ZXY, XYZ, YZX), 6 channels on a non-root joint,
# names with ':' '.' '-', scientific notation, tabs, leading-dot frame time; written with CRLF
# and trailing blank lines below.
EDGE_A = """HIERARCHY
ROOT mixamorig:Hips
{
\tOFFSET 1 2 3
\tCHANNELS 6 Zrotation Xrotation Yrotation Xposition Yposition Zposition
\tJOINT Spine.001
\t{
\t\tOFFSET 0 1.0e1 0
\t\tCHANNELS 3 Xrotation Yrotation Zrotation
\t\tJOINT left-arm
\t\t{
\t\t\tOFFSET 5 0 0
\t\t\tCHANNELS 6 Xposition Yposition Zposition Yrotation Zrotation Xrotation
\t\t\tEnd Site
\t\t\t{
\t\t\t\tOFFSET 0 0 25E-1
\t\t\t}
\t\t}
\t\tEnd Site
\t\t{
\t\t\tOFFSET 0 3 0
\t\t}
\t}
}
MOTION
Frames: 5
Frame Time: .0083333
0 0 0 1e1 2.0E1 3e+01\t0 0 0 0 0 0 0 0 0
90 0 0 10 20 30 0 0 90 7 0 0 0 0 0
0 0 0 0 0 0 0 0 0 5 0 0 90 90 0
0 0 0 0 0 0 90 90 0 5 0 0 0 0 0
90 90 0 0 0 0 0 0 0 5 0 0 0 0 0"""

# Columns of EDGE_A's positions(): joints, then End Sites in file order.
HIPS, SPINE, ARM, ARM_END, SPINE_END = range(5)


def _edge_a_text() -> str:
    return EDGE_A.replace("\n", "\r\n") + "\r\n\r\n\t\r\n\r\n"


def test_edge_a_structure() -> None:
    m = parse_bvh(_edge_a_text(), "dir/edge_a.bvh")
    sk = m.skeleton
    assert m.name == "edge_a.bvh"
    assert sk.names == ("mixamorig:Hips", "Spine.001", "left-arm")
    assert sk.parents.tolist() == [-1, 0, 1]
    np.testing.assert_array_equal(sk.offsets, [[1, 2, 3], [0, 10, 0], [5, 0, 0]])
    assert sk.rotation_orders == ("ZXY", "XYZ", "YZX")
    assert sk.channels[0] == ("Zrotation", "Xrotation", "Yrotation", "Xposition", "Yposition", "Zposition")
    assert sk.end_parents.tolist() == [2, 1]
    np.testing.assert_array_equal(sk.end_offsets, [[0, 0, 2.5], [0, 3, 0]])
    assert m.frame_time == 0.0083333
    assert m.channels.shape == (5, 15)
    np.testing.assert_array_equal(m.channels[0, :6], [0, 0, 0, 10, 20, 30])


def test_edge_a_positions_by_hand() -> None:
    p = positions(parse_bvh(_edge_a_text(), "edge_a.bvh"))
    # Frame 0: rest pose; root position channels replace OFFSET (1, 2, 3), so do left-arm's (5, 0, 0).
    np.testing.assert_allclose(p[0, HIPS], [10, 20, 30], atol=1e-12)
    np.testing.assert_allclose(p[0, SPINE], [10, 30, 30], atol=1e-12)
    np.testing.assert_allclose(p[0, ARM], [10, 30, 30], atol=1e-12)
    np.testing.assert_allclose(p[0, ARM_END], [10, 30, 32.5], atol=1e-12)
    np.testing.assert_allclose(p[0, SPINE_END], [10, 33, 30], atol=1e-12)
    # Frame 1: root Rz(90), spine Rz(90) more → Rz(180) at the spine; arm translation (7, 0, 0).
    np.testing.assert_allclose(p[1, SPINE], [0, 20, 30], atol=1e-12)
    np.testing.assert_allclose(p[1, ARM], [-7, 20, 30], atol=1e-12)
    np.testing.assert_allclose(p[1, ARM_END], [-7, 20, 32.5], atol=1e-12)
    np.testing.assert_allclose(p[1, SPINE_END], [0, 17, 30], atol=1e-12)
    # Frame 2: arm YZX with Y=90, Z=90: Ry·Rz·(0,0,2.5) = (2.5,0,0); reversed order would give (0,2.5,0).
    np.testing.assert_allclose(p[2, ARM], [5, 10, 0], atol=1e-12)
    np.testing.assert_allclose(p[2, ARM_END], [7.5, 10, 0], atol=1e-12)
    # Frame 3: spine XYZ with X=90, Y=90: Rx·Ry·(5,0,0) = (0,5,0); reversed would give (0,0,-5).
    np.testing.assert_allclose(p[3, ARM], [0, 15, 0], atol=1e-12)
    np.testing.assert_allclose(p[3, ARM_END], [2.5, 15, 0], atol=1e-12)
    # Frame 4: root ZXY listed before its positions, Z=90, X=90: Rz·Rx·(0,10,0) = (0,0,10).
    np.testing.assert_allclose(p[4, SPINE], [0, 0, 10], atol=1e-12)
    np.testing.assert_allclose(p[4, ARM], [0, 5, 10], atol=1e-12)
    np.testing.assert_allclose(p[4, ARM_END], [2.5, 5, 10], atol=1e-12)


def test_edge_a_round_trip(tmp_path: Path) -> None:
    m = parse_bvh(_edge_a_text(), "edge_a.bvh")
    back = _assert_round_trip(m, tmp_path)
    np.testing.assert_array_equal(back.channels, m.channels)
    text = (tmp_path / "rt_edge_a.bvh").read_text()
    assert "\r" not in text
    assert "\n\t\tJOINT left-arm\n" in text
    # Child joints first, then the joint's own End Site.
    assert text.index("JOINT left-arm") < text.index("\t\tEnd Site\n\t\t{\n\t\t\tOFFSET 0.0 3.0 0.0")


# Root with 3 rotation channels (its OFFSET is its position), a joint whose 6 channels interleave
# positions and rotations, and a joint with 3 position channels only.
EDGE_B = """HIERARCHY
ROOT root
{
  OFFSET 1 2 3
  CHANNELS 3 Zrotation Yrotation Xrotation
  JOINT mid
  {
    OFFSET 100 100 100
    CHANNELS 6 Yrotation Xposition Zrotation Yposition Xrotation Zposition
    JOINT tip
    {
      OFFSET 0 0 1
      CHANNELS 3 Xposition Yposition Zposition
      End Site
      {
        OFFSET 0 1 0
      }
    }
  }
}
MOTION
Frames:\t1
Frame Time:\t0.04
0 90 0   0 4 0 0 0 0   0 0 2
"""


def test_edge_b_positions_by_hand(tmp_path: Path) -> None:
    m = parse_bvh(EDGE_B, "edge_b.bvh")
    sk = m.skeleton
    assert sk.rotation_orders == ("ZYX", "YZX", "")
    assert [c.tolist() for c in sk.position_columns] == [[-1, -1, -1], [4, 6, 8], [9, 10, 11]]
    p = positions(m)[0]
    # Root Ry(90) at OFFSET (1,2,3); mid at Ry(90)·(4,0,0) = (0,0,-4) from it, OFFSET ignored.
    np.testing.assert_allclose(p[0], [1, 2, 3], atol=1e-12)
    np.testing.assert_allclose(p[1], [1, 2, -1], atol=1e-12)
    np.testing.assert_allclose(p[2], [3, 2, -1], atol=1e-12)
    np.testing.assert_allclose(p[3], [3, 3, -1], atol=1e-12)
    _assert_round_trip(m, tmp_path)


def test_names_with_spaces_and_lowercase_keywords() -> None:
    text = EDGE_B.replace("JOINT tip", "joint left hand {").replace("    {\n      OFFSET 0 0 1", "      offset 0 0 1")
    text = text.replace("Xposition Yposition Zposition", "XPOSITION yposition Zposition")
    m = parse_bvh(text, "spaces.bvh")
    assert m.skeleton.names == ("root", "mid", "left hand")
    assert m.skeleton.channels[2] == ("Xposition", "Yposition", "Zposition")
    assert parse_bvh(format_bvh(m)).skeleton.names == m.skeleton.names


def test_writer_reorders_non_depth_first_skeleton() -> None:
    # Joint 3 is a child of 1 but comes after 2 (a child of 0): BVH must nest it under 1.
    sk = Skeleton(
        names=("r", "a", "b", "a1"),
        parents=[-1, 0, 0, 1],
        offsets=[[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]],
        channels=(("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation"),)
        + (("Zrotation", "Xrotation", "Yrotation"),) * 3,
        # End Sites on the leaves so their rotations show in positions(); b's is listed first.
        end_parents=[2, 3],
        end_offsets=[[0, 2, 0], [3, 0, 0]],
    )
    rng = np.random.default_rng(1)
    m = Motion(sk, rng.uniform(-90, 90, (4, sk.n_channels)), 0.05, "reorder")
    back = parse_bvh(format_bvh(m))
    assert back.skeleton.names == ("r", "a", "a1", "b")
    assert back.skeleton.parents.tolist() == [-1, 0, 1, 0]
    # End Sites follow the depth-first order too: a1's, then b's.
    assert back.skeleton.end_parents.tolist() == [2, 3]
    np.testing.assert_array_equal(back.skeleton.end_offsets, [[3, 0, 0], [0, 2, 0]])
    np.testing.assert_allclose(positions(back)[:, [0, 1, 3, 2, 5, 4]], positions(m), atol=1e-9)


# --- gimbal lock --------------------------------------------------------------------------------


def test_gimbal_lock_round_trip(tmp_path: Path) -> None:
    sk = Skeleton(
        names=("Hips", "Spine", "Neck", "Head"),
        parents=[-1, 0, 1, 2],
        offsets=[[0, 0, 0], [0, 20, 0], [0, 30, 5], [0, 15, 0]],
        channels=(
            ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation"),
            ("Zrotation", "Xrotation", "Yrotation"),
            ("Zrotation", "Yrotation", "Xrotation"),
            ("Yrotation", "Zrotation", "Xrotation"),
        ),
        end_parents=[3],
        end_offsets=[[0, 12, 0]],
    )
    locked = [[30, 90, 40], [10, -90, -20]]
    rots = [
        Rotation.from_euler("ZXY", [[5, 10, 15], [-20, 90, 35]], degrees=True),
        Rotation.from_euler("ZXY", locked, degrees=True),
        Rotation.from_euler("ZYX", locked, degrees=True),
        Rotation.from_euler("YZX", locked, degrees=True),
    ]
    trans = np.broadcast_to(sk.offsets, (2, 4, 3)).copy()
    trans[:, 0] = [[12.5, 90.25, -300.125], [1000.5, 95.0, 2000.75]]
    quats = np.stack([r.as_quat() for r in rots], axis=1)  # (frames, joints, 4)
    m = motion_from_local(sk, quats, trans, 1 / 120, "gimbal.bvh")

    # Expected FK straight from the rotations, not from any Euler angles.
    wr, wp = forward_kinematics(sk, np.stack([r.as_matrix() for r in rots], axis=1), trans)
    expected = np.concatenate([wp, (wp[:, 3] + wr[:, 3] @ sk.end_offsets[0])[:, None]], axis=1)
    tol = 1e-4 * body_height(m)
    np.testing.assert_allclose(positions(m), expected, rtol=0, atol=tol)

    path = tmp_path / "gimbal.bvh"
    write_bvh(m, path)
    back = read_bvh(path)
    assert back.frame_time == 1 / 120
    np.testing.assert_allclose(positions(back), expected, rtol=0, atol=tol)
    # Middle angles really sit at ±90° in the file's channels.
    # (cos = 0 rather than == ±90 because unwrapping may legally shift an angle by 360°.)
    for j in (1, 2, 3):
        middle = back.channels[:, back.skeleton.channel_start[j] + 1]
        np.testing.assert_allclose(np.cos(np.deg2rad(middle)), 0, atol=1e-9, err_msg=sk.names[j])


# --- local rotations against scipy ----------------------------------------------------------------


def test_local_rotations_match_scipy() -> None:
    if not CMU_FILE.is_file():
        pytest.skip(f"{CMU_FILE} not found")
    m = read_bvh(CMU_FILE)
    sk = m.skeleton
    orders = sk.rotation_orders
    picked = [orders.index("ZXY"), orders.index("ZYX")]
    frames = np.random.default_rng(7).choice(m.n_frames, 5, replace=False)
    local = local_rotations(m)
    for j in picked:
        angles = m.channels[np.ix_(frames, sk.rotation_columns[j])]
        assert np.abs(angles).max() > 1  # a joint that actually moves
        want = Rotation.from_euler(orders[j].upper(), angles, degrees=True).as_matrix()
        np.testing.assert_allclose(local[frames, j], want, atol=1e-12, err_msg=sk.names[j])


# --- errors ---------------------------------------------------------------------------------------

GOOD = """HIERARCHY
ROOT Hips
{
\tOFFSET 0 0 0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
\tJOINT Head
\t{
\t\tOFFSET 0 10 0
\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\tEnd Site
\t\t{
\t\t\tOFFSET 0 5 0
\t\t}
\t}
}
MOTION
Frames: 3
Frame Time: 0.033333
1 2 3 4 5 6 7 8 9
1 2 3 4 5 6 7 8 9
1 2 3 4 5 6 7 8 9
"""
GOOD_LINES = GOOD.splitlines()


def _edit(line: int, new: str | None) -> str:
    """GOOD with 1-based line ``line`` replaced by ``new`` (deleted if None)."""
    lines = list(GOOD_LINES)
    if new is None:
        del lines[line - 1]
    else:
        lines[line - 1] = new
    return "\n".join(lines) + "\n"


def _insert(after: int, new: str) -> str:
    lines = list(GOOD_LINES)
    lines.insert(after, new)
    return "\n".join(lines) + "\n"


def test_good_file_reads() -> None:
    m = parse_bvh(GOOD, "good.bvh")
    assert m.n_frames == 3 and m.skeleton.n_channels == 9
    np.testing.assert_array_equal(m.channels[2], np.arange(1, 10))


def test_zero_frames_and_cr_line_endings() -> None:
    head = GOOD[: GOOD.index("1 2 3")].replace("Frames: 3", "Frames: 0")
    m = parse_bvh(head.replace("\n", "\r"), "rest.bvh")
    assert m.channels.shape == (0, 9)
    assert positions(m).shape == (0, 3, 3)
    back = parse_bvh(format_bvh(m))
    assert back.channels.shape == (0, 9) and back.skeleton.names == ("Hips", "Head")


ERROR_CASES = {
    "frames_too_many": (_edit(17, "Frames: 4"), 17, "Frames: says 4"),
    "frames_too_few": (_edit(17, "Frames: 2"), 17, "has 3 frame rows"),
    "short_row": (_edit(20, "1 2 3 4 5 6 7 8"), 20, "has 8 values, expected 9"),
    "long_row": (_edit(20, "1 2 3 4 5 6 7 8 9 10"), 20, "has 10 values"),
    "non_number": (_edit(21, "1 2 3 4 abc 6 7 8 9"), 21, "'abc' is not a number"),
    "nan": (_edit(19, "1 2 3 4 NaN 6 7 8 9"), 19, "non-finite"),
    "inf": (_edit(21, "1 2 3 4 5 6 7 8 -inf"), 21, "non-finite"),
    "truncated_row": (GOOD[: GOOD.rindex("4 5 6")], 21, "has 3 values"),
    "truncated_hierarchy": ("\n".join(GOOD_LINES[:9]), 9, "end of file"),
    "missing_close_brace": (_edit(14, None), 15, "missing '}'"),
    "extra_close_brace": (_insert(15, "}"), 16, "unbalanced braces"),
    "extra_open_brace": (_insert(8, "\t\t{"), 9, "unbalanced braces"),
    "unknown_keyword": (_edit(9, "\t\tCHANNELZ 3 Zrotation Xrotation Yrotation"), 9, "unknown keyword 'CHANNELZ'"),
    "channels_count_small": (_edit(9, "\t\tCHANNELS 2 Zrotation Xrotation Yrotation"), 9, "declares 2"),
    "channels_count_large": (_edit(9, "\t\tCHANNELS 4 Zrotation Xrotation Yrotation"), 9, "declares 4"),
    "unknown_channel": (_edit(9, "\t\tCHANNELS 3 Zrotation Xrot Yrotation"), 9, "unknown channel name 'Xrot'"),
    "bad_offset": (_edit(8, "\t\tOFFSET 0 ten 0"), 8, "'ten'"),
    "missing_motion": ("\n".join(GOOD_LINES[:15]) + "\n\n", 15, "missing MOTION"),
    "several_roots": (_insert(15, "ROOT Other\n{\n\tOFFSET 0 0 0\n}"), 16, "several ROOT hierarchies"),
    "bad_frame_time": (_edit(18, "Frame Time: soon"), 18, "Frame Time"),
    "missing_frames_line": (_edit(17, None), 17, "Frames:"),
    "text_file": ("Shopping list\nmilk\neggs\n", 1, "not a BVH file"),
}


@pytest.mark.parametrize("case", sorted(ERROR_CASES))
def test_errors_name_file_and_line(case: str, tmp_path: Path) -> None:
    text, line, fragment = ERROR_CASES[case]
    path = tmp_path / f"{case}.bvh"
    path.write_text(text)
    with pytest.raises(BvhError) as info:
        read_bvh(path)
    err = info.value
    msg = str(err)
    assert err.line == line, msg
    assert msg.startswith(f"{path}:{line}: "), msg
    assert f"{case}.bvh" in msg
    assert fragment in msg
    assert "\n" not in msg


def test_empty_and_binary_files(tmp_path: Path) -> None:
    empty = tmp_path / "empty.bvh"
    empty.write_text("\n  \n")
    with pytest.raises(BvhError, match=r"empty\.bvh: empty file$") as info:
        read_bvh(empty)
    assert info.value.line is None
    binary = tmp_path / "blob.bvh"
    binary.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(BvhError, match=r"blob\.bvh:1: not a BVH file"):
        read_bvh(binary)


def test_bvh_error_pickles() -> None:
    err = BvhError("a/b.bvh", 12, "bad thing")
    again = pickle.loads(pickle.dumps(err))
    assert (again.path, again.line, again.what, str(again)) == ("a/b.bvh", 12, "bad thing", "a/b.bvh:12: bad thing")


# --- writer ---------------------------------------------------------------------------------------


def test_write_is_atomic_and_refuses_unwritable(tmp_path: Path) -> None:
    m = parse_bvh(GOOD, "good.bvh")
    path = tmp_path / "out.bvh"
    path.write_text("old")
    write_bvh(m, path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.bvh"]
    np.testing.assert_array_equal(read_bvh(path).channels, m.channels)

    values = m.channels.copy()
    values[1, 3] = np.nan
    bad = Motion(m.skeleton, values, m.frame_time, "bad")
    before = path.read_text()
    with pytest.raises(ValueError, match="non-finite"):
        write_bvh(bad, path)
    assert path.read_text() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.bvh"]


def test_large_values_keep_precision() -> None:
    # A few fixed decimals would lose ~1e-7 relative here; the writer must keep all of it.
    good = parse_bvh(GOOD, "good.bvh")
    values = good.channels.copy()
    values[:, :3] = [[123456.789012345, -98765.4321098765, 1e-7]]
    values[:, 3:] = 1 / 3
    m = Motion(good.skeleton, values, good.frame_time, "big.bvh")
    back = parse_bvh(format_bvh(m))
    np.testing.assert_array_equal(back.channels, m.channels)
