"""What a target costs with K example pairs, the examples prepared once per run.

    .venv/bin/python bench/bench_example_cost.py [--targets 6] [--write]

Pairs: (C_normal_t, C_elderly_t) over every content and take of the Bandai developer set
(../shared), K = 1, 4, 10, 20 of them; targets: neutral clips of several kinds. Per K, the
examples are prepared once (``engine.examples.prepare``, timed apart) and every target is made
by ``engine.analogy.transfer``; the per-target time is the median over the targets of the
best of ``--repeat`` runs, against the one-pair time. The budget: at most (1 + 0.25·K)× a
one-pair target.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from engine.analogy import transfer  # noqa: E402
from engine.bvh import read_bvh  # noqa: E402
from engine.config import AnalogyConfig  # noqa: E402
from engine.examples import prepare  # noqa: E402

DATA = Path(os.environ.get("MANA_QUALITY_DATA", ROOT.parent / "shared" / "data_samples_src" / "bandai_namco_dataset2"))
TARGETS = ("walk-turn-left_normal_002", "run_normal_002", "wave-right-hand_normal_002",
           "raise-up-both-hands_normal_002", "walk_normal_004", "raise-up-right-hand_normal_003")


def clip(name: str):
    return read_bvh(DATA / f"dataset-2_{name}.bvh")


def pairs() -> list[tuple[str, str]]:
    names = sorted(p.name[len("dataset-2_"):-4] for p in DATA.glob("dataset-2_*_elderly_*.bvh"))
    out = [(n.replace("_elderly_", "_normal_"), n) for n in names]
    # Spread the kinds over the first K: walk first (today's one pair), then one take per kind.
    out.sort(key=lambda p: (not p[0].startswith("walk_"), p[0].rsplit("_", 1)[1], p[0]))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--targets", type=int, default=len(TARGETS))
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--write", action="store_true")
    args = ap.parse_args(argv)
    all_pairs = pairs()
    targets = [clip(n) for n in TARGETS[: args.targets]]
    config = AnalogyConfig()
    rows = []
    warm = prepare([clip(all_pairs[0][0])], [clip(all_pairs[0][1])], config)
    transfer(warm, targets[0])  # compile once, outside the timings
    for k in (1, 4, 10, 20):
        chosen = all_pairs[:k]
        a, ap_ = [clip(p[0]) for p in chosen], [clip(p[1]) for p in chosen]
        t0 = time.perf_counter()
        ex = prepare(a, ap_, config)
        prep = time.perf_counter() - t0
        per = []
        for b in targets:
            best = float("inf")
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                transfer(ex, b)
                best = min(best, time.perf_counter() - t0)
            per.append(best)
        rows.append({"k": k, "prepare_s": prep, "target_s": statistics.median(per)})
    one = rows[0]["target_s"]
    lines = ["| pairs K | prepare once, s | per target, s (median) | × one pair | budget 1 + 0.25·K | within |",
             "|---:|---:|---:|---:|---:|---|"]
    for r in rows:
        ratio, budget = r["target_s"] / one, 1 + 0.25 * r["k"]
        lines.append(f"| {r['k']} | {r['prepare_s']:.2f} | {r['target_s']:.3f} | {ratio:.2f} | {budget:.2f} |"
                     f" {'yes' if ratio <= budget else 'no'} |")
    text = "\n".join(lines)
    print(text)
    if args.write:
        from machine import cpu_model, write_section

        head = (f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {cpu_model()}, {os.cpu_count()} cores (shared"
                f" with other work: load {os.getloadavg()[0]:.1f}), {len(targets)} targets, best of {args.repeat} per"
                f" target. Command: `.venv/bin/python bench/bench_example_cost.py {' '.join(argv or sys.argv[1:])}`.")
        write_section("## Cost of a target with K example pairs (bench/bench_example_cost.py, generated)",
                      head + "\n\n" + text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
