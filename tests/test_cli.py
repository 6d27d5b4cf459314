"""`mana analogize` as a user runs it: a real process, real files, one-line errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from engine import kinematics as K
from engine.bvh import read_bvh

SAMPLES = Path(__file__).resolve().parents[1] / "data_samples"


def _mana(*args: str | Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "mana.cli", *map(str, args)], capture_output=True, text=True, timeout=120
    )


def _s(label: str) -> Path:
    return SAMPLES / "bandai" / f"dataset-2_{label}.bvh"


def test_analogize_writes_b_prime_and_a_report(tmp_path):
    out, report = tmp_path / "run_elderly.bvh", tmp_path / "r.json"
    p = _mana(
        "analogize", _s("walk_normal_001"), _s("walk_elderly_001"), _s("run_normal_001"),
        "-o", out, "--report", report, "--range-b", "0:60", "--weights", "4,4", "--retime",
    )
    assert p.returncode == 0, p.stderr
    assert str(out) in p.stdout and "frames" in p.stdout
    motion = read_bvh(out)
    b = read_bvh(_s("run_normal_001"))
    assert motion.skeleton.names == b.skeleton.names
    data = json.loads(report.read_text())
    assert data["frames"]["b_prime"] == motion.n_frames > 60  # elderly: slower, longer
    assert data["config"]["weights"]["w_a"] == 4.0
    assert data["diagnostics"]["frames"]["b"] == 60
    assert np.isfinite(K.positions(motion)).all()


def test_json_format_and_keep_root(tmp_path):
    out = tmp_path / "o.bvh"
    p = _mana(
        "analogize", _s("walk_normal_001"), _s("walk_masculine_001"), _s("walk-turn-left_normal_001"),
        "-o", out, "--root", "keep", "--align", "Hips.Xrotation", "--format", "json",
    )
    assert p.returncode == 0, p.stderr
    data = json.loads(p.stdout)
    assert data["config"]["root"] == "keep" and data["config"]["align"] == "Hips.Xrotation"
    assert data["frames"]["b_prime"] == read_bvh(out).n_frames


def test_user_errors_are_one_line_and_fail(tmp_path):
    bad = tmp_path / "broken.bvh"
    bad.write_text("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n")
    cases = [
        ([_s("walk_normal_001"), SAMPLES / "cmu" / "131_01.bvh", _s("run_normal_001")], "skeletons do not match"),
        ([_s("walk_normal_001"), tmp_path / "missing.bvh", _s("run_normal_001")], "missing.bvh: no such file"),
        ([_s("walk_normal_001"), bad, _s("run_normal_001")], "broken.bvh"),
        ([_s("walk_normal_001"), _s("walk_elderly_001"), _s("run_normal_001"), "--align", "Hips.Wobble"], "Wobble"),
        ([_s("walk_normal_001"), _s("walk_elderly_001"), _s("run_normal_001"), "--shrink", "2"], "--shrink"),
    ]
    for args, expected in cases:
        p = _mana("analogize", *args, "-o", tmp_path / "x.bvh")
        assert p.returncode == 1, p.stderr
        assert expected in p.stderr
        assert len(p.stderr.strip().splitlines()) == 1, p.stderr
        assert "Traceback" not in p.stderr
    assert not (tmp_path / "x.bvh").exists()


def test_in_place_target_keeps_its_path_by_default(tmp_path):
    """root = auto: a walk example is all but untrusted on a wave, which stays where it is and
    keeps its own length; the report says how the path was made and how far it was trusted."""
    out = tmp_path / "wave.bvh"
    p = _mana(
        "analogize", _s("walk_normal_001"), _s("walk_elderly_001"), _s("wave-right-hand_normal_001"),
        "-o", out, "--format", "json", "--no-cleanup",
    )
    assert p.returncode == 0, p.stderr
    report = json.loads(p.stdout)
    config = report["config"]
    assert (config["root"], config["root_used"], config["shrink"], config["retime"]) == ("auto", "trust", 0.0, True)
    assert report["diagnostics"]["trust"]["path"] < 0.01
    b = read_bvh(_s("wave-right-hand_normal_001"))
    assert read_bvh(out).n_frames == b.n_frames
    hips = b.skeleton.index("Hips")
    assert np.allclose(K.positions(read_bvh(out))[:, hips, [0, 2]], K.positions(b)[:, hips, [0, 2]], atol=0.01)


def test_help_lists_the_options():
    p = _mana("analogize", "--help")
    assert p.returncode == 0
    for flag in ("--align", "--range-a", "--range-a-prime", "--range-b", "--weights", "--report", "--root"):
        assert flag in p.stdout
