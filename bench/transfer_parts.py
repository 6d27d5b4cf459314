"""Which parts of a body take the examples' change: per joint group, or by range of motion.

Run by hand on the quality benchmark's cases (bench/quality.py), no cleanup, scored by
``engine.metrics.pose_distance`` (results in bench/RESULTS.md, "Cleanup that keeps the poses"):

    .venv/bin/python bench/transfer_parts.py groups --groups in-place --half tune
    .venv/bin/python bench/transfer_parts.py spread --groups direction,locomotion --half tune

``groups``: each joint group (trunk = spine/chest/neck/head, arms, legs, the travelling root's
DOFs) given B itself, the constant offset, the shrunk model (0.5, the default) or the full
model, the other groups keeping the default. ``spread``: each joint takes the share
exp(−z²/2σ²) of the default change, z from the difference of means, of spreads (the
``engine.gate`` measure), or both.
"""

from __future__ import annotations

import argparse
import re
import sys
from multiprocessing import get_context
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

import quality as Q  # noqa: E402

from engine.analogy import analogize  # noqa: E402
from engine.config import AnalogyConfig  # noqa: E402
from engine.contacts import find_feet  # noqa: E402
from engine.metrics import pose_distance  # noqa: E402
from engine.represent import from_matrix, to_matrix  # noqa: E402

GROUPS = ("trunk", "arms", "legs", "root")
CHOICES = ("B", "off", "s05", "full")
SIGMAS = (0.5, 1.0, 2.0, 4.0)
_ARM = re.compile(r"(shoulder|clavicle|collar|arm|elbow|wrist|hand)", re.IGNORECASE)


def dof_groups(layout, feet) -> np.ndarray:
    """Group index (into GROUPS) of every DOF: legs below each leg's hip (ankle -> knee -> hip),
    arms below the topmost arm-named joint, the root's own DOFs, the rest trunk."""
    sk = layout.skeleton
    by_joint = np.zeros(sk.n_joints, dtype=np.int64)

    def subtree(top: int) -> np.ndarray:
        inside = np.zeros(sk.n_joints, dtype=bool)
        inside[top] = True
        for j in range(top + 1, sk.n_joints):
            inside[j] = sk.parents[j] >= 0 and inside[sk.parents[j]]
        return inside

    for j, name in enumerate(sk.names):
        p = sk.parents[j]
        if _ARM.search(name) and (p < 0 or not _ARM.search(sk.names[p])):
            by_joint[subtree(j)] = 1
    for a in feet.ankles:
        by_joint[subtree(int(sk.parents[sk.parents[a]]))] = 2
    index = {n: j for j, n in enumerate(sk.names)}
    return np.array([3 if n.startswith("root.") else by_joint[index[n.rsplit(".", 1)[0]]] for n in layout.names])


def combos() -> list[dict[str, str]]:
    out = [dict.fromkeys(GROUPS, "s05")]
    for g in GROUPS:
        for c in CHOICES:
            if c != "s05":
                out.append({**dict.fromkeys(GROUPS, "s05"), g: c})
    return out


def _score(b, truth, x, layout, xb, keep) -> float:
    if keep:
        x[:, layout.path] = xb[:, layout.path]
    return pose_distance(b, truth) / pose_distance(from_matrix(x, layout, template=b), truth)


def run_groups(c: Q.Case) -> list[float]:
    a, ap, b, truth = (Q.clip(x) for x in (c.a, c.a_prime, c.b, c.truth))
    full = analogize(a, ap, b, AnalogyConfig(cleanup=False, shrink=0.0))
    off = analogize(a, ap, b, AnalogyConfig(cleanup=False, model="offset"))
    layout = full.layout
    xb = to_matrix(b, layout)
    outs = {"B": xb, "full": full.model.apply(xb), "off": off.model.apply(xb)}
    outs["s05"] = 0.5 * outs["full"] + 0.5 * outs["off"]
    grp = dof_groups(layout, find_feet(b.skeleton))
    res = []
    for cb in combos():
        x = xb.copy()
        for gi, g in enumerate(GROUPS):
            x[:, grp == gi] = outs[cb[g]][:, grp == gi]
        res.append(_score(b, truth, x, layout, xb, full.diagnostics.root == "keep"))
    return res


def run_spread(c: Q.Case) -> list[float]:
    a, ap, b, truth = (Q.clip(x) for x in (c.a, c.a_prime, c.b, c.truth))
    r = analogize(a, ap, b, AnalogyConfig(cleanup=False))
    layout = r.layout
    xb, xa = to_matrix(b, layout), to_matrix(a, layout)
    out = r.model.apply(xb)
    sd_a = np.maximum(xa.std(0), np.where(layout.angular, 0.02, 0.5))
    z_mean = np.abs(xb.mean(0) - xa.mean(0)) / sd_a
    z_spread = np.abs(np.log(np.maximum(xb.std(0), 1e-3) / np.maximum(xa.std(0), 1e-3)))
    joint = np.array([n.rsplit(".", 1)[0] for n in layout.names])
    keep = r.diagnostics.root == "keep"
    res = [pose_distance(b, truth) / pose_distance(r.motion, truth)]
    for z in (z_mean, z_spread, z_mean + z_spread):
        zj = np.array([z[joint == j].max() for j in joint])
        for s in SIGMAS:
            k = np.exp(-0.5 * (zj / s) ** 2)
            res.append(_score(b, truth, xb + k * (out - xb), layout, xb, keep))
    return res


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("mode", choices=["groups", "spread"])
    p.add_argument("--groups", default="in-place")
    p.add_argument("--half", choices=["tune", "held"], default="tune")
    p.add_argument("--jobs", type=int, default=2)
    args = p.parse_args()
    cases = [c for c in Q.cases() if c.half == args.half and c.group in args.groups.split(",")]
    fn = run_groups if args.mode == "groups" else run_spread
    with get_context("fork").Pool(args.jobs, initializer=Q._die_with_parent) as pool:
        gains = np.array(pool.map(fn, cases, chunksize=4))
    if args.mode == "groups":
        labels = [" ".join(f"{g}={cb[g]}" for g in GROUPS) for cb in combos()]
    else:
        labels = ["ungated"] + [f"{w} sigma {s:g}" for w in ("means", "spreads", "both") for s in SIGMAS]
    print(f"{len(cases)} cases ({args.half} half, {args.groups}): median gain / improved / worst")
    for label, g in zip(labels, gains.T, strict=True):
        print(f"{label:40s} {np.median(g):.3f} / {np.mean(g > 1):.0%} / {g.min():.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
