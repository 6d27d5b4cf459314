"""How often `mana suggest-tags` proposes the right tag (catalog/suggest.py), leave-one-out.

    .venv/bin/python bench/bench_suggest.py            # dataset-2, section written to RESULTS.md
    .venv/bin/python bench/bench_suggest.py --no-write # print only

The Bandai developer set (``../shared/data_samples_src/bandai_namco_dataset2``, 168 clips) is
ingested into a new catalog; then each clip's own ``content:`` (or ``style:``) tag is hidden
and the vote of the others (``catalog.suggest.vote``, as `mana suggest-tags` runs it on the
clip view's points) proposes one. For style, the clips' content tags stay known (the style part
is centred by content group); "style, no content tags" is the vote for clips that lack both.

The threshold: the least confidence C such that the suggestions with confidence ≥ C are ≥ 98 %
right, with the share of clips they cover (per key, and both keys pooled: what `mana tag
--accept --min-confidence C` would accept).
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from machine import cpu_model, publish  # noqa: E402
from quality import DATA  # noqa: E402

from catalog.descriptors import matrix  # noqa: E402
from catalog.ingest import ingest  # noqa: E402
from catalog.similar import Space  # noqa: E402
from catalog.store import Catalog  # noqa: E402
from catalog.suggest import ACCEPT_CONFIDENCE, POWER, K, by_part, values_of, vote  # noqa: E402
from engine.descriptor import part_points  # noqa: E402

TARGET = {"content": 0.95, "style": 0.80}
RIGHT = 0.98  # accepted suggestions must be this often right


def leave_one_out(points: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(confidence, right) of each clip's vote by the others."""
    n2 = np.einsum("nd,nd->n", points, points)
    conf, right = np.zeros(len(labels)), np.zeros(len(labels), dtype=bool)
    for i in range(len(labels)):
        v = vote(points, labels, i, K, n2)
        conf[i], right[i] = v.confidence, v.value == labels[i]
    return conf, right


def threshold(conf: np.ndarray, right: np.ndarray, share: float = RIGHT) -> tuple[float, float, float]:
    """(the least C whose suggestions with confidence ≥ C are ≥ ``share`` right, the share of
    clips they cover, how often they are right); (nan, 0, nan) when no C is."""
    best = (float("nan"), 0.0, float("nan"))
    for c in np.unique(conf):
        take = conf >= c
        if right[take].mean() >= share:
            return float(c), float(take.mean()), float(right[take].mean())
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-write", action="store_true", help="print only")
    args = ap.parse_args()
    if not DATA.is_dir():
        sys.exit(f"{DATA}: not here (the developer set)")
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        cat = Catalog.create(Path(tmp) / "cat")
        report = ingest(cat, [DATA], workers=min(2, os.cpu_count() or 1))
        assert report.ok, report.failed
        clips = cat.clips()
    space = Space.of(clips)
    ingest_s = time.perf_counter() - t0
    rows, pooled = [], []
    for key in ("content", "style"):
        labels = values_of(space.clips.column("tags"), key)
        conf, right = leave_one_out(space.points[by_part(key)], labels)
        pooled.append((conf, right))
        rows.append((key, conf, right))
    x, _ = matrix(space.clips)
    labels = values_of(space.clips.column("tags"), "style")
    rows.append(("style, no content tags", *leave_one_out(part_points(x, "style", None), labels)))
    conf = np.concatenate([c for c, _ in pooled])
    right = np.concatenate([r for _, r in pooled])
    now = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    lines = [
        f"{now}, {cpu_model()}, {os.cpu_count()} cores (shared). Command: `.venv/bin/python bench/bench_suggest.py`. "
        f"{len(space.clips)} clips of dataset-2, each clip's own tag hidden and voted by the others: k = {K} "
        f"nearest labelled clips, weights (d_1/d_i)^{POWER}, confidence the winner's share (catalog/suggest.py). "
        f"Targets: content ≥ {TARGET['content']:.0%} right, style ≥ {TARGET['style']:.0%}; the threshold C is the "
        f"least whose suggestions are ≥ {RIGHT:.0%} right. Ingest and descriptors {ingest_s:.0f} s.",
        "",
        "| key | clips | right | target | C for ≥ 98 % | clips covered at C | right at C |",
        "|---|---|---|---|---|---|---|",
    ]
    for key, c, r in rows:
        cut, cover, ok = threshold(c, r)
        target = f"{TARGET[key]:.0%}" if key in TARGET else "-"
        lines.append(f"| {key} | {len(r)} | {r.mean():.1%} | {target} | {cut:.3f} | {cover:.1%} | {ok:.1%} |")
    cut, cover, ok = threshold(conf, right)
    lines.append(f"| both keys pooled | {len(right)} | {right.mean():.1%} | - | {cut:.3f} | {cover:.1%} | {ok:.1%} |")
    take = conf >= ACCEPT_CONFIDENCE
    lines += [
        "",
        f"`mana tag --accept`'s default C = {ACCEPT_CONFIDENCE} (catalog.suggest.ACCEPT_CONFIDENCE) accepts "
        f"{take.mean():.1%} of the pooled suggestions, {right[take].mean():.1%} of them right.",
    ]
    wrong = [f"{n}" for n, ok_ in zip(space.clips.column("name").to_pylist(), rows[0][2], strict=True) if not ok_]
    lines.append(f"Content wrong for: {', '.join(w.removeprefix('dataset-2_') for w in wrong) or 'none'}.")
    publish("## Suggested tags (bench/bench_suggest.py, generated)", "\n".join(lines), not args.no_write)


if __name__ == "__main__":
    main()
