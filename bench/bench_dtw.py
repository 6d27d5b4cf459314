"""Benchmark engine.align.dtw against dtaidistance and dtw-python (run by hand, not a test).

    .venv/bin/pip install dtaidistance dtw-python   # benchmark only, not project dependencies
    .venv/bin/python bench/bench_dtw.py [--repeats 9] [--write]

Every implementation computes a DTW *with its warping path* on the same inputs, in the same
run: (a) 1-D random walks, N = 2,000 vs 2,000; (b) 60-D random walks, N = 500 vs 500 (fixed
seed). Times are the median of ``--repeats`` runs after one warm-up (numba compilation and
cache load excluded). Throughput is reported in Mcells/s with cells = n * m for everyone, the
convention the other libraries use; ours evaluates only the slope-limited parallelogram
(about half of n * m for equal lengths), so its band-cell rate is shown as well.

* mana: ``engine.align.dtw(x, y)``, slope limit 3 (Sakoe-Chiba P = 1/2, NOTES 9); also
  ``slope=4`` for reference (the widened limit of NOTES 19; same kernel, compiled for slope 4).
* dtw-python: ``dtw.dtw(x, y, dist_method="sqeuclidean", step_pattern=symmetricP05)``, the
  same step pattern and local distance, so its distance and path must equal ours (checked).
  Its time includes building the n x m distance matrix with scipy's cdist.
* dtaidistance: ``dtw.warping_path`` / ``dtw_ndim.warping_path`` with ``use_c=True`` (its
  default ``use_c=False`` is pure Python). No local slope limit (plain symmetric steps), so it
  solves an easier problem and its path differs.

``--write`` replaces the "## DTW (bench/bench_dtw.py)" section of bench/RESULTS.md (creating
the file if needed) and leaves the rest of the file alone.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from machine import RESULTS, cpu_model, publish  # noqa: E402

from engine.align import band_rows  # noqa: E402
from engine.align import dtw as mana_dtw  # noqa: E402

HEADING = "## DTW (bench/bench_dtw.py)"


def cells_evaluated(n: int, m: int, slope: int) -> int:
    lo, hi = band_rows(n, m, slope)
    return int((hi - lo + 1).sum())


def median_seconds(repeats: int, fn: Callable[..., object], *args: object, **kwargs: object) -> float:
    fn(*args, **kwargs)  # warm-up: compilation / cache load / first-touch allocation
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(*args, **kwargs)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def run(repeats: int) -> tuple[list[str], list[str]]:
    import dtaidistance
    import dtw as dtw_python_module
    from dtaidistance import dtw as dd_dtw
    from dtaidistance import dtw_ndim as dd_ndim
    from dtw import dtw as py_dtw
    from dtw import symmetricP05

    rng = np.random.default_rng(20240501)
    cases = [
        ("1-D, 2000 x 2000", rng.standard_normal(2000).cumsum(), rng.standard_normal(2000).cumsum()),
        (
            "60-D, 500 x 500",
            rng.standard_normal((500, 60)).cumsum(axis=0),
            rng.standard_normal((500, 60)).cumsum(axis=0),
        ),
    ]
    rows = [
        "| case | implementation | slope limit | median ms | Mcells/s (n·m) | Mcells/s (cells evaluated) "
        "| time / mana slope 3 |",
        "|---|---|---|---:|---:|---:|---:|",
    ]
    notes = []
    for name, x, y in cases:
        n, m = len(x), len(y)
        one_d = x.ndim == 1
        band_cells = cells_evaluated(n, m, 3)

        ours = mana_dtw(x, y)
        theirs = py_dtw(x, y, dist_method="sqeuclidean", step_pattern=symmetricP05)
        same_cost = np.isclose(ours.cost, theirs.distance, rtol=1e-9)
        same_path = np.array_equal(ours.path_x, theirs.index1) and np.array_equal(ours.path_y, theirs.index2)
        notes.append(
            f"- {name}: mana cost {ours.cost:.6g} vs dtw-python {theirs.distance:.6g} "
            f"({'equal' if same_cost else 'DIFFERENT'}), paths {'identical' if same_path else 'DIFFER'}; "
            f"mana evaluates {band_cells:,} of {n * m:,} cells."
        )

        dd_fn, dd_name = (
            (dd_dtw.warping_path, "dtaidistance `dtw.warping_path` (C)")
            if one_d
            else (dd_ndim.warping_path, "dtaidistance `dtw_ndim.warping_path` (C)")
        )
        py_repeats = max(3, repeats // 3)
        timings = [
            ("mana `engine.align.dtw` (numba)", "3", median_seconds(repeats, mana_dtw, x, y), band_cells),
            (
                "mana `dtw(..., slope=4)` (NOTES 19)",
                "4",
                median_seconds(repeats, mana_dtw, x, y, slope=4),
                cells_evaluated(n, m, 4),
            ),
            (dd_name, "none", median_seconds(repeats, dd_fn, x, y, use_c=True), n * m),
            (
                "dtw-python `dtw(..., step_pattern=symmetricP05)`",
                "3",
                median_seconds(
                    py_repeats, py_dtw, x, y, dist_method="sqeuclidean", step_pattern=symmetricP05
                ),
                n * m,
            ),
        ]
        t_ours = timings[0][2]
        for impl, limit, t, cells in timings:
            rows.append(
                f"| {name} | {impl} | {limit} | {t * 1e3:.2f} | {n * m / t / 1e6:.0f} | {cells / t / 1e6:.0f} "
                f"| {t / t_ours:.1f}x |"
            )
        print(f"done: {name}", file=sys.stderr)

    import numba

    machine = [
        f"- Date: {dt.datetime.now().astimezone().strftime('%Y-%m-%d %H:%M %Z')}",
        f"- CPU: {cpu_model()}; `platform.processor()` = {platform.processor()!r}; "
        f"`os.cpu_count()` = {os.cpu_count()}",
        f"- Python {platform.python_version()}, numpy {np.__version__}, numba {numba.__version__}, "
        f"dtaidistance {dtaidistance.__version__}, dtw-python {dtw_python_module.__version__}",
        f"- Median of {repeats} runs after a warm-up (dtw-python: {max(3, repeats // 3)}), single thread. "
        "On this shared VM the same call varies by up to ~1.5x from run to run; ratios within one run "
        "are steadier.",
    ]
    return rows, machine + notes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=9)
    parser.add_argument("--write", action="store_true", help=f"update the section in {RESULTS}")
    args = parser.parse_args()
    rows, info = run(args.repeats)
    text = "\n".join(
        [
            "DTW with the full warping path. Mcells/s (n·m) counts the whole matrix for everyone;",
            "the last-but-one column counts the cells each actually evaluates (mana: only the",
            "slope-3 parallelogram, see the notes).",
            "",
            *rows,
            "",
            *info,
        ]
    )
    publish(HEADING, text, args.write)


if __name__ == "__main__":
    main()
