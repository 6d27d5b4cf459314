"""Speed of the footskate cleanup (§3.7) and its share of a full `analogize` (run by hand).

For real Bandai quadruples (walk : styled walk :: B, B of ~100–300 frames) and one thread:

1. `analogize` with cleanup on (the default) and off, fresh Motion objects every call: median
   ms per call, and the "cleanup" stage (contacts on B, foot metrics before and after, IK).

Times are CPU time of this process (``time.process_time``; everything runs on one thread), so
that other jobs on a shared machine do not inflate them. The cleanup stage's share is its wall
time (``Diagnostics.stage_ms["cleanup"]``) over the wall time of the same call, median.
2. `engine.footskate.cleanup` alone on the raw B' (fresh Motion, so its forward kinematics is
   counted): median ms, and ms per 300 frames.
3. The same on the 120 fps CMU clip (994 frames) with its own contacts.

    .venv/bin/python bench/bench_footskate.py
"""

from __future__ import annotations

import one_core  # noqa: F401  (one core each for numpy, BLAS and numba: before numpy)

# isort: split
import os
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from bench_analogize import machine  # noqa: E402
from quadruples import sample_path  # noqa: E402

from engine.analogy import analogize  # noqa: E402
from engine.bvh import read_bvh  # noqa: E402
from engine.config import AnalogyConfig  # noqa: E402
from engine.contacts import detect_contacts, estimate_ground, find_feet, retime_contacts  # noqa: E402
from engine.footskate import cleanup  # noqa: E402

CASES = [
    ("walk_normal_001", "walk_masculine_001", "walk-turn-left_normal_001"),  # B 102 frames
    ("walk_normal_001", "walk_elderly_001", "run_elderly_001"),  # B 237 frames
    ("walk_normal_001", "walk_exhausted_001", "walk_normal_002"),  # B 265 frames
    ("walk_normal_001", "walk_elderly_001", "walk_exhausted_001"),  # B 289 frames
]


def _median_ms(fn, repeats: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeats):
        t0 = time.process_time()
        out = fn()
        times.append((time.process_time() - t0) * 1e3)
    return float(np.median(times)), out


def _case(a_l: str, ap_l: str, b_l: str, repeats: int) -> str:
    a, ap, b = (read_bvh(sample_path(x)) for x in (a_l, ap_l, b_l))

    def full(cfg: AnalogyConfig = AnalogyConfig()):  # noqa: B008 (a frozen dataclass)
        return analogize(a.copy(), ap.copy(), b.copy(), cfg)

    full()  # compile / warm caches
    cpu, shares = [], []
    for _ in range(repeats):
        t0, w0 = time.process_time(), time.perf_counter()
        r = full()
        cpu.append((time.process_time() - t0) * 1e3)
        shares.append(r.diagnostics.stage_ms["cleanup"] / ((time.perf_counter() - w0) * 1e3))
    off, raw = _median_ms(lambda: full(AnalogyConfig(cleanup=False)), repeats)
    feet = find_feet(b.skeleton)
    contacts = retime_contacts(detect_contacts(b, feet, estimate_ground(b, feet)), raw.retiming.b_of_b_prime)
    alone, _ = _median_ms(lambda: cleanup(raw.motion.copy(), contacts), repeats)
    d, n = r.diagnostics, raw.motion.n_frames
    return (
        f"| {a_l} : {ap_l} :: {b_l} | {b.n_frames}, {n} | {np.median(cpu):.1f} | {off:.1f} | "
        f"{100 * np.median(shares):.0f}% | {alone:.1f} | {alone * 300 / n:.1f} | "
        f"{d.foot_slide_before:.2f} → {d.foot_slide_after:.3f} |"
    )


def bench(repeats: int = 15) -> None:
    print(
        "| A : A' :: B | frames B, B' | analogize ms (cleanup on) | analogize ms (off) | "
        "cleanup stage's share of analogize | `cleanup()` ms | `cleanup()` ms per 300 frames | "
        "slide before → after (cm/contact frame) |"
    )
    print("|---|---|---:|---:|---:|---:|---:|---|")
    for case in CASES:
        print(_case(*case, repeats))
    cmu = read_bvh(ROOT / "data_samples" / "cmu" / "131_01.bvh")
    contacts = detect_contacts(cmu)
    cleanup(cmu, contacts)
    alone, _ = _median_ms(lambda: cleanup(cmu.copy(), contacts), max(3, repeats // 3))
    print(
        f"\nCMU 131_01 (120 fps, {cmu.n_frames} frames, {contacts.n_contacts} contacts): `cleanup()` {alone:.1f} ms, "
        f"{alone * 300 / cmu.n_frames:.1f} ms per 300 frames"
    )


if __name__ == "__main__":
    print(f"machine: {machine()}; date: {time.strftime('%Y-%m-%d %H:%M')}; load {os.getloadavg()[0]:.1f}\n")
    bench()
    print(f"\nload average after: {os.getloadavg()[0]:.1f}")
