"""Example pair scores on good pairs and on fragments: where ``engine.pairs.PairLimits`` comes from.

Good pairs: every same-content (normal, styled) pair of one take that the 168 Bandai files in
``../shared/data_samples_src/bandai_namco_dataset2`` hold (A = C_normal_t, A' = C_S_t), and the
same for the ``data_samples/`` copies. Their length ratio and A'->A alignment cost do not
depend on B (B = A here); their fit residual does, so it is measured for the walk pairs
against B = every other content's normal take 001 (as the benchmark's walk -> X cases do).
Fragments: a walk take cut to ``--fragment`` frames from its middle, paired with the full
styled take (NOTES 21), B = a normal run, scored and with its gain as the only pair.

    .venv/bin/python bench/pair_scores.py [--write]

``--write`` replaces the "Example pair scores" section of bench/RESULTS.md.
"""

from __future__ import annotations

import argparse
import re
import sys
import time
from collections import defaultdict
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.machine import cpu_model, publish  # noqa: E402
from engine.analogy import analogize  # noqa: E402
from engine.bvh import read_bvh  # noqa: E402
from engine.config import AnalogyConfig  # noqa: E402
from engine.metrics import gain  # noqa: E402
from engine.pairs import PairLimits  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data_samples_src" / "bandai_namco_dataset2"
NAME = re.compile(r"dataset-2_(?P<content>[a-z-]+)_(?P<style>[a-z]+)_(?P<take>\d+)\.bvh")
MEASURE = AnalogyConfig(retime=False, cleanup=False, pair_limits=None)


def _files(folder: Path) -> dict[tuple[str, str, str], Path]:
    out = {}
    for p in sorted(folder.glob("*.bvh")):
        m = NAME.fullmatch(p.name)
        if m:
            out[(m["content"], m["style"], m["take"])] = p
    return out


def _score(a, ap, b) -> dict:
    r = analogize(a, ap, b, MEASURE)
    return r.diagnostics.pair_scores[0]


def _pct(v: list[float]) -> str:
    q = np.percentile(v, [0, 50, 90, 99, 100])
    return " / ".join(f"{x:.3g}" for x in q)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--write", action="store_true")
    ap.add_argument("--fragment", type=int, nargs="*", default=[31, 45, 60, 90])
    args = ap.parse_args()
    t_start = time.time()
    files = _files(SHARED) if SHARED.is_dir() else {}
    files.update({k: v for k, v in _files(ROOT / "data_samples" / "bandai").items() if k not in files})
    clips = {}

    def clip(key):
        if key not in clips:
            clips[key] = read_bvh(files[key])
        return clips[key]

    by_content = defaultdict(lambda: {"length_ratio": [], "align_cost": []})
    worst = {"length_ratio": (0.0, ""), "align_cost": (0.0, "")}
    for (c, s, t), _ in sorted(files.items()):
        if s == "normal" or (c, "normal", t) not in files:
            continue
        a, a_prime = clip((c, "normal", t)), clip((c, s, t))
        sc = _score(a, a_prime, a)
        for k in ("length_ratio", "align_cost"):
            by_content[c][k].append(sc[k])
            if sc[k] > worst[k][0]:
                worst[k] = (sc[k], f"{c} normal/{s} take {t}")
    residuals, worst_res = [], (0.0, "")
    contents = sorted({c for c, _, _ in files})
    for (c, s, t), _ in sorted(files.items()):
        if c != "walk" or s == "normal" or (c, "normal", t) not in files:
            continue
        for cb in contents:
            if cb == "walk" or (cb, "normal", "001") not in files:
                continue
            r = _score(clip(("walk", "normal", t)), clip(("walk", s, t)), clip((cb, "normal", "001")))["fit_residual"]
            residuals.append(r)
            if r > worst_res[0]:
                worst_res = (r, f"walk normal/{s} take {t}, B = {cb} normal 001")
    frag_rows = []
    b_run, truth_run = clip(("run", "normal", "001")), clip(("run", "masculine", "001"))
    full = clip(("walk", "masculine", "001"))
    walk = clip(("walk", "normal", "002"))
    g_full = gain(b_run, analogize(clip(("walk", "normal", "001")), full, b_run).motion, truth_run)
    for n in args.fragment:
        start = (walk.n_frames - n) // 2
        frag = walk.trim(start, start + n)
        sc = _score(frag, full, b_run)
        g = gain(b_run, analogize(frag, full, b_run, AnalogyConfig(pair_limits=None)).motion, truth_run)
        frag_rows.append((n, sc, g))

    lim = PairLimits()
    lines = [
        f"Machine: {cpu_model()}; {datetime.now(UTC):%Y-%m-%d %H:%M} UTC; {time.time() - t_start:.0f} s.",
        "Command: `.venv/bin/python bench/pair_scores.py --write`.",
        "",
        "Good pairs: A = C_normal_t, A' = C_S_t for every content C, style S and take t the shared files",
        "hold (and data_samples/). Length ratio = longer/shorter of A and A' in frames; alignment cost =",
        "A'->A DTW cost per path step on z-normalised pose features (B-independent).",
        "Columns: min / median / p90 / p99 / max.",
        "",
        "| content | pairs | length ratio | A'->A cost per frame |",
        "|---|---|---|---|",
    ]
    all_lr, all_cost = [], []
    for c, v in sorted(by_content.items()):
        all_lr += v["length_ratio"]
        all_cost += v["align_cost"]
        lines.append(f"| {c} | {len(v['length_ratio'])} | {_pct(v['length_ratio'])} | {_pct(v['align_cost'])} |")
    lines.append(f"| **all** | {len(all_lr)} | {_pct(all_lr)} | {_pct(all_cost)} |")
    lines += [
        "",
        f"Largest length ratio: {worst['length_ratio'][0]:.3g} ({worst['length_ratio'][1]}); "
        f"costliest alignment: {worst['align_cost'][0]:.3g} ({worst['align_cost'][1]}).",
        f"Fit residual (pair fitted alone on B's timeline, default weights), walk pairs x B = each other "
        f"content's normal take 001, {len(residuals)} cases: {_pct(residuals)}; largest "
        f"{worst_res[0]:.3g} ({worst_res[1]}).",
        "",
        f"Fragments of walk_normal_002 (middle frames) paired with the full walk_masculine_001 "
        f"({full.n_frames} frames), B = run_normal_001, truth run_masculine_001; gain of the full pair "
        f"walk_normal_001/walk_masculine_001: {g_full:.3f}.",
        "",
        "| fragment frames | length ratio | A'->A cost | fit residual | gain (fitted anyway) |",
        "|---|---|---|---|---|",
    ]
    for n, sc, g in frag_rows:
        lines.append(
            f"| {n} | {sc['length_ratio']:.3g} | {sc['align_cost']:.3g} | {sc['fit_residual']:.3g} | {g:.3f} |"
        )
    lines += [
        "",
        f"Limits chosen (engine/pairs.py `PairLimits`): length ratio > {lim.length_ratio:g} or "
        f"A'->A cost > {lim.align_cost:g} excludes a pair; the fit residual is reported only: a limit of 1.0",
        "refused 10 of the 210 tuning cases of bench/quality.py (direction and locomotion groups) with the",
        "DTW, 34 aligned by cycles: good style->style pairs (walk_S1 : walk_S2 :: C_S1) reach 1.29 (DTW) and",
        "3.6 (cycles), beyond any 31-frame fragment (0.94-1.14).",
    ]
    text = "\n".join(lines)
    publish("## Example pair scores (bench/pair_scores.py)", text, args.write)


if __name__ == "__main__":
    main()
