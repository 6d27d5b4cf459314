"""The first analogy on a fresh clone against the second (run by hand): numba compiling or not.

    .venv/bin/python bench/bench_cold_start.py [--write]

A fresh clone has no numba cache. Each scenario points ``NUMBA_CACHE_DIR`` at a new empty
folder (numba then ignores ``engine/__pycache__``), so the engine's kernels are cached nowhere,
and runs the demo's one-off analogy (``mana analogize`` walk normal : walk elderly :: run
normal, as `make demo` does) twice, each a fresh process:

1. no warm-up: the first analogy compiles what it needs (what `pip install .` alone gives);
2. after the warm-up the Makefile runs at install (``python -m engine.compile``, timed: what it
   adds to setting up).

Wall time and CPU time (user + system of the child) per process, and the analogy's own stage
times (``align_warp``, ``cleanup``) from its report. On a shared, loaded machine wall times
swing; CPU time and the ratios within one run are the steadier figures.

``--write`` replaces the "## Cold start (bench/bench_cold_start.py)" section of bench/RESULTS.md.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numba

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))

from machine import cpu_model, publish  # noqa: E402

HEADING = "## Cold start (bench/bench_cold_start.py)"
BIN = Path(sys.executable).parent
SAMPLES = ROOT / "data_samples" / "bandai"
TRIPLE = [SAMPLES / f"dataset-2_{n}.bvh" for n in ("walk_normal_001", "walk_elderly_001", "run_normal_001")]


def timed(args: list[str], env: dict[str, str]) -> tuple[float, float]:
    """Run ``args``; its wall time and CPU time (user + system, the child and its children), s."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(args, env=env, cwd=ROOT, check=True, capture_output=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def analogy(env: dict[str, str], out: Path) -> dict[str, float]:
    report = out / "report.json"
    args = [str(BIN / "mana"), "analogize", *map(str, TRIPLE), "-o", str(out / "b_prime.bvh"), "--report", str(report)]
    wall, cpu = timed(args, env)
    stages = json.loads(report.read_text())["diagnostics"]["stage_ms"]
    return {"wall": wall, "cpu": cpu, "align_warp": stages["align_warp"] / 1e3, "cleanup": stages["cleanup"] / 1e3}


def scenario(warm_up: bool) -> dict[str, object]:
    with tempfile.TemporaryDirectory(prefix="mana-cold-") as tmp:
        env = {**os.environ, "NUMBA_CACHE_DIR": str(Path(tmp) / "numba")}
        got: dict[str, object] = {}
        if warm_up:
            got["warm_up"] = timed([sys.executable, "-m", "engine.compile"], env)
        got["runs"] = [analogy(env, Path(tmp)) for _ in range(2)]
        return got


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--write", action="store_true", help="put the section into bench/RESULTS.md")
    args = p.parse_args()
    results = {
        "no warm-up (`pip install .` alone)": scenario(False),
        "after `python -m engine.compile`": scenario(True),
    }
    rows = [
        "| numba cache | analogy | wall s | CPU s | align_warp s | cleanup s | first ÷ second (wall, CPU) |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    notes = []
    for name, got in results.items():
        first, second = got["runs"]
        for i, r in enumerate((first, second)):
            ratio = f"{first['wall'] / second['wall']:.2f}, {first['cpu'] / second['cpu']:.2f}" if i == 0 else ""
            rows.append(
                f"| {name} | {('first', 'second')[i]} | {r['wall']:.1f} | {r['cpu']:.1f} | {r['align_warp']:.2f}"
                f" | {r['cleanup']:.2f} | {ratio} |"
            )
        if "warm_up" in got:
            wall, cpu = got["warm_up"]
            notes.append(f"- The warm-up itself (what it adds to `make`'s setup): {wall:.1f} s wall, {cpu:.1f} s CPU.")
    load = os.getloadavg()
    text = "\n".join(
        [
            f"{dt.datetime.now(dt.UTC):%Y-%m-%d %H:%M} UTC, {cpu_model()}, {os.cpu_count()} cores, Python"
            f" {platform.python_version()}, numba {numba.__version__}; load average at the end"
            f" {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f}.",
            "`.venv/bin/python bench/bench_cold_start.py --write`: the demo's one-off analogy (walk normal : walk"
            " elderly :: run normal; B 68 frames, slopes 3 and 5) in fresh processes, each scenario with an empty"
            " `NUMBA_CACHE_DIR` (a fresh clone).",
            "",
            *rows,
            "",
            *notes,
        ]
    )
    publish(HEADING, text, args.write)


if __name__ == "__main__":
    main()
