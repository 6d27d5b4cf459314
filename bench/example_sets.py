"""Example sets on the Bandai developer set: learn a style from every other kind of motion.

Run by hand (tables into bench/RESULTS.md):

    .venv/bin/python bench/example_sets.py --half tune     # choose the relevance defaults
    .venv/bin/python bench/example_sets.py --half held     # report

Cases: every neutral target B = C_normal_u of a half (walks included) and every style S of the
six; the truth is C_S_u. Examples, from the same half only (the take split of bench/quality.py):

* (a) leave-content-out: (C'_normal_t, C'_S_t) for every other content C' and every take t of
  C' in the half: the target's kind of motion is never among them;
* (b) leave-take-out: (a) plus (C_normal_t, C_S_t) for the other takes t ≠ u of the target's
  own kind in the half (for kinds with one take in the half, (b) is (a)).

Rows, per protocol: B itself; the constant offset of the walk pair (a = 1, b constant); the
walk pair alone with mana's defaults (a walk take of the half other than B's own); every pair
of the set fitted together unweighted and fully trusted (``relevance="equal"``); mana's
defaults on the set; and the best single pair of the set picked by looking at the truth (a
ceiling, not a method). Scores as bench/quality.py: gain = d(B, truth) / d(B', truth), the
share improved (gain > 1), the worst case, the share at least the walk pair's gain, and the
share of cases the style classifier (trained on the tuning half's captures) names the target
style, beside the truth's own share.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import time
from multiprocessing import get_context
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))

import quality as Q  # noqa: E402

from engine.analogy import analogize  # noqa: E402
from engine.config import AnalogyConfig  # noqa: E402
from engine.metrics import pose_distance  # noqa: E402

CACHE = ROOT / "out" / "example_sets"
ROWS = ("B", "truth", "offset (walk pair)", "walk pair", "all pairs, unweighted", "mana (set)", "best single pair")


def targets(half: str) -> list[tuple[str, int]]:
    takes = Q._labels()
    out = []
    for (c, s), us in sorted(takes.items()):
        if s == "normal":
            out += [(c, u) for u in us if Q.half_of(c, u, len(us)) == half]
    return out


def example_set(content: str, take: int, style: str, half: str, protocol: str) -> list[tuple[str, str]]:
    pairs = []
    for c, t in targets(half):
        if (c == content and protocol == "a") or (c == content and t == take):
            continue
        if (c, style) in Q._labels() and t in Q._labels()[(c, style)]:
            pairs.append((Q.label(c, "normal", t), Q.label(c, style, t)))
    return pairs


def walk_pair(take: int, style: str, half: str) -> tuple[str, str]:
    walks = [t for c, t in targets(half) if c == "walk" and t != take]
    return Q.label("walk", "normal", walks[0]), Q.label("walk", style, walks[0])


def _key(*parts) -> Path:
    code = Q.code_version()
    h = hashlib.sha1(json.dumps([code, *parts], sort_keys=True, default=str).encode()).hexdigest()[:16]
    return CACHE / code / f"{h}.json"


def _cached(path: Path, compute):
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        rec = compute()
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(json.dumps(rec))
        tmp.replace(path)
        return rec


def _score(motion, b, truth, seconds: float, diag=None) -> dict:
    d = pose_distance(motion, truth)
    return {"gain": pose_distance(b, truth) / d if d > 0 else float("inf"), "seconds": seconds,
            "features": Q.style_features(motion).tolist(),
            "weights": diag.pair_weights if diag is not None else None,
            "trust": diag.trust if diag is not None else None}


def run_target(job: tuple) -> dict:
    """Every row of one (target, style, protocol) case."""
    content, take, style, half, protocol, kw, only = job
    b_name, truth_name = Q.label(content, "normal", take), Q.label(content, style, take)
    b, truth = Q.clip(b_name), Q.clip(truth_name)
    pairs = example_set(content, take, style, half, protocol)
    wa, wap = walk_pair(take, style, half)
    cfg = AnalogyConfig(**kw)

    def one(a_names, ap_names, config):
        t0 = time.perf_counter()
        r = analogize([Q.clip(n) for n in a_names], [Q.clip(n) for n in ap_names], b, config)
        return _score(r.motion, b, truth, time.perf_counter() - t0, r.diagnostics)

    rec = {"case": f"{b_name}>{style}/{protocol}", "content": content, "take": take, "style": style,
           "group": Q.group_of(content) if content != "walk" else "walk", "pairs": pairs}
    rec["B"] = _score(b, b, truth, 0.0)
    rec["truth"] = {"gain": float("inf"), "features": Q.style_features(truth).tolist()}
    def want(row: str) -> bool:
        return not only or row in only

    names_a, names_ap = [p[0] for p in pairs], [p[1] for p in pairs]
    if want("offset (walk pair)"):
        offset = AnalogyConfig(model="offset", retime=False, cleanup=False)
        rec["offset (walk pair)"] = _cached(_key("offset", wa, wap, b_name, truth_name),
                                            lambda: one([wa], [wap], offset))
    rec["walk pair"] = _cached(_key("walk", wa, wap, b_name, truth_name, kw), lambda: one([wa], [wap], cfg))
    if want("all pairs, unweighted"):
        equal = AnalogyConfig(**{**kw, "relevance": "equal"})
        rec["all pairs, unweighted"] = _cached(_key("equal", pairs, b_name, truth_name, kw),
                                               lambda: one(names_a, names_ap, equal))
    rec["mana (set)"] = _cached(_key("set", pairs, b_name, truth_name, kw), lambda: one(names_a, names_ap, cfg))

    def best():
        out = None
        for pa, pap in pairs:
            s = _cached(_key("walk", pa, pap, b_name, truth_name, kw), lambda pa=pa, pap=pap: one([pa], [pap], cfg))
            if out is None or s["gain"] > out["gain"]:
                out = s
        return out

    rec["best single pair"] = best() if want("best single pair") else None
    for row in ROWS:
        rec.setdefault(row, None)
    return rec


def summary(recs: list[dict], clf) -> list[dict]:
    rows = []
    for row in ROWS:
        if any(r[row] is None for r in recs):
            continue
        g = np.array([r[row]["gain"] for r in recs])
        walk = np.array([r["walk pair"]["gain"] for r in recs])
        hits = [clf.predict(r[row]["features"], r["content"], r["take"]) == r["style"] for r in recs]
        fin = np.isfinite(g)
        rows.append({"row": row, "n": len(recs), "median_gain": float(np.median(g)) if fin.all() else float("nan"),
                     "improved": float(np.mean(g > 1.0)), "worst": float(g.min()) if fin.all() else float("nan"),
                     "vs_walk": float(np.mean(g >= walk * (1 - 1e-9))), "style": float(np.mean(hits)),
                     "ms": float(np.median([r[row].get("seconds", 0.0) for r in recs]) * 1e3)})
    return rows


def table(rows: list[dict]) -> str:
    out = ["| examples for each target | cases | median gain | improved | worst | ≥ walk pair | style recognised"
           " | median ms |", "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        if r["row"] == "truth":
            out.append(f"| the captured truth | {r['n']} | | | | | {r['style']:.0%} | |")
            continue
        out.append(f"| {r['row']} | {r['n']} | {r['median_gain']:.3f} | {r['improved']:.0%} | {r['worst']:.2f} |"
                   f" {r['vs_walk']:.0%} | {r['style']:.0%} | {r['ms']:.0f} |")
    return "\n".join(out)


def by_group(recs: list[dict]) -> str:
    out = ["| group | cases | walk pair | all pairs, unweighted | mana (set) | best single pair |",
           "|---|---:|---:|---:|---:|---:|"]
    for grp in sorted({r["group"] for r in recs}):
        rs = [r for r in recs if r["group"] == grp]
        med = [float(np.median([r[row]["gain"] for r in rs])) if rs[0][row] else float("nan") for row in ROWS[3:]]
        out.append(f"| {grp} | {len(rs)} | " + " | ".join(f"{m:.3f}" for m in med) + " |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--half", choices=["tune", "held"], default="tune")
    p.add_argument("--protocols", default="a,b")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--config", default="{}",
                   help="AnalogyConfig keywords as JSON (tuning), e.g. '{\"trust_width\": 0.8}'")
    p.add_argument("--write", action="store_true", help="write the tables into bench/RESULTS.md")
    p.add_argument("--rows", default="", help="compute only these rows (comma-separated; B, the truth, the walk pair"
                   " and mana always), e.g. for tuning")
    args = p.parse_args(argv)
    if not Q.DATA.is_dir():
        print(f"no data at {Q.DATA} (set MANA_QUALITY_DATA)", file=sys.stderr)
        return 2
    kw = json.loads(args.config)
    only = set(filter(None, args.rows.split(","))) | {"mana (set)"} if args.rows else set()
    jobs = [(c, u, s, args.half, proto, kw, only) for proto in args.protocols.split(",") for c, u in targets(args.half)
            for s in Q.STYLES]
    t0 = time.perf_counter()
    recs = []
    with get_context("fork").Pool(args.jobs, initializer=Q._die_with_parent) as pool:
        for k, rec in enumerate(pool.imap_unordered(run_target, jobs), 1):
            recs.append(rec)
            if k % 20 == 0 or k == len(jobs):
                print(f"  {k}/{len(jobs)} cases in {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    clf = Q.StyleClassifier(Q.tuning_clips(Q.cases()))
    text = []
    for proto in args.protocols.split(","):
        rs = [r for r in recs if r["case"].endswith(f"/{proto}")]
        name = {"a": "(a) leave-content-out", "b": "(b) leave-take-out"}[proto]
        text.append(f"### {args.half} half, protocol {name} ({len(rs)} cases)\n\n{table(summary(rs, clf))}\n\n"
                    f"Median gain by group:\n\n{by_group(rs)}\n")
    print("\n".join(text))
    if args.write:
        from machine import cpu_model, write_section

        head = (f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {cpu_model()}, {os.cpu_count()} cores (shared),"
                f" engine code {Q.code_version()}, settings {kw or 'the defaults'}."
                f" Command: `.venv/bin/python bench/example_sets.py {' '.join(argv or sys.argv[1:])}`.")
        title = f"## Example sets, {args.half} half (bench/example_sets.py, generated)"
        write_section(title, head + "\n\n" + "\n".join(text))
    print(f"{len(recs)} cases in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
