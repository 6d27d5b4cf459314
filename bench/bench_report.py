"""Size and load time of an HTML report with 1,000 targets (run by hand).

Four real analogies (walk : elderly walk applied to four Bandai clips) give four real B and
B' pairs; the report repeats them to 1,000 targets as fresh Motion objects, so each gets its
own forward kinematics, encoding and data blocks (as 1,000 distinct clips would) and its own
metrics. Then headless Chromium (Debian's) opens the file several times, each in a fresh
page, and we read from the page's own clock:

* load: navigation start to the end of the load event;
* first draw: navigation start to the player's first drawing of A, A', B and B' (``manaFirstDraw``);
* select: a click on the middle row to its A, A', B and B' on the canvas (and its curves);
* sort: a click on a column header to the 1,000 re-ordered rows.

Target: first draw under 2 s.

    .venv/bin/python bench/bench_report.py [--targets 1000] [--runs 5]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from machine import cpu_model  # noqa: E402

from engine.analogy import analogize  # noqa: E402
from engine.bvh import read_bvh  # noqa: E402
from viz.report import write_report  # noqa: E402

SAMPLES = ROOT / "data_samples" / "bandai"
CHROMIUM = "/usr/bin/chromium"
ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-quic",
]
TARGETS = ["run_normal_001", "walk-turn-left_normal_001", "wave-right-hand_normal_001", "walk_normal_002"]


def build(path: Path, n: int) -> float:
    s = lambda label: SAMPLES / f"dataset-2_{label}.bvh"  # noqa: E731
    a, ap = read_bvh(s("walk_normal_001")), read_bvh(s("walk_elderly_001"))
    pairs = []
    for label in TARGETS:
        b = read_bvh(s(label))
        r = analogize(a, ap, b)
        pairs.append((label, b, r))
    targets = []
    for i in range(n):
        label, b, r = pairs[i % len(pairs)]
        d = r.diagnostics
        targets.append(
            {
                "target": f"{label}#{i:04d}",
                "B' id": f"{i:08x}",
                "status": "ok",
                "frames": r.motion.n_frames,
                # Distinct values per row, so sorting has real work to do.
                "fit_residual": d.fit_residual * (1 + 0.001 * (i % 97)),
                "length_ratio": d.length_ratio,
                "foot_slide_after": round(0.1 * ((i * 37) % 50), 2),
                "cleanup_max_joint_change": d.cleanup_max_joint_change,
                # Fresh Motion objects: nothing memoised, so write_report does each target's
                # forward kinematics and encoding, as for 1,000 distinct clips.
                "b": b.copy(),
                "b_prime": r.motion.copy(),
            }
        )
    t0 = time.perf_counter()
    write_report(path, "bench: walk : elderly walk", {"a": "walk_normal_001", "a_prime": "walk_elderly_001"},
                 [("walk_normal_001", "walk_elderly_001")], targets, example_clips=[(a.copy(), ap.copy())])
    return time.perf_counter() - t0


def measure(path: Path, runs: int) -> dict[str, list[float]]:
    from playwright.sync_api import sync_playwright

    out: dict[str, list[float]] = {"load": [], "first_draw": [], "select": [], "sort": [], "wall": []}
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        for _ in range(runs):
            page = browser.new_page(viewport={"width": 1280, "height": 1000})
            errors: list[str] = []
            page.on("pageerror", lambda e, errors=errors: errors.append(str(e)))
            t0 = time.perf_counter()
            page.goto(path.resolve().as_uri(), wait_until="load")
            page.wait_for_function("window.manaFirstDraw !== undefined", timeout=60000)
            out["wall"].append((time.perf_counter() - t0) * 1e3)
            nav = page.evaluate("performance.getEntriesByType('navigation')[0].loadEventEnd")
            out["load"].append(nav)
            out["first_draw"].append(page.evaluate("window.manaFirstDraw"))
            ms = page.evaluate(
                """async () => {
                const t0 = performance.now();
                const rows = document.querySelectorAll('#targets tbody tr');
                const row = rows[Math.floor(rows.length / 2)];
                row.click();
                const want = row.dataset.i + ':4';  // A, A', B, B'
                while (document.getElementById('view').dataset.shown !== want)
                    await new Promise(r => requestAnimationFrame(r));
                return performance.now() - t0;
            }"""
            )
            out["select"].append(ms)
            ms = page.evaluate(
                """() => { const t0 = performance.now();
                [...document.querySelectorAll('#targets th')].find(h => h.textContent === 'fit_residual').click();
                document.body.offsetHeight;  // force layout of the new rows
                return performance.now() - t0; }"""
            )
            out["sort"].append(ms)
            if errors:
                raise SystemExit(f"page errors: {errors}")
            page.close()
        browser.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--targets", type=int, default=1000)
    ap.add_argument("--runs", type=int, default=5)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "report.html"
        write_s = build(path, args.targets)
        size = path.stat().st_size
        res = measure(path, args.runs)
    med = {k: statistics.median(v) for k, v in res.items()}
    print("## HTML report (bench/bench_report.py)\n")
    print(
        f"{datetime.now(UTC):%Y-%m-%d %H:%M UTC}, {cpu_model()} ({os.cpu_count()} cores), "
        f"Debian Chromium headless ({CHROMIUM}), page from file://. {args.targets} targets: four real "
        "B/B' pairs repeated as fresh Motion objects (each target's FK, encoding and data blocks done anew). "
        f"Median of {args.runs} fresh pages.\n"
    )
    print("| targets | file size | write_report | load event | first player draw | select a row | sort 1 column |")
    print("|---:|---:|---:|---:|---:|---:|---:|")
    print(
        f"| {args.targets} | {size / 2**20:.1f} MiB | {write_s:.2f} s | {med['load']:.0f} ms | "
        f"{med['first_draw']:.0f} ms | {med['select']:.0f} ms | {med['sort']:.0f} ms |"
    )
    print(f"\nTimes from the page's navigation start; wall time goto → first draw (Python side) "
          f"{med['wall']:.0f} ms. Target: first draw < 2 s: {'met' if med['first_draw'] < 2000 else 'NOT met'}.")
    print("all runs (ms): " + "; ".join(f"{k} " + ", ".join(f"{x:.0f}" for x in v) for k, v in res.items()))


if __name__ == "__main__":
    main()
