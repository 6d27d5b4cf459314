"""Choose the default fit weights by measurement (NOTES 17).

For every quadruple with captured truth in data_samples/ (bench/quadruples.py), and every
(w_a = w_b, mu) on a grid, make B' and score gain = d(B, truth) / d(B', truth) with
engine.metrics.pose_distance. Prints a table of the geometric-mean gain per setting, best first,
and the per-quadruple gains of the best. Run by hand:

    .venv/bin/python bench/tune_weights.py
"""

from __future__ import annotations

import itertools
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from quadruples import QUADRUPLES, sample_path  # noqa: E402

from engine.analogy import AnalogyConfig, analogize  # noqa: E402
from engine.bvh import read_bvh  # noqa: E402
from engine.metrics import pose_distance  # noqa: E402
from engine.model import Weights  # noqa: E402


def main() -> None:
    clips = {q: read_bvh(sample_path(q)) for quad in QUADRUPLES for q in quad}
    base = {quad: pose_distance(clips[quad[2]], clips[quad[3]]) for quad in QUADRUPLES}
    rows = []
    settings = [("offset", None)] + [
        ("full", Weights(w, w, mu)) for w, mu in itertools.product([0.5, 2.0, 8.0, 32.0], [0.0, 0.1, 1.0, 10.0])
    ]
    for kind, w in settings:
        cfg = AnalogyConfig(model=kind) if w is None else AnalogyConfig(weights=w)
        gains = []
        for quad in QUADRUPLES:
            a, ap, b, truth = (clips[q] for q in quad)
            out = analogize(a, ap, b, cfg).motion
            gains.append(base[quad] / pose_distance(out, truth))
        label = "offset (a=1, b const)" if w is None else f"w_a=w_b={w.w_a:g} mu={w.mu:g}"
        rows.append((float(np.exp(np.mean(np.log(gains)))), label, gains))
    rows.sort(key=lambda r: -r[0])
    print("| setting | geo-mean gain | " + " | ".join(q[2] + "→" + q[1].split("_")[1] for q in QUADRUPLES) + " |")
    print("|---|---|" + "---|" * len(QUADRUPLES))
    for g, label, gains in rows:
        print(f"| {label} | {g:.3f} | " + " | ".join(f"{x:.3f}" for x in gains) + " |")


if __name__ == "__main__":
    main()
