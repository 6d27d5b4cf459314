"""Speed of `analogize` and of `mana analogize` on real clips (run by hand).

1. `analogize` on real 22-joint Bandai clips (walk : styled walk :: B, B of ~100–300 frames),
   fresh Motion objects every call (nothing memoised across calls), one thread: median ms per
   call and per stage.
2. `mana analogize` as a whole process (import, read three BVH files, analogize, write):
   median wall time over several runs, numba's on-disk cache warm.

    .venv/bin/python bench/bench_analogize.py
"""

from __future__ import annotations

import one_core  # noqa: F401  (one core each for numpy, BLAS and numba: before numpy)

# isort: split
import os
import platform  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from machine import cpu_model  # noqa: E402
from quadruples import sample_path  # noqa: E402

from engine.analogy import analogize  # noqa: E402
from engine.bvh import read_bvh  # noqa: E402

CASES = [
    ("walk_normal_001", "walk_masculine_001", "walk-turn-left_normal_001"),  # B 102 frames
    ("walk_normal_001", "walk_elderly_001", "wave-right-hand_normal_001"),  # B 187 frames
    ("walk_normal_001", "walk_exhausted_001", "walk_normal_002"),  # B 265 frames
]


def machine() -> str:
    return f"{cpu_model()}, {os.cpu_count()} cores, Python {platform.python_version()}, {platform.system()}"


def bench_engine(repeats: int = 15) -> None:
    print("| A : A' :: B | frames A, A', B | median ms | represent | align+warp | fit+transform | retime |")
    print("|---|---|---|---|---|---|---|")
    for a_l, ap_l, b_l in CASES:
        a, ap, b = (read_bvh(sample_path(x)) for x in (a_l, ap_l, b_l))
        analogize(a.copy(), ap.copy(), b.copy())  # compile / warm caches
        total, stages = [], []
        for _ in range(repeats):
            t0 = time.perf_counter()
            r = analogize(a.copy(), ap.copy(), b.copy())
            total.append((time.perf_counter() - t0) * 1e3)
            stages.append(r.diagnostics.stage_ms)
        med = {k: float(np.median([s[k] for s in stages])) for k in stages[0]}
        print(
            f"| {a_l} : {ap_l} :: {b_l} | {a.n_frames}, {ap.n_frames}, {b.n_frames} | {np.median(total):.1f} | "
            + " | ".join(f"{med[k]:.1f}" for k in ("represent", "align_warp", "fit_transform", "retime"))
            + " |"
        )


def bench_cli(repeats: int = 5) -> None:
    a, ap, b = (sample_path(x) for x in CASES[0])
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [str(ROOT / ".venv" / "bin" / "mana"), "analogize", str(a), str(ap), str(b), "-o", f"{tmp}/o.bvh"]
        subprocess.run(cmd, check=True, capture_output=True)  # warm numba's on-disk cache
        walls = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, capture_output=True)
            walls.append(time.perf_counter() - t0)
    print(f"\n`mana analogize` whole process ({CASES[0][2]}): median {np.median(walls):.2f} s wall over {repeats} runs")


if __name__ == "__main__":
    print(f"machine: {machine()}; date: {time.strftime('%Y-%m-%d')}\n")
    bench_engine()
    bench_cli()
