"""Size, write time and load time of the HTML report at 1,000 and 10,000 targets (run by hand).

Four real analogies (walk : elderly walk applied to four Bandai clips) give four real B and
B' pairs; the report repeats them to N targets as fresh Motion objects, made one at a time
(a generator, as a run streams them), so each gets its own forward kinematics, encoding and
clip data (as N distinct clips would) and its own metrics. Then headless Chromium (Debian's)
opens the report's page from ``file://`` several times, each in a fresh page, and we read
from the page's own clock:

* load: navigation start to the end of the load event;
* first draw: navigation start to the player's first drawing of A, A', B and B' of the first
  target (``manaFirstDraw``; its clip file loaded and its clips decoded);
* select: a click on the last row of the first page of the table to its A, A', B and B' on
  the canvas (its clip file is not loaded yet: this is the time to show a row's clips);
* far row: the filter narrowed to one target in the middle of the report, then a click on it
  to its clips on the canvas (another clip file);
* sort: a click on a column header to the re-ordered first page of rows;
* next page: a click on the pager's next button to the next page of rows.

Target: first draw under 2 s at 10,000 targets.

    .venv/bin/python bench/bench_report.py [--targets 1000 10000] [--runs 5] [--write]
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from machine import RESULTS, cpu_model, publish  # noqa: E402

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


def build(folder: Path, n: int) -> dict:
    """Write the report of ``n`` targets to ``folder``; its write time, sizes and the writer's
    peak memory (RSS growth over the analogies before it)."""
    s = lambda label: SAMPLES / f"dataset-2_{label}.bvh"  # noqa: E731
    a, ap = read_bvh(s("walk_normal_001")), read_bvh(s("walk_elderly_001"))
    pairs = []
    for label in TARGETS:
        b = read_bvh(s(label))
        r = analogize(a, ap, b)
        pairs.append((label, b, r))

    def targets():
        for i in range(n):
            label, b, r = pairs[i % len(pairs)]
            d = r.diagnostics
            yield {
                "target": f"{label}#{i:05d}",
                "B' id": f"{i:08x}",
                "status": "ok",
                "frames": r.motion.n_frames,
                # Distinct values per row, so sorting has real work to do.
                "fit_residual": d.fit_residual * (1 + 0.001 * (i % 97)),
                "length_ratio": d.length_ratio,
                "foot_slide_after": round(0.1 * ((i * 37) % 50), 2),
                "cleanup_max_joint_change": d.cleanup_max_joint_change,
                # Fresh Motion objects: nothing memoised, so the writer does each target's
                # forward kinematics and encoding, as for distinct clips.
                "b": b.copy(),
                "b_prime": r.motion.copy(),
            }

    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.perf_counter()
    page = write_report(folder, "bench: walk : elderly walk", {"a": "walk_normal_001", "a_prime": "walk_elderly_001"},
                        [("walk_normal_001", "walk_elderly_001")], targets(), example_clips=[(a.copy(), ap.copy())])
    write_s = time.perf_counter() - t0
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    files = [p for p in folder.rglob("*") if p.is_file()]
    return {"page": page, "write_s": write_s, "folder": sum(p.stat().st_size for p in files),
            "index": page.stat().st_size, "files": len(files), "rss_growth": (rss1 - rss0) * 1024}  # fmt: skip


SHOWN = """async (pick) => {
    const t0 = performance.now();
    const tr = pick();
    tr.click();
    const want = tr.dataset.i + ':4';  // A, A', B, B'
    while (document.getElementById('view').dataset.shown !== want)
        await new Promise(r => requestAnimationFrame(r));
    return performance.now() - t0;
}"""


def measure(page_path: Path, runs: int, n: int | None) -> dict[str, list[float]]:
    """Times of ``runs`` fresh pages; ``n`` the bench's target count (its rows are named
    ``#NNNNN``, so a far row is found by filtering for one), None for a real run's report (no
    far row)."""
    from playwright.sync_api import sync_playwright

    keys = ("load", "first_draw", "select", "far_row", "sort", "next_page", "wall")
    out: dict[str, list[float]] = {k: [] for k in keys}
    far = f"#{n // 2 + 17:05d}" if n else None  # a target in the middle of the report, not in the first files
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        for _ in range(runs):
            page = browser.new_page(viewport={"width": 1280, "height": 1000})
            errors: list[str] = []
            page.on("pageerror", lambda e, errors=errors: errors.append(str(e)))
            t0 = time.perf_counter()
            page.goto(page_path.resolve().as_uri(), wait_until="load")
            page.wait_for_function("window.manaFirstDraw !== undefined", timeout=60000)
            out["wall"].append((time.perf_counter() - t0) * 1e3)
            out["load"].append(page.evaluate("performance.getEntriesByType('navigation')[0].loadEventEnd"))
            out["first_draw"].append(page.evaluate("window.manaFirstDraw"))
            last_row = "() => [...document.querySelectorAll('#targets tbody tr')].pop()"
            out["select"].append(page.evaluate(f"({SHOWN})({last_row})"))
            if far is not None:
                page.fill("#filter", far)
                out["far_row"].append(page.evaluate(f"({SHOWN})(() => document.querySelector('#targets tbody tr'))"))
                page.fill("#filter", "")
            out["sort"].append(page.evaluate(
                """() => { const t0 = performance.now();
                [...document.querySelectorAll('#targets th')].find(h => h.textContent === 'fit_residual').click();
                document.body.offsetHeight;  // force layout of the new rows
                return performance.now() - t0; }"""
            ))  # fmt: skip
            out["next_page"].append(page.evaluate(
                """() => { const t0 = performance.now(); document.getElementById('next').click();
                document.body.offsetHeight; return performance.now() - t0; }"""
            ))  # fmt: skip
            if errors:
                raise SystemExit(f"page errors: {errors}")
            page.close()
        browser.close()
    return out


HEADING = "## HTML report at 10,000 targets: a folder, clips loaded per row (bench/bench_report.py)"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--targets", type=int, nargs="+", default=[1000, 10000])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--write", action="store_true", help=f"put the section into {RESULTS.name}")
    ap.add_argument(
        "--page",
        type=Path,
        help="only time this report folder's index.html (a real run's: `mana report -o DIR`, or CAT/reports/...)",
    )
    args = ap.parse_args()
    when = datetime.now(UTC)
    if args.page is not None:
        page = args.page / "index.html" if args.page.is_dir() else args.page
        res = measure(page, args.runs, None)
        for k, v in ((k, v) for k, v in res.items() if v):
            print(f"{k}: median {statistics.median(v):.0f} ms (all: {', '.join(f'{x:.0f}' for x in v)})")
        return
    lines = [
        "| targets | folder | index.html | files | write_report | writer's RSS growth | load event | "
        "first player draw | select a row (new clip file) | far row (filter, click) | sort 1 column | next page |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    runs = []
    for n in args.targets:
        with tempfile.TemporaryDirectory() as tmp:
            b = build(Path(tmp) / "report", n)
            res = measure(b["page"], args.runs, n)
        med = {k: statistics.median(v) for k, v in res.items()}
        lines.append(
            f"| {n:,} | {b['folder'] / 2**20:.1f} MiB | {b['index'] / 2**20:.2f} MiB | {b['files']} | "
            f"{b['write_s']:.1f} s | {b['rss_growth'] / 2**20:.0f} MiB | {med['load']:.0f} ms | "
            f"{med['first_draw']:.0f} ms | {med['select']:.0f} ms | {med['far_row']:.0f} ms | {med['sort']:.0f} ms | "
            f"{med['next_page']:.0f} ms |"
        )
        runs.append(f"{n:,}: " + "; ".join(f"{k} " + ", ".join(f"{x:.0f}" for x in v) for k, v in res.items()))
        print(lines[-1], file=sys.stderr)
        worst = max(res["first_draw"])
        print(f"{n}: first draw median {med['first_draw']:.0f} ms, worst {worst:.0f} ms", file=sys.stderr)
    cmd = "bench/bench_report.py " + " ".join(sys.argv[1:])
    text = "\n".join(
        [
            f"{when:%Y-%m-%d %H:%M UTC}, {cpu_model()} ({os.cpu_count()} cores), Debian Chromium headless "
            f"({CHROMIUM}), page from file://. Command: `.venv/bin/python {cmd.strip()}`. Targets: four real B/B' "
            "pairs repeated as fresh Motion objects, one at a time (each target's FK, encoding and clip data done "
            f"anew). Median of {args.runs} fresh pages; times from the page's navigation start or the click.",
            "",
            *lines,
            "",
            "All runs (ms): " + " · ".join(runs),
        ]
    )
    publish(HEADING, text, args.write)


if __name__ == "__main__":
    main()
