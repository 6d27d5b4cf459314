"""Where the report's warnings start: the distribution of fit residual, B'/B length ratio and
cleanup's largest joint change over good analogies on data_samples/ (run by hand).

Good analogies: A = C_normal_001, A' = C_S_001 for every content C and style S the Bandai
samples hold, applied (default AnalogyConfig) to B = every other content's normal take.

    .venv/bin/python bench/report_thresholds.py
"""

from __future__ import annotations

import os
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from machine import cpu_model  # noqa: E402

from engine.analogy import analogize  # noqa: E402
from engine.bvh import read_bvh  # noqa: E402
from engine.errors import AnalogyError  # noqa: E402
from engine.flags import FIT_RESIDUAL_WARN, JOINT_CHANGE_WARN, LENGTH_RATIO_WARN  # noqa: E402

SAMPLES = ROOT / "data_samples" / "bandai"


def main() -> None:
    t0 = time.perf_counter()
    files = {p.stem.removeprefix("dataset-2_"): p for p in sorted(SAMPLES.glob("*.bvh"))}
    parts = {k: k.rsplit("_", 2) for k in files}  # content, style, take
    pairs = [
        (k, f"{c}_{s}_{t}")
        for k, (c, s0, t) in parts.items()
        if s0 == "normal" and t == "001"
        for s in sorted({p[1] for p in parts.values() if p[0] == c and p[1] != "normal" and p[2] == t})
    ]
    targets = [k for k, (c, s, t) in parts.items() if s == "normal"]
    clips = {k: read_bvh(p) for k, p in files.items()}
    rows = []
    for a, ap in pairs:
        for b in targets:
            if parts[b][0] == parts[a][0]:
                continue
            try:
                d = analogize(clips[a], clips[ap], clips[b]).diagnostics
            except AnalogyError as e:
                print(f"skipped {a}:{ap} -> {b}: {e}", file=sys.stderr)
                continue
            rows.append((a, ap, b, d.fit_residual, d.length_ratio, d.cleanup_max_joint_change))
    print("## Report warning thresholds (bench/report_thresholds.py)\n")
    print(f"{datetime.now(UTC):%Y-%m-%d %H:%M UTC}, {cpu_model()} ({os.cpu_count()} cores), "
          f"{time.perf_counter() - t0:.0f} s. {len(pairs)} good pairs x other contents' normal takes = "
          f"{len(rows)} analogies, default AnalogyConfig.\n")
    print("| metric | min | median | p90 | p99 | max | largest case |")
    print("|---|---|---|---|---|---|---|")
    for col, name in ((3, "fit_residual"), (4, "length_ratio"), (5, "cleanup_max_joint_change (deg)")):
        v = np.array([r[col] for r in rows])
        q = np.quantile(v, [0, 0.5, 0.9, 0.99, 1])
        worst = rows[int(np.argmax(v))]
        print(f"| {name} | " + " | ".join(f"{x:.3g}" for x in q) + f" | {worst[0]} : {worst[1]} -> {worst[2]} |")
    fr, lr, jc = (np.array([r[k] for r in rows]) for k in (3, 4, 5))
    lo, hi = LENGTH_RATIO_WARN
    n = len(rows)
    print(
        "\nWarned by the report's thresholds: "
        f"fit_residual > {FIT_RESIDUAL_WARN:g}: {int((fr > FIT_RESIDUAL_WARN).sum())}/{n}; "
        f"length_ratio outside {lo:g}-{hi:g}: {int(((lr < lo) | (lr > hi)).sum())}/{n}; "
        f"cleanup_max_joint_change >= {JOINT_CHANGE_WARN:g} deg: {int((jc >= JOINT_CHANGE_WARN).sum())}/{n}."
    )


if __name__ == "__main__":
    main()
