"""Foot sliding on a clip's own contacts: captured clips against B' after cleanup (§3.7).

The detector and measure are ``engine.footskate.own_foot_sliding`` (contacts by height and
speed found on the clip itself, its own floor; cm per contact frame), the same for captured
clips and for B'. Reference level: every captured Bandai clip in ``../shared`` (per content).
B': the data_samples/ quadruples (bench/quadruples.py), cleanup variants side by side: the
cleanup's rolling allowance ``radius`` and the second pass on B''s own contacts
(``cleanup_own``). Also the gain (engine.metrics.gain) and the largest joint change, and what
each variant does to a captured walk cleaned on its own contacts.

    .venv/bin/python bench/own_slide.py [--write]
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

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from machine import cpu_model, publish  # noqa: E402
from quadruples import QUADRUPLES, sample_path  # noqa: E402

from engine.analogy import analogize  # noqa: E402
from engine.bvh import read_bvh  # noqa: E402
from engine.config import AnalogyConfig  # noqa: E402
from engine.contacts import detect_contacts, estimate_ground, find_feet, retime_contacts  # noqa: E402
from engine.footskate import CleanupParams, cleanup, cleanup_own, own_foot_sliding  # noqa: E402
from engine.metrics import foot_sliding, gain  # noqa: E402

SHARED = ROOT.parent / "shared" / "data_samples_src" / "bandai_namco_dataset2"
NAME = re.compile(r"dataset-2_(?P<content>[a-z-]+)_(?P<style>[a-z]+)_(?P<take>\d+)\.bvh")
VARIANTS = {
    "radius 0.002, one pass (before)": (0.002, False),
    "radius 0.002 + own-contact pass": (0.002, True),
    "radius 0.001, one pass": (0.001, False),
    "radius 0.001 + own-contact pass": (0.001, True),
    "radius 0, one pass": (0.0, False),
    "radius 0 + own-contact pass (default)": (0.0, True),
}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--write", action="store_true")
    args = ap.parse_args()
    t0 = time.time()
    ref = defaultdict(list)
    folder = SHARED if SHARED.is_dir() else ROOT / "data_samples" / "bandai"
    for p in sorted(folder.glob("*.bvh")):
        m = NAME.fullmatch(p.name)
        if m:
            ref[m["content"]].append(own_foot_sliding(read_bvh(p)).per_frame)
    lines = [
        f"Machine: {cpu_model()}; {datetime.now(UTC):%Y-%m-%d %H:%M} UTC.",
        "Command: `.venv/bin/python bench/own_slide.py --write`.",
        "",
        f"Captured clips ({sum(map(len, ref.values()))} files in {folder.name}/), sliding on their own contacts,",
        "cm per contact frame: min / median / p90 / max.",
        "",
        "| content | clips | own-contact slide |",
        "|---|---|---|",
    ]
    for c, v in sorted(ref.items()):
        q = np.percentile(v, [0, 50, 90, 100])
        lines.append(f"| {c} | {len(v)} | {' / '.join(f'{x:.3f}' for x in q)} |")
    allv = np.concatenate(list(ref.values()))
    q = np.percentile(allv, [0, 50, 90, 100])
    lines.append(f"| **all** | {allv.size} | {' / '.join(f'{x:.3f}' for x in q)} |")
    lines += [
        "",
        "B' of the data_samples/ quadruples (default analogy, cleanup variants): own-contact slide after",
        "cleanup / B's carried contacts' slide after / gain / largest joint change (deg); the truth's",
        "own-contact slide for reference.",
        "",
        "| quadruple | truth own | " + " | ".join(VARIANTS) + " |",
        "|---|---|" + "---|" * len(VARIANTS),
    ]
    summary = defaultdict(list)
    for qa, qap, qb, qt in QUADRUPLES:
        b, truth = read_bvh(sample_path(qb)), read_bvh(sample_path(qt))
        r = analogize(read_bvh(sample_path(qa)), read_bvh(sample_path(qap)), b, AnalogyConfig(cleanup=False))
        feet = find_feet(b.skeleton)
        carried = retime_contacts(detect_contacts(b, feet, estimate_ground(b, feet)), r.retiming.b_of_b_prime)
        cells = []
        for name, (radius, own) in VARIANTS.items():
            cl = (cleanup_own if own else cleanup)(r.motion, carried, CleanupParams(radius=radius))
            o = own_foot_sliding(cl.motion, feet).per_frame
            c = foot_sliding(cl.motion, carried).per_frame
            g = gain(b, cl.motion, truth)
            summary[name].append((o, c, g, cl.max_joint_change))
            cells.append(f"{o:.3f} / {c:.3f} / {g:.3f} / {cl.max_joint_change:.0f}")
        head = f"| {qb}→{qt.split('_')[1]} | {own_foot_sliding(truth).per_frame:.3f} | "
        lines.append(head + " | ".join(cells) + " |")
    med = [np.median(np.array(v), axis=0) for v in summary.values()]
    lines.append("| median | | " + " | ".join(f"{m[0]:.3f} / {m[1]:.3f} / {m[2]:.3f} / {m[3]:.0f}" for m in med) + " |")
    walk = read_bvh(sample_path("walk_normal_001"))
    feet = find_feet(walk.skeleton)
    own = detect_contacts(walk, feet)
    lines += [
        "",
        "A captured walk (walk_normal_001) cleaned on its own contacts, leg joint change (deg) max / mean:",
        "",
    ]
    for name, (radius, twice) in VARIANTS.items():
        cl = (cleanup_own if twice else cleanup)(walk, own, CleanupParams(radius=radius))
        legs = sorted(
            {
                int(j)
                for a in feet.ankles
                for j in (a, walk.skeleton.parents[a], walk.skeleton.parents[walk.skeleton.parents[a]])
            }
        )
        ch = cl.joint_change[:, legs]
        share = np.mean(ch.max(axis=1) > 1.0)
        lines.append(f"- {name}: {cl.max_joint_change:.2f} / {ch.mean():.3f}; frames over 1 deg: {share:.0%}")
    lines.append(f"\n({time.time() - t0:.0f} s)")
    text = "\n".join(lines)
    publish("## Foot sliding on a clip's own contacts (bench/own_slide.py)", text, args.write)


if __name__ == "__main__":
    main()
