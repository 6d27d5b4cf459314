"""Does the catalog's style score (catalog/style_score.py) agree with the quality benchmark's
"style recognised" (bench/quality.py)?

    .venv/bin/python bench/bench_style_score.py              # every held-out case, write RESULTS
    .venv/bin/python bench/bench_style_score.py --every 4 --no-write   # a quarter of them, print only

For bench/quality.py's held-out cases (neutral → style and style → style), B' is made with the
engine's defaults (``VARIANTS["defaults"]``) and judged twice: recognised when the benchmark's
classifier (trained on the tuning half's captures, each centred by its neutral take) names the
target style; ``style_score > 0.5`` by the catalog's classifier (``catalog.style_score.build``
on the same tuning-half captures, tagged as ingest tags them: content, style, take), scored
from B's style to the target's. Agreement is the share of cases where the two say the same.
The truth (the captured target-style take) and B itself are scored too, as a check of the
ends of the scale (≈ 1 and 0).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from multiprocessing import get_context
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from machine import cpu_model, write_section  # noqa: E402
from quality import (  # noqa: E402
    DATA,
    VARIANTS,
    Case,
    StyleClassifier,
    _die_with_parent,
    cases,
    clip,
    config_of,
    style_features,
    tuning_clips,
)

from catalog.schema import STYLE_SCORE_VERSION  # noqa: E402
from catalog.style_score import StyleModel, build  # noqa: E402
from engine.analogy import analogize  # noqa: E402

HEADING = "## Style score against \"style recognised\" (bench/bench_style_score.py, generated)"
MODEL: StyleModel | None = None  # the catalog's classifier, made before the workers fork
BENCH: StyleClassifier | None = None


def catalog_model(train: list[str]) -> StyleModel:
    """``catalog.style_score.build`` on the benchmark's tuning captures, grouped by content and take."""
    parts = [n.rsplit("_", 2) for n in train]
    model = build([clip(n) for n in train], [s for _, s, _ in parts], [f"{c}/{u}" for c, _, u in parts], train)
    assert model is not None
    return model


def one(case: Case) -> dict:
    """A case's B' (engine defaults) judged by both classifiers; the truth and B by the score."""
    assert MODEL is not None and BENCH is not None
    b = clip(case.b)
    content, style_b, take = case.b.rsplit("_", 2)
    bp = analogize(clip(case.a), clip(case.a_prime), b, config_of(VARIANTS["defaults"])).motion
    f_b = MODEL.of(b)

    def score(name_or_motion) -> float | None:
        m = clip(name_or_motion) if isinstance(name_or_motion, str) else name_or_motion
        return MODEL.score(MODEL.of(m), f_b, style_b, case.target)

    return {
        "kind": case.kind,
        "recognised": BENCH.predict(style_features(bp), content, int(take)) == case.target,
        "score": score(bp),
        "truth": score(case.truth),
        "b": score(b),
    }


def main(argv: list[str] | None = None) -> int:
    global MODEL, BENCH
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--every", type=int, default=1, help="take every Nth held-out case (a fast subset)")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--no-write", action="store_true")
    args = p.parse_args(argv)
    if not DATA.is_dir():
        print(f"no data at {DATA}", file=sys.stderr)
        return 2
    every = cases()
    held = [c for c in every if c.half == "held"][:: args.every]
    train = tuning_clips(every)
    t0 = time.perf_counter()
    MODEL, BENCH = catalog_model(train), StyleClassifier(train)
    with get_context("fork").Pool(args.jobs, initializer=_die_with_parent) as pool:
        recs = pool.map(one, held, chunksize=4)
    seconds = time.perf_counter() - t0
    lines = ["| cases | n | agreement | recognised | style_score > 0.5 | median style_score | "
             "truth > 0.5 | median truth | median B |", "|---|---|---|---|---|---|---|---|---|"]
    for kind in ("neutral", "style", "all"):
        r = [x for x in recs if kind in ("all", x["kind"])]
        if not r:
            continue
        s = np.array([x["score"] for x in r], dtype=float)
        rec = np.array([x["recognised"] for x in r])
        truth = np.array([x["truth"] for x in r], dtype=float)
        lines.append(
            f"| {kind} | {len(r)} | {np.mean((s > 0.5) == rec):.0%} | {rec.mean():.0%} | {np.mean(s > 0.5):.0%} | "
            f"{np.median(s):.2f} | {np.mean(truth > 0.5):.0%} | {np.median(truth):.2f} | "
            f"{np.median([x['b'] for x in r]):.2f} |"
        )
    command = "bench/bench_style_score.py" + (f" {' '.join(argv or sys.argv[1:])}" if (argv or sys.argv[1:]) else "")
    head = (
        f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {cpu_model()}, {os.cpu_count()} cores (shared), "
        f"style score version {STYLE_SCORE_VERSION}, {seconds:.0f} s. Command: `.venv/bin/python {command}`. "
        "Held-out cases of bench/quality.py, B' by the engine's defaults; both classifiers trained on the tuning "
        "half's captures. Agreement: the share of cases where `style_score > 0.5` says what the benchmark's "
        "\"style recognised\" says (that the classifier names the target among all seven styles); the score only "
        "compares B's style and the target's, so the two differ where B' has left B's style for a third one. "
        "Truth: the captured take in the target style, scored from B (≈ 1 expected); B: B itself (0 by "
        "construction)."
    )
    text = head + "\n\n" + "\n".join(lines)
    print(text)
    if not args.no_write:
        write_section(HEADING, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
