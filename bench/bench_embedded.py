"""Benchmark the embedded default: `mana enrich` with no Prefect server configured, against the
same work through `mana analogize`.

Run by hand (a few minutes on 2 cores):

    .venv/bin/python bench/bench_embedded.py               # 3 runs of each, prints the table
    .venv/bin/python bench/bench_embedded.py --runs 1 --write
    .venv/bin/python bench/bench_embedded.py --src OTHER_CHECKOUT   # the same, on other code

What it runs, each a whole `mana` process (imports, Prefect's temporary API, shutdown), on a
fresh copy of a catalog of data_samples/bandai (no Prefect state in it: a new catalog's first
run):

- analogize 1: `mana analogize` walk normal -> walk elderly (take 001) applied to run normal.
- analogize 5 (one process): ``mana.cli.main(["analogize", ...])`` five times in one Python, on
  the five normal clips that are not walks.
- enrich 1 / enrich 5: `mana enrich` of a recipe with those example and targets.
- enrich 1, no template: the same with an empty user cache (``XDG_CACHE_HOME``): Prefect's
  database is migrated rather than copied from the migrated template (``flows.local_api``).

Wall time (until the `mana` process exits), and the CPU time (user + system) of the whole
process tree: this process is made the subreaper of its descendants (Linux), so one that
outlives `mana` (the keeper of Prefect's API finishing its stop) is waited for here before the
next case, and ``RUSAGE_CHILDREN`` counts every one of them.
"""

from __future__ import annotations

import argparse
import ctypes
import os
import platform
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
from machine import cpu_model, publish  # noqa: E402

BANDAI = ROOT / "data_samples" / "bandai"
A, A_PRIME = BANDAI / "dataset-2_walk_normal_001.bvh", BANDAI / "dataset-2_walk_elderly_001.bvh"
TARGETS = [
    BANDAI / f"dataset-2_{c}_normal_001.bvh"
    for c in ("run", "raise-up-left-hand", "raise-up-right-hand", "walk-turn-left", "wave-right-hand")
]
RECIPE = """\
name = "embedded-{n}"
description = "benchmark: the elderly walk on {n} normal clip(s)"

[examples]
a = ["content:walk", "style:normal", "take:001"]
a_prime = ["content:walk", "style:elderly"]

[targets]
tags = ["style:normal"]
any_tags = [{tags}]

[output]
set_tags = ["style:elderly"]
"""
FIVE = """\
import sys
from mana.cli import main
a, ap, out, *bs = sys.argv[1:]
for i, b in enumerate(bs):
    assert main(["analogize", a, ap, b, "-o", f"{out}/{i}.bvh"]) == 0
"""


PR_SET_CHILD_SUBREAPER = 36  # <linux/prctl.h>


def timed(cmd: list[str], env: dict) -> tuple[float, float]:
    """Wall seconds of ``cmd`` and CPU seconds of its whole process tree (its descendants that
    outlive it included); fails on a non-zero exit."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    r = subprocess.run(cmd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t
    while True:  # the orphans it left, re-parented to this process
        try:
            os.wait()
        except ChildProcessError:
            break
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode != 0:
        raise SystemExit(f"{' '.join(map(str, cmd))}: exit {r.returncode}\n{r.stderr[-2000:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--src", type=Path, default=ROOT, help="the checkout whose code runs (default: this one)")
    ap.add_argument("--write", action="store_true", help="write the table into bench/RESULTS.md")
    ap.add_argument("--cases", nargs="+", metavar="CASE", help="only these cases (names as in the table)")
    args = ap.parse_args()
    if ctypes.CDLL(None, use_errno=True).prctl(PR_SET_CHILD_SUBREAPER, 1, 0, 0, 0) != 0:
        raise SystemExit("bench_embedded: cannot become the subreaper of its descendants (Linux only)")
    src = args.src.resolve()
    py = sys.executable
    mana = [py, "-c", "import sys; from mana.cli import main; sys.exit(main())"]
    env = {k: v for k, v in os.environ.items() if not k.startswith("PREFECT_")}
    env |= {"PYTHONPATH": str(src)}
    env.pop("MANA_CATALOG", None)
    with tempfile.TemporaryDirectory(prefix="bench-embedded-") as tmp:
        work = Path(tmp)
        home = work / "home"  # no Prefect profile: the temporary API
        home.mkdir()
        env |= {"HOME": str(home), "XDG_CACHE_HOME": str(work / "cache")}
        base = work / "base"
        timed([*mana, "ingest", "-c", str(base), str(BANDAI), "--label-pattern",
               "dataset-2_{content}_{style}_{take}"], env)
        recipes = {}
        for n in (1, 5):
            contents = ", ".join(f'"content:{t.name.split("_")[1]}"' for t in TARGETS[:n])
            recipes[n] = work / f"embedded-{n}.toml"
            recipes[n].write_text(RECIPE.format(n=n, tags=contents))
        # A first run makes the numba cache and the user's Prefect template, as any user's first run.
        timed([*mana, "enrich", "-c", str(fresh(base, work / "warm")), "--recipe", str(recipes[1])], env)
        out = work / "out"
        out.mkdir()
        cases = {
            "analogize 1": lambda: timed([*mana, "analogize", str(A), str(A_PRIME), str(TARGETS[0]),
                                          "-o", str(out / "b.bvh")], env),
            "analogize 5, one process": lambda: timed([py, "-c", FIVE, str(A), str(A_PRIME), str(out),
                                                       *map(str, TARGETS)], env),
            "enrich 1": lambda: timed([*mana, "enrich", "-c", str(fresh(base, work / "c")), "--recipe",
                                       str(recipes[1])], env),
            "enrich 5": lambda: timed([*mana, "enrich", "-c", str(fresh(base, work / "c")), "--recipe",
                                       str(recipes[5])], env),
            "enrich 1, no template": lambda: timed(
                [*mana, "enrich", "-c", str(fresh(base, work / "c")), "--recipe", str(recipes[1])],
                env | {"XDG_CACHE_HOME": str(work / f"empty-{time.monotonic_ns()}")},
            ),
        }
        if args.cases:
            cases = {k: v for k, v in cases.items() if k in args.cases}
        res: dict[str, list[tuple[float, float]]] = {k: [] for k in cases}
        for i in range(args.runs):  # interleaved: the machine's load falls on every case alike
            for name, run in cases.items():
                res[name].append(run())
                print(f"run {i + 1} {name}: {res[name][-1][0]:.1f} s wall, {res[name][-1][1]:.1f} s CPU",
                      file=sys.stderr, flush=True)
    publish("## Embedded default cost (bench/bench_embedded.py, generated)", report(res, src, args.runs), args.write)
    return 0


def fresh(base: Path, dest: Path) -> Path:
    shutil.rmtree(dest, ignore_errors=True)
    shutil.copytree(base, dest, ignore=shutil.ignore_patterns(".prefect*", "lock", "runs"))
    return dest


def report(res: dict[str, list[tuple[float, float]]], src: Path, runs: int) -> str:
    med = {k: (statistics.median(w for w, _ in v), statistics.median(c for _, c in v)) for k, v in res.items()}
    a1, a5 = med.get("analogize 1", (float("nan"),) * 2), med.get("analogize 5, one process", (float("nan"),) * 2)
    base = {"analogize 1": a1, "enrich 1": a1, "enrich 1, no template": a1, "analogize 5, one process": a5,
            "enrich 5": a5}
    lines = [
        "| case | wall s (median) | wall s (each run) | CPU s (median) | wall ÷ analogize | wall − analogize s |",
        "|---|---:|---|---:|---:|---:|",
    ]
    for k, (w, c) in med.items():
        bw = base[k][0]
        each = ", ".join(f"{x:.1f}" for x, _ in res[k])
        lines.append(f"| {k} | {w:.1f} | {each} | {c:.1f} | {w / bw:.2f} | {w - bw:+.1f} |")
    load = os.getloadavg()
    return "\n".join([
        *lines,
        "",
        f"- Date: {datetime.now(UTC):%Y-%m-%d %H:%M} UTC; {cpu_model()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}; load average at the end {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f}",
        f"- Command: `python bench/bench_embedded.py --runs {runs}` (code of {src.name}); {runs} runs of "
        "each case, interleaved; each `mana` a whole process on a fresh copy of a catalog of "
        "data_samples/bandai (a new catalog's first run); CPU: user + system of the process tree.",
        "- Targets: one enrich ≤ 2× and ≤ 3 s over one analogize; five ≤ 1.5× five analogies in one process.",
    ])


if __name__ == "__main__":
    sys.exit(main())
