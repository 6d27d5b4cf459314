"""What deep verification costs (run by hand): ``fsck`` against ``fsck --recompute`` on a
catalog of the sample clips enriched with ``recipes/style-elderly.toml`` (every normal clip
that is not a walk), per derived clip; and that every recomputed clip is the same.

    .venv/bin/python bench/bench_recompute.py
"""

from __future__ import annotations

import argparse
import platform
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path

from machine import cpu_model, write_section

from catalog import Catalog
from catalog.enrich import commit_outcomes, compute_batch, prepare
from catalog.fsck import fsck
from catalog.ingest import ingest
from catalog.recipe_parse import load_recipe

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--no-write", action="store_true", help="print the table, leave RESULTS.md as it is")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        cat = Catalog.create(Path(tmp) / "cat")
        assert ingest(cat, [ROOT / "data_samples" / "bandai"], workers=1).ok
        recipe = load_recipe(ROOT / "recipes" / "style-elderly.toml")
        plan = prepare(cat, recipe)
        commit_outcomes(cat, plan, compute_batch(cat.root, recipe, plan.pair_ids(), plan.todo))
        rows = []
        for label, kw in (("fsck", {}), ("fsck --recompute", {"recompute": True})):
            t0 = time.perf_counter()
            report = fsck(Catalog(cat.root), **kw)
            rows.append((label, time.perf_counter() - t0, report))
    derived = rows[1][2].recomputed
    same = [n for n in rows[1][2].notes if n.startswith("recomputed")]
    lines = [
        f"{datetime.now(UTC):%Y-%m-%d %H:%M} UTC, {cpu_model()}, Python {platform.python_version()}; "
        f"22 sample clips, {derived} derived by recipes/style-elderly.toml. "
        "Command: `.venv/bin/python bench/bench_recompute.py`.",
        "",
        "| check | wall s | per derived clip s | problems |",
        "|---|---:|---:|---:|",
    ]
    for label, seconds, report in rows:
        lines.append(f"| {label} | {seconds:.2f} | {seconds / max(derived, 1):.2f} | {len(report.problems)} |")
    lines += ["", f"The recompute's own note: {same[0] if same else 'none'}."]
    text = "\n".join(lines)
    print(text)
    if not args.no_write:
        write_section("## Deep verification (bench/bench_recompute.py)", text)


if __name__ == "__main__":
    main()
