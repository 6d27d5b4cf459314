"""Hostile input: bad numbers, files that are not files, absurd nesting — each refused where it
enters, in one line naming the flag, field or file, and never stopping a batch.

The CLI cases run the real `mana` in a subprocess, every wait bounded by a timeout (a FIFO
that hung the reader would otherwise hang the suite).
"""

from __future__ import annotations

import functools
import json
import os
import re
import shutil
import subprocess
import sys
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import numpy as np
import pytest
from catalogs import sample_catalog

from catalog import Catalog
from catalog.ingest import parse_in_processes
from catalog.recipes import MAX_RECIPE_BYTES, MAX_RECIPE_DEPTH, RecipeError, load_recipe, parse_recipe
from engine import kinematics as K
from engine.align import AlignmentError, dtw
from engine.analogy import AnalogyConfig, AnalogyError, ConfigError, analogize
from engine.bvh import MAX_DEPTH, MAX_FILE_BYTES, MAX_JOINTS, BvhError, format_bvh, parse_bvh, read_bvh
from engine.model import Weights

ROOT = Path(__file__).resolve().parents[1]
BANDAI = ROOT / "data_samples" / "bandai"


def _mana(*args: str | Path, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "mana.cli", *map(str, args)], capture_output=True, text=True, timeout=timeout
    )


def _one_line_error(p: subprocess.CompletedProcess, *expected: str) -> None:
    assert p.returncode != 0, p.stdout
    assert "Traceback" not in p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1, p.stderr
    for text in expected:
        assert text in lines[0], lines[0]


def _s(label: str) -> Path:
    return BANDAI / f"dataset-2_{label}.bvh"


def _chain(n: int, frames: int = 2, frame_time: str = "0.0333333", value: str = "0") -> str:
    """A BVH whose n joints are nested one inside the other (a chain n deep)."""
    out = [
        "HIERARCHY",
        "ROOT j0",
        "{",
        "OFFSET 0 0 0",
        "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation",
    ]
    for k in range(1, n):
        out += [f"JOINT j{k}", "{", "OFFSET 0 1 0", "CHANNELS 3 Zrotation Xrotation Yrotation"]
    out += ["End Site", "{", "OFFSET 0 1 0", "}"] + ["}"] * n
    n_ch = 6 + 3 * (n - 1)
    out += ["MOTION", f"Frames: {frames}", f"Frame Time: {frame_time}"]
    out += [" ".join([value] * n_ch)] * frames
    return "\n".join(out) + "\n"


def _with_motion(src: Path, *, frame_time: str | None = None, frames: int | None = None, edit=None) -> str:
    """A sample file's text with its Frame Time, its frame count or its rows changed."""
    lines = src.read_text().splitlines()
    i = next(k for k, line in enumerate(lines) if line.startswith("Frames:"))
    rows = lines[i + 2 :] if frames is None else lines[i + 2 : i + 2 + frames]
    if edit is not None:
        rows = edit(rows)
    ft = lines[i + 1] if frame_time is None else f"Frame Time: {frame_time}"
    return "\n".join([*lines[:i], f"Frames: {len(rows)}", ft, *rows]) + "\n"


def _set_value(rows: list[str], row: int, col: int, value: str) -> list[str]:
    parts = rows[row].split()
    parts[col] = value
    return [*rows[:row], " ".join(parts), *rows[row + 1 :]]


# --- numbers: engine parameters, checked once (AnalogyConfig) -------------------------------------


@pytest.mark.parametrize(
    ("fields", "field"),
    [
        ({"weights": Weights(w_a=float("nan"))}, "w_a"),
        ({"weights": Weights(w_b=float("inf"))}, "w_b"),
        ({"weights": Weights(mu=-0.1)}, "mu"),
        ({"weights": Weights(mu=1e7)}, "mu"),
        ({"slope": 0}, "slope"),
        ({"slope": 2}, "slope"),
        ({"slope": 1_000_000_000_000}, "slope"),
        ({"slope": 3.0}, "slope"),
        ({"band": -5}, "band"),
        ({"band": 10**9}, "band"),
        ({"root": "sideways"}, "root"),
        ({"retime": "yes"}, "retime"),
        ({"align": ""}, "align"),
    ],
)
def test_config_refuses_each_bad_field_by_name(fields, field):
    with pytest.raises(ConfigError) as e:
        AnalogyConfig(**fields)
    assert e.value.field == field
    assert e.value.what.startswith("must")
    assert "\n" not in str(e.value)


def test_config_accepts_the_ends_of_its_ranges():
    for cfg in (
        AnalogyConfig(weights=Weights(0.0, 0.0, 0.0), slope=3, band=0),
        AnalogyConfig(weights=Weights(1e6, 1e6, 1e6), slope=10, band=100_000),
    ):
        assert cfg.weights.w_a in (0.0, 1e6) and cfg.slope in (3, 10)


def test_recipe_wraps_the_engine_check_naming_file_and_field():
    base = {
        "name": "r",
        "examples": {"a": ["style:normal"], "a_prime": ["style:elderly"]},
        "targets": {"tags": ["style:normal"]},
    }
    for engine, field in (({"mu": float("nan")}, "mu"), ({"w_a": float("inf")}, "w_a"), ({"band": -5}, "band")):
        with pytest.raises(RecipeError, match=rf"^recipe my.toml: engine\.{field}: must "):
            parse_recipe({**base, "engine": engine}, "my.toml")
    assert parse_recipe({**base, "engine": {"slope": 4, "band": 20, "mu": 0}}, "ok.toml").config().slope == 4


def test_bad_numbers_on_the_command_line_are_one_line_errors(tmp_path):
    out = tmp_path / "o.bvh"
    files = [_s("walk_normal_001"), _s("walk_elderly_001"), _s("run_normal_001"), "-o", out]
    for flag, expected in (
        (["--weights", "nan,1"], "--weights: w_a must be a finite number"),
        (["--weights", "inf,inf"], "--weights: w_a must be a finite number"),
        (["--weights=1,-2"], "--weights: w_b must be a finite number"),
        (["--prior", "nan"], "--prior: mu must be a finite number"),
        (["--prior", "1e999"], "--prior: mu"),
    ):
        _one_line_error(_mana("analogize", *files, *flag), *expected.split(": ", 1), "got")
    assert not out.exists()
    cat = tmp_path / "cat"
    for flag in (["--workers", "0"], ["--batch-size", "-3"], ["--workers", "nan"]):
        _one_line_error(_mana("enrich", "-c", cat, "--recipe", "r.toml", *flag), flag[0])
    assert not cat.exists()


def test_lengths_too_far_apart_or_too_long_are_refused_not_run_out_of_memory(clip):
    a = clip("walk_normal_001").trim(0, 3)
    with pytest.raises(AnalogyError, match="differ more than 32x"):  # would need slope 50
        analogize(a, a, clip("run_normal_001"))
    # Two unbanded 60 000-frame curves would need ~2.3 GiB of backpointers: refused up front.
    with pytest.raises(AlignmentError, match="GiB"):
        dtw(np.zeros(60_000), np.zeros(60_000))


# --- numbers in recipes: the whole recipe fails at once, before any target -------------------------


@pytest.fixture(scope="module")
def small_catalog(tmp_path_factory) -> Path:
    labels = ("walk_normal_001", "walk_elderly_001", "run_normal_001", "wave-right-hand_normal_001")
    return sample_catalog(tmp_path_factory.mktemp("hostile"), labels).root


RECIPE = """name = "elderly"
[examples]
a = ["content:walk", "style:normal"]
a_prime = ["content:walk", "style:elderly"]
[targets]
tags = ["style:normal"]
exclude = ["content:walk"]
[engine]
"""


@pytest.mark.parametrize(
    "line", ["mu = nan", "w_a = inf", "w_b = -1.0", "band = -5", "slope = 0", "slope = 1000000000000"]
)
def test_recipe_with_a_bad_number_fails_dry_run_at_once(small_catalog, tmp_path, line):
    recipe = tmp_path / "bad.toml"
    recipe.write_text(RECIPE + line + "\n")
    field = line.split()[0]
    p = _mana("enrich", "-c", small_catalog, "--recipe", recipe, "--dry-run")
    _one_line_error(p, str(recipe), f"engine.{field}: must be")
    assert "would compute" not in p.stdout


def test_the_same_recipe_with_good_numbers_plans_its_targets(small_catalog, tmp_path):
    recipe = tmp_path / "good.toml"
    recipe.write_text(RECIPE + "mu = 0.1\nslope = 3\nband = 50\n")
    good = _mana("enrich", "-c", small_catalog, "--recipe", recipe, "--dry-run", "--format", "json")
    assert good.returncode == 0, good.stderr
    assert len(json.loads(good.stdout)["would_compute"]) == 2  # run_normal, wave-right-hand_normal


# --- numbers in BVH files -------------------------------------------------------------------------


def test_bvh_values_offsets_and_frame_time_are_bounded():
    ok = _chain(3, value="1000000")  # ±1e6 is the edge: still read
    assert np.all(parse_bvh(ok).channels == 1e6)
    cases = [
        (_chain(3, value="1e308"), "beyond ±1e+06"),
        (_chain(3, value="-1000000.5"), "beyond ±1e+06"),
        (_chain(3).replace("OFFSET 0 1 0", "OFFSET 0 1e308 0", 1), "OFFSET value '1e308' is beyond"),
        (_chain(3, frame_time="1e300"), "Frame Time '1e300' is outside"),
        (_chain(3, frame_time="1e-300"), "Frame Time '1e-300' is outside"),
        (_chain(3, frame_time="0.00001"), "is outside 0.0001..10 s"),
    ]
    for text, expected in cases:
        with pytest.raises(BvhError, match=re.escape(expected)) as e:
            parse_bvh(text, "x.bvh")
        assert e.value.line is not None  # the line is named
        assert str(e.value).startswith("x.bvh:")
    for ft in ("0.0001", "10"):
        assert parse_bvh(_chain(2, frame_time=ft)).frame_time == float(ft)


def test_bad_numbers_in_files_are_refused_by_name(tmp_path):
    src = _s("run_normal_001")
    bad = {
        "one-huge.bvh": _with_motion(src, edit=lambda r: _set_value(r, 5, 9, "1e308")),
        "all-huge.bvh": _with_motion(src, edit=lambda r: [" ".join(["1e308"] * len(x.split())) for x in r]),
        "slow.bvh": _with_motion(src, frame_time="1e300"),
        "fast.bvh": _with_motion(src, frame_time="1e-300"),
    }
    folder = tmp_path / "in"
    folder.mkdir()
    for name, text in bad.items():
        (folder / name).write_text(text)
    shutil.copy(_s("walk_normal_001"), folder)
    # As B of an analogy: one line naming the file and its line.
    p = _mana(
        "analogize", _s("walk_normal_001"), _s("walk_elderly_001"), folder / "all-huge.bvh", "-o", tmp_path / "o.bvh"
    )
    _one_line_error(p, "all-huge.bvh:", "frame row 1", "beyond")
    # Ingested with a good file: the good one goes in, each bad one is named with its line.
    p = _mana("ingest", "-c", tmp_path / "cat", folder, "--format", "json")
    assert p.returncode == 1, p.stderr
    report = json.loads(p.stdout)
    assert report["added"] == 1
    reasons = {Path(f["path"]).name: f["reason"] for f in report["failures"]}
    assert set(reasons) == set(bad)
    assert reasons["one-huge.bvh"].startswith("line ") and "frame row 6" in reasons["one-huge.bvh"]
    assert "Frame Time '1e300' is outside" in reasons["slow.bvh"]
    assert "Frame Time '1e-300' is outside" in reasons["fast.bvh"]


# --- files: nesting, FIFOs, devices, sizes --------------------------------------------------------


def test_deep_skeletons_are_parsed_without_recursion_and_bounded():
    n = MAX_DEPTH + 1  # the deepest chain accepted: root plus MAX_DEPTH nested joints
    m = parse_bvh(_chain(n), "deep.bvh")
    assert m.skeleton.n_joints == n and list(m.skeleton.parents[:3]) == [-1, 0, 1]
    again = parse_bvh(format_bvh(m))  # the writer walks the tree without recursion too
    assert again.skeleton.names == m.skeleton.names and np.array_equal(again.skeleton.parents, m.skeleton.parents)
    pos = K.positions(m)
    assert pos.shape == (2, n + 1, 3)  # joints, then the End Site
    np.testing.assert_allclose(pos[0, :, 1], np.arange(n + 1))  # each joint 1 unit above its parent
    with pytest.raises(BvhError, match=f"nested more than {MAX_DEPTH} deep"):
        parse_bvh(_chain(1100), "deep.bvh")


def test_joint_count_is_bounded():
    joints = ["HIERARCHY", "ROOT r", "{", "OFFSET 0 0 0", "CHANNELS 3 Xposition Yposition Zposition"]
    for k in range(MAX_JOINTS):  # one more than the limit, all children of the root (shallow)
        joints += [f"JOINT j{k}", "{", "OFFSET 0 1 0", "}"]
    text = "\n".join([*joints, "}", "MOTION", "Frames: 1", "Frame Time: 0.01", "0 0 0"]) + "\n"
    with pytest.raises(BvhError, match=f"more than {MAX_JOINTS} joints"):
        parse_bvh(text, "many.bvh")


def test_a_huge_hierarchy_is_cut_short_not_tokenised_whole():
    # Hundreds of MiB of words before MOTION would be that many Python strings; the reader
    # stops at its limit with a message (and still says "not a BVH file" for junk).
    for text in ("HIERARCHY\n" + "junk " * 300_000, "HIERARCHY " + "x" * 200_000):
        with pytest.raises(BvhError, match="hierarchy too long"):
            parse_bvh(text, "long.bvh")
    with pytest.raises(BvhError, match="not a BVH file"):
        parse_bvh("junk junk\n" * 300_000, "junk.bvh")


def test_oversized_files_are_refused_before_reading(tmp_path):
    big = tmp_path / "big.bvh"
    with open(big, "wb") as f:
        f.truncate(MAX_FILE_BYTES + 1)  # sparse: costs no disk
    with pytest.raises(BvhError, match="larger than the 256 MiB limit"):
        read_bvh(big)


def test_ingest_reports_hostile_files_and_commits_the_good_ones(tmp_path):
    folder = tmp_path / "in"
    folder.mkdir()
    for label in ("walk_normal_001", "run_normal_001"):
        shutil.copy(_s(label), folder)
    (folder / "deep.bvh").write_text(_chain(1100))
    os.mkfifo(folder / "x.bvh")
    (folder / "zero.bvh").symlink_to("/dev/zero")
    (folder / "loop.bvh").symlink_to(folder / "loop.bvh")
    (folder / "dir.bvh").mkdir()  # a folder named like a file is walked into, not read
    shutil.copy(_s("walk_elderly_001"), folder / os.fsdecode(b"\xff-latin1.bvh"))  # not UTF-8
    expected = {
        "\\xff-latin1.bvh": "file name is not valid UTF-8",
        "deep.bvh": "nested more than",
        "x.bvh": "a FIFO, not a regular file",
        "zero.bvh": "a character device, not a regular file",
        "loop.bvh": "unreadable",
    }
    for workers in ("1", "2"):  # in this process, and in parser processes
        cat = tmp_path / f"cat{workers}"
        p = _mana("ingest", "-c", cat, folder, "--workers", workers, "--format", "json", timeout=90)
        assert p.returncode == 1, p.stderr
        assert "Traceback" not in p.stderr
        report = json.loads(p.stdout)
        assert report["added"] == 2
        reasons = {Path(f["path"]).name: f["reason"] for f in report["failures"]}
        assert set(reasons) == set(expected)
        for name, text in expected.items():
            assert text in reasons[name], reasons[name]
        assert len(Catalog(cat).table()) == 2
    # Named directly, a FIFO is refused as well, at once, in one line whatever its name.
    fifo = folder / "two\nlines.bvh"
    os.mkfifo(fifo)
    p = _mana("analogize", fifo, fifo, fifo, "-o", tmp_path / "o.bvh", timeout=30)
    _one_line_error(p, "two\\nlines.bvh: a FIFO")


def _dying_pool(workers: int) -> ProcessPoolExecutor:
    # Every worker exits as it starts: the pool breaks as a worker killed by the OOM killer does.
    return ProcessPoolExecutor(workers, mp_context=get_context("spawn"), initializer=functools.partial(os._exit, 3))


def _pool(workers: int) -> ProcessPoolExecutor:
    return ProcessPoolExecutor(workers, mp_context=get_context("spawn"))


def test_a_dead_parser_process_costs_only_its_files():
    paths = [_s("walk_normal_001"), _s("run_normal_001"), _s("walk_elderly_001")]
    # The first pool breaks; the lost chunk is parsed again file by file, the rest in a new pool.
    pools = iter([_dying_pool, _pool, _pool, _pool])
    results = list(parse_in_processes(paths, lambda n: next(pools)(n), workers=1, chunk=2))
    assert [r[0] for r in results] == paths
    assert all(m is not None and err is None for _, m, err in results)
    assert results[1][1].n_frames == read_bvh(paths[1]).n_frames
    # Parsers that always die: every file is reported, and the batch still ends.
    results = list(parse_in_processes(paths[:2], _dying_pool, workers=1, chunk=2))
    assert [(r[0], r[1]) for r in results] == [(p, None) for p in paths[:2]]
    assert all("parser process died" in r[2] for r in results)


# --- a one-frame clip (a rest pose) ----------------------------------------------------------------


def test_rest_pose_analogy_keeps_one_frame(tmp_path):
    rest = tmp_path / "rest.bvh"
    rest.write_text(_with_motion(_s("run_normal_001"), frames=1))
    out = tmp_path / "out.bvh"
    p = _mana("analogize", rest, rest, rest, "-o", out, "--format", "json", timeout=120)
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout)["frames"] == {"b": 1, "b_prime": 1}
    b, b_prime = read_bvh(rest), read_bvh(out)
    assert b_prime.n_frames == 1
    np.testing.assert_allclose(b_prime.channels, b.channels, atol=1e-9)  # A : A :: B gives B


def test_a_clip_without_frames_is_a_one_line_error(tmp_path):
    empty = tmp_path / "empty.bvh"
    empty.write_text(_with_motion(_s("run_normal_001"), frames=0))
    p = _mana("analogize", _s("walk_normal_001"), _s("walk_elderly_001"), empty, "-o", tmp_path / "o.bvh")
    _one_line_error(p, "empty.bvh: has no frames")


# --- control characters in names, and files that are not BVH ---------------------------------------


def _with_joint_name(src: Path, suffix: str) -> str:
    """A sample file's text with ``suffix`` appended to its first JOINT's name."""
    lines = src.read_text().split("\n")
    k = next(i for i, line in enumerate(lines) if line.strip().startswith("JOINT"))
    lines[k] += suffix
    return "\n".join(lines)


def test_a_control_character_in_a_joint_name_fails_its_file_alone(tmp_path):
    folder = tmp_path / "in"
    folder.mkdir()
    good = ("walk_normal_001", "run_normal_001", "walk_elderly_001")
    for label in good:
        shutil.copy(_s(label), folder)
    (folder / "nul.bvh").write_text(_with_joint_name(_s("run_elderly_001"), "\x00x"))
    (folder / "esc.bvh").write_text(_with_joint_name(_s("run_active_001"), "\x1b[2J"))
    cat = tmp_path / "cat"
    p = _mana("ingest", "-c", cat, folder, "--workers", "1", "--format", "json", timeout=90)
    assert p.returncode == 1, p.stderr
    assert "Traceback" not in p.stderr
    report = json.loads(p.stdout)
    assert report["added"] == len(good)  # the commit is not reached by the bad names
    reasons = {Path(f["path"]).name: f["reason"] for f in report["failures"]}
    assert set(reasons) == {"nul.bvh", "esc.bvh"}
    assert reasons["nul.bvh"].startswith("line ") and "control character '\\x00'" in reasons["nul.bvh"]
    assert "control character '\\x1b'" in reasons["esc.bvh"]
    assert sorted(Catalog(cat).table().column("name").to_pylist()) == sorted(f"dataset-2_{g}" for g in good)
    # Named directly, it is refused in one line naming the file and the line; nothing is written.
    out = tmp_path / "o.bvh"
    p = _mana("analogize", _s("run_normal_001"), folder / "nul.bvh", folder / "nul.bvh", "-o", out)
    _one_line_error(p, "nul.bvh:", "joint name 'Hips\\x00x' has a control character '\\x00'")
    assert not out.exists()


def test_a_control_character_in_a_file_name_is_refused_where_it_is_read(tmp_path):
    folder = tmp_path / "in"
    folder.mkdir()
    shutil.copy(_s("walk_normal_001"), folder)
    shutil.copy(_s("run_normal_001"), folder / "two\nlines.bvh")
    shutil.copy(_s("walk_elderly_001"), folder / "red\x1b[31m.bvh")
    cat = tmp_path / "cat"
    p = _mana("ingest", "-c", cat, folder, "--format", "json", timeout=90)
    assert p.returncode == 1, p.stderr
    report = json.loads(p.stdout)
    assert report["added"] == 1
    reasons = {Path(f["path"]).name: f["reason"] for f in report["failures"]}
    assert reasons == {
        "two\\nlines.bvh": "file name has a control character '\\n' (rename the file)",
        "red\\x1b[31m.bvh": "file name has a control character '\\x1b' (rename the file)",
    }
    assert Catalog(cat).table().column("name").to_pylist() == ["dataset-2_walk_normal_001"]
    # The table form prints each failure on its own line, escaped.
    p = _mana("ingest", "-c", tmp_path / "cat2", folder, timeout=90)
    assert p.returncode == 1 and "\x1b" not in p.stdout
    assert [line.split()[0] for line in p.stdout.splitlines() if "control character" in line] == [
        str(folder / "red\\x1b[31m.bvh"),
        str(folder / "two\\nlines.bvh"),
    ]
    with pytest.raises(BvhError, match=r"two\\nlines\.bvh: file name has a control character"):
        read_bvh(folder / "two\nlines.bvh")


@pytest.mark.parametrize(
    "content", ["root:x:0:0:root:/root:/bin/bash\n", "SECRET-TOKEN-1234\nHIERARCHY\n", "\x00" * 64]
)
def test_a_file_that_is_not_bvh_is_refused_without_quoting_it(tmp_path, content):
    other = tmp_path / "other.txt"
    other.write_text(content)
    link = tmp_path / "passwd.bvh"
    link.symlink_to(other)
    with pytest.raises(BvhError) as e:
        read_bvh(link)
    assert str(e.value) == f"{link}:1: not a BVH file (no HIERARCHY header)"
    # The real one, by way of the command line: refused in one line that quotes none of it.
    passwd = tmp_path / "etc.bvh"
    passwd.symlink_to("/etc/passwd")
    p = _mana("analogize", passwd, passwd, passwd, "-o", tmp_path / "o.bvh")
    _one_line_error(p, "etc.bvh:1: not a BVH file (no HIERARCHY header)")
    assert "root" not in p.stderr.replace(str(tmp_path), "")


# --- recipe files that are not recipes ------------------------------------------------------------


def _deep_recipes(folder: Path, depth: int = 5000) -> list[Path]:
    """Recipes nested ``depth`` deep: table headers, dotted keys, arrays and inline tables."""
    texts = {
        "headers.toml": "[" + ".".join(["a"] * depth) + "]\nx = 1\n",
        "dotted.toml": RECIPE.replace("[engine]\n", "") + "[output]\n" + ".".join(["a"] * depth) + " = 1\n",
        "arrays.toml": "a = " + "[" * depth + "]" * depth + "\n",
        "inline.toml": "a = " + "{b = " * depth + "1" + "}" * depth + "\n",
    }
    for name, text in texts.items():
        (folder / name).write_text(text)
    return [folder / name for name in texts]


def test_deeply_nested_recipes_are_one_line_errors(tmp_path):
    for path in _deep_recipes(tmp_path):
        with pytest.raises(RecipeError) as e:
            load_recipe(path)
        assert str(e.value) == f"recipe {path}: tables or arrays nested more than {MAX_RECIPE_DEPTH} deep"
    # A dict as deep, given as an ad-hoc recipe, is refused the same way, before it is walked.
    deep: dict = {"x": 1}
    for _ in range(5000):
        deep = {"a": deep}
    with pytest.raises(RecipeError, match="nested more than"):
        parse_recipe({"name": "deep", "description": deep}, "deep")


def test_recipe_files_that_are_not_text_files_are_refused_in_one_line(small_catalog, tmp_path):
    latin = tmp_path / "latin.toml"
    latin.write_bytes(RECIPE.replace("elderly", "caf\xe9").encode("latin-1"))
    big = tmp_path / "big.toml"
    with open(big, "wb") as f:
        f.truncate(MAX_RECIPE_BYTES + 1)  # sparse: costs no disk
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    cases = {
        latin: "not UTF-8 text (byte 11 is 0xe9)",
        big: "larger than the 1 MiB limit for a recipe",
        fifo: "a FIFO, not a regular file",  # opened without waiting for a writer
        Path("/dev/zero"): "a character device, not a regular file",  # not read until memory runs out
        tmp_path: "a folder, not a regular file",
        tmp_path / "missing.toml": "cannot read (No such file or directory)",
    }
    for path, what in cases.items():
        p = _mana("enrich", "-c", small_catalog, "--recipe", path, "--dry-run", timeout=30)
        _one_line_error(p, f"recipe {path}: {what}")


def test_a_broken_recipe_file_stops_only_itself_in_a_nightly(tmp_path, warm_prefect):
    folder = tmp_path / "in"
    folder.mkdir()
    for label in ("walk_normal_001", "walk_elderly_001", "run_normal_001"):
        shutil.copy(_s(label), folder)
    cat = tmp_path / "cat"
    assert _mana("ingest", "-c", cat, folder, timeout=90).returncode == 0
    warm_prefect(cat)  # a first run's Prefect start is not what is tested here
    recipes = tmp_path / "recipes"
    recipes.mkdir()
    runs = RECIPE.replace('tags = ["style:normal"]\nexclude = ["content:walk"]', 'tags = ["content:run"]')
    (recipes / "good.toml").write_text(runs)
    (recipes / "b-latin.toml").write_bytes(b'name = "caf\xe9"\n')
    (recipes / "a-deep.toml").write_text("a = " + "[" * 5000 + "]" * 5000 + "\n")
    (recipes / "c\nfile.toml").write_text('name = "x"\n')
    os.mkfifo(recipes / "d-fifo.toml")
    p = _mana("nightly", "-c", cat, "--recipes", recipes, "--runner", "threads", timeout=300)
    assert p.returncode == 1, p.stderr[-3000:]
    assert "Traceback" not in p.stderr
    lines = p.stdout.splitlines()
    assert [line for line in lines if line.startswith("broken recipe")] == [
        f"broken recipe {recipes}/a-deep.toml: recipe {recipes}/a-deep.toml: tables or arrays nested more than 16 deep",
        f"broken recipe {recipes}/b-latin.toml: recipe {recipes}/b-latin.toml: not UTF-8 text (byte 11 is 0xe9)",
        f"broken recipe {recipes}/c\\nfile.toml: recipe {recipes}/c\\nfile.toml: examples: required table"
        " ([examples] with a/a_prime or pairs)",
        f"broken recipe {recipes}/d-fifo.toml: recipe {recipes}/d-fifo.toml: a FIFO, not a regular file",
    ]
    # Its recipe sets no style: tag, so its B' has no style score and the line says none.
    assert lines[-1] == "nightly: 1 computed, 0 failed, 0 with warnings, 4 broken recipe(s)"
    assert any(line.startswith("recipe elderly: 1 computed") for line in lines)


def test_a_recipe_name_or_tag_with_a_control_character_is_refused_escaped(small_catalog, tmp_path):
    for name, shown_as in (("ab\ncd", "'ab\\ncd'"), ("\x1b[2J" + "x" * 10_000, "'\\x1b[2Jxxx")):
        p = _mana("enrich", "-c", small_catalog, "--name", name, "--a", "c1", "--a-prime", "c2", "--target-tag", "k:v")
        _one_line_error(p, f"recipe {shown_as}", f"name: {shown_as}", "is not a recipe name")
        assert len(p.stderr) < 400 and "\x1b" not in p.stderr  # cut short, escaped
    recipe = tmp_path / "two\nlines.toml"
    recipe.write_text(RECIPE.replace('tags = ["style:normal"]', 'tags = ["style:normal\\u0007"]'))
    p = _mana("enrich", "-c", small_catalog, "--recipe", recipe, "--dry-run")
    _one_line_error(p, f"recipe {tmp_path}/two\\nlines.toml: targets.tags: tag 'style:normal\\x07' has a control")


# --- a label pattern that backtracks without end ------------------------------------------------


def test_a_label_pattern_that_backtracks_without_end_is_a_one_line_error(tmp_path):
    folder = tmp_path / "in"
    folder.mkdir()
    shutil.copy(_s("walk_normal_001"), folder)
    shutil.copy(_s("run_normal_001"), folder / ("a" * 60 + ".bvh"))  # ~2**60 ways to split under re
    cat = tmp_path / "cat"
    p = _mana("ingest", "-c", cat, folder, "--label-pattern", "(?P<x>(a|aa)+)b", timeout=60)
    _one_line_error(p, "label pattern '(?P<x>(a|aa)+)b' takes more than 1 s to match 'aaaa", "simplify it")
    assert len(Catalog(cat).table()) == 0  # refused before anything was parsed or committed
    # The nested repeat of the classic example finishes at once, and so does a good pattern.
    for pattern, tags in (("(?P<x>(a+)+)b", set()), ("(?P<x>a+)", {"x:" + "a" * 60})):
        p = _mana("ingest", "-c", tmp_path / pattern, folder, "--label-pattern", pattern, "--format", "json")
        assert p.returncode == 0, p.stderr
        rows = Catalog(tmp_path / pattern).table().to_pylist()
        assert {t for r in rows for t in r["tags"] if t.startswith("x:")} == tags
