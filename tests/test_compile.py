"""The compiled-at-install path (engine/compile.py): after `python -m engine.compile`, which the
Makefile's install rule runs, a fresh process's first analogy compiles no numba kernel.

Real processes on the sample clips, judged by numba's own counts (``dispatcher.stats``) and by
the cache files, not by time.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BANDAI = ROOT / "data_samples" / "bandai"

# The demo's analogy (Makefile): A'->A at slope 3 (a constant-slope kernel), A->B widened to
# slope 5 (the any-slope kernel), the fit's banded solve and the footskate cleanup's IK; then
# the score's plain DTW.
FIRST_ANALOGY = f"""
import json
from engine.analogy import analogize
from engine.bvh import read_bvh
from engine.compile import cache_stats
from engine.metrics import pose_distance

names = ("walk_normal_001", "walk_elderly_001", "run_normal_001")
a, ap, b = (read_bvh("{BANDAI}/dataset-2_" + n + ".bvh") for n in names)
r = analogize(a, ap, b)
pose_distance(r.motion, b)
print(json.dumps({{"stats": cache_stats(), "slopes": r.diagnostics.slopes}}))
"""


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(ROOT)}


def _cache_files(paths: set[str]) -> dict[str, tuple[int, int]]:
    """Every numba cache file (index and code) in ``paths``: name -> (size, mtime in ns)."""
    out = {}
    for p in paths:
        for f in Path(p).glob("*.nb[ic]"):
            st = f.stat()
            out[str(f)] = (st.st_size, st.st_mtime_ns)
    return out


@pytest.fixture(scope="module")
def warmed() -> set[str]:
    """The warm-up as `make` runs it (nothing to compile unless an engine file changed since);
    returns the folders the engine's kernels are cached in."""
    r = subprocess.run([sys.executable, "-m", "engine.compile"], env=_env(), cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    from engine.compile import dispatchers

    return {d.stats.cache_path for d in dispatchers().values()}


def test_a_fresh_processes_first_analogy_compiles_nothing_after_the_warm_up(warmed):
    before = _cache_files(warmed)
    r = subprocess.run([sys.executable, "-c", FIRST_ANALOGY], env=_env(), cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.splitlines()[-1])
    assert sorted(set(out["slopes"].values())) == [3, 5]  # both kinds of DTW kernel ran
    stats = out["stats"]
    assert {n: s["misses"] for n, s in stats.items() if s["misses"]} == {}
    loaded = {n for n, s in stats.items() if s["hits"]}
    expected = {"align.dtw_kernel(2)", "align._banded_dp", "align._traceback", "align._plain_kernel",
                "align._plain_traceback", "model._solve_banded_spd", "ik.solve_legs"}  # fmt: skip
    assert loaded == expected
    assert _cache_files(warmed) == before  # nothing written: a compile would have saved its code


def test_the_warm_up_caches_every_kernel_of_the_engine(warmed):
    """Every dispatcher of the engine has its cache index (a kernel only other kernels call is
    compiled, and cached, with its caller), so none is left to a user's first call."""
    from engine.compile import dispatchers

    files = _cache_files(warmed)
    missing = []
    for name, d in dispatchers().items():
        func = d.py_func.__qualname__.replace("<locals>", "locals")
        stem = f"{Path(d.py_func.__code__.co_filename).stem}.{func}-{d.py_func.__code__.co_firstlineno}."
        if not any(Path(f).name.startswith(stem) and f.endswith(".nbi") for f in files):
            missing.append(name)
    assert missing == []
