"""How good B' is, on every quadruple of the Bandai developer set that has a captured truth.

Run by hand (results into bench/RESULTS.md, a plot into bench/quality.png):

    .venv/bin/python bench/quality.py                 # every variant, both halves, write RESULTS
    .venv/bin/python bench/quality.py --half tune     # the tuning half only (choose defaults)
    .venv/bin/python bench/quality.py --variants defaults,offset --no-write
    .venv/bin/python bench/quality.py --agreement     # how far the examples point at the truth

Cases (``../shared/data_samples_src/bandai_namco_dataset2``, 168 files, SOURCES.md):

* neutral → style: A = walk_normal_t, A' = walk_S_t, B = C_normal_u, truth = C_S_u for every
  content C other than walk, every style S and every take pairing t, u within a half;
* style → style: A = walk_S1_t, A' = walk_S2_t, B = C_S1_u, truth = C_S2_u, for each ordered
  pair of styles, with t the first walk take of the half.

Groups: "direction" (walk → walk-turn-*), "locomotion" (walk → run), "in-place" (waves, raises).

Split by take, fixed before any tuning: a clip is in the held-out half when its take number
is even (002, 004, 006); of the contents with a single take, wave-left-hand and
raise-up-left-hand are held out and wave-both-hands is tuned on. A case belongs to a half
when all four of its clips do. Defaults are chosen on "tune" only; "held" is reported.

Scores, per case and variant (NOTES "How a result is scored"): d(B', truth) and gain =
d(B, truth) / d(B', truth) (engine.metrics); the cadence of B' (steps per second from its
own foot contacts, engine.contacts) against the truth's, for locomotion; a style classifier
(nearest style centroid of per-joint rotation means and spreads plus cadence, each clip
centred by the neutral take of its content, trained on the captured clips of the tuning half)
asked which style B' shows; and the wall time of the analogy.

Per-case results are cached under out/quality/<code>/ (code = a hash of engine/*.py, keys also
hash the variant's settings), so a rerun recomputes only after a change; MANA_QUALITY_CODE=<code>
reads an earlier engine's results instead (sound only when nothing since can change them).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import sys
import time
from collections import defaultdict
from dataclasses import dataclass
from functools import cache
from multiprocessing import get_context
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from engine import descriptor  # noqa: E402
from engine.analogy import analogize  # noqa: E402
from engine.bvh import read_bvh  # noqa: E402
from engine.config import AnalogyConfig  # noqa: E402
from engine.descriptor import cadence  # noqa: E402
from engine.kinematics import local_rotations, positions  # noqa: E402
from engine.metrics import pose_distance  # noqa: E402
from engine.model import Weights  # noqa: E402
from engine.motion import Motion, travelling_root  # noqa: E402
from engine.represent import mean_rotations  # noqa: E402

DATA = Path(
    os.environ.get("MANA_QUALITY_DATA", ROOT.parent / "shared" / "data_samples_src" / "bandai_namco_dataset2")
)
CACHE = ROOT / "out" / "quality"
STYLES = ("active", "elderly", "exhausted", "feminine", "masculine", "youthful")
ALL_STYLES = ("normal", *STYLES)
HELD_SINGLE = {"wave-left-hand", "raise-up-left-hand"}
LOCOMOTION_GROUPS = ("direction", "locomotion")

# name -> AnalogyConfig keywords (weights as (w_a, w_b, mu)); None: B itself; "truth": the capture.
VARIANTS: dict[str, dict | None | str] = {
    "B": None,
    "truth": "truth",
    "offset": {"model": "offset", "retime": False, "cleanup": False},
    "offset+cleanup": {"model": "offset", "retime": False},
    "paper": {"weights": (2.0, 2.0, 0.0), "root_mode": "world"},
    "defaults": {},
    "defaults-nocleanup": {"cleanup": False},
    "no-retime": {"retime": False},
    "no-retime-nocleanup": {"retime": False, "cleanup": False},
}
for _root in ("keep",):
    for _rt in (True, False):
        for _cl in (True, False):
            VARIANTS[f"{_root}{'' if _rt else '-noretime'}{'' if _cl else '-nocleanup'}"] = {
                "root": _root, "retime": _rt, "cleanup": _cl}
VARIANTS["offset-keep"] = {"model": "offset", "retime": False, "cleanup": False, "root": "keep"}
for _w in (2.0, 8.0, 32.0, 128.0):
    for _mu in (0.1, 1.0):
        VARIANTS[f"w{_w:g}-mu{_mu:g}-noretime"] = {"weights": (_w, _w, _mu), "retime": False}
# Cycle-aware alignment (engine/cycles.py) against the DTW, with and without §3.6.
VARIANTS["cycles"] = {"cycles": "auto"}
VARIANTS["cycles-noretime"] = {"cycles": "auto", "retime": False}
VARIANTS["cycles1"] = {"cycles": "auto", "cycles_per_pair": 1}
VARIANTS["cycles2"] = {"cycles": "auto", "cycles_per_pair": 2}
for _s in (0.25, 0.5, 0.75):
    VARIANTS[f"shrink{_s:g}-noretime"] = {"shrink": _s, "retime": False}
# The fit grid: without retiming and cleanup, so that only the pose model differs.
for _w in (8.0, 32.0, 128.0):
    for _mu in (0.1, 1.0):
        for _s in (0.0, 0.5, 0.8):
            VARIANTS[f"fit-w{_w:g}-mu{_mu:g}-s{_s:g}"] = {
                "weights": (_w, _w, _mu), "shrink": _s, "retime": False, "cleanup": False}
# Candidates for the defaults, spelled out (not "whatever the defaults are"), from the fit
# chosen on the tuning half (fit-w8-mu0.1-s0.5: see RESULTS.md).
_NEW = {"weights": (8.0, 8.0, 0.1), "shrink": 0.5, "root": "auto", "retime": True, "cleanup": True}
VARIANTS["new"] = _NEW
VARIANTS["new-noretime"] = {**_NEW, "retime": False}
VARIANTS["new-nocleanup"] = {**_NEW, "cleanup": False}
VARIANTS["new-noretime-nocleanup"] = {**_NEW, "retime": False, "cleanup": False}
VARIANTS["new-transfer"] = {**_NEW, "root": "transfer"}
# Cleanup whose root path follows the planted feet (engine/glide.py), share of the slide.
for _g in (0.5, 1.0):
    VARIANTS[f"glide{_g:g}"] = {"cleanup_glide": _g}
    VARIANTS[f"glide{_g:g}-noroot"] = {"cleanup_glide": _g, "cleanup_root_height": False}
VARIANTS["noroot"] = {"cleanup_root_height": False}
# The cleanup before the glide (the defaults until ENGINE_VERSION 3), spelled out.
VARIANTS["pin-cleanup"] = {"cleanup_glide": 0.0, "cleanup_root_height": True}
# Per-joint share of the change by how alike B and A move the joint (engine/gate.py).
for _s in (1.0, 2.0, 4.0):
    VARIANTS[f"gate{_s:g}"] = {"gate": _s}
    VARIANTS[f"glide1-noroot-gate{_s:g}"] = {"cleanup_glide": 1.0, "cleanup_root_height": False, "gate": _s}
# The fit again under the current cleanup (the grid above was chosen without it).
for _w in (8.0, 32.0, 128.0):
    for _mu in (0.1, 1.0):
        for _s in (0.3, 0.5, 0.7):
            VARIANTS[f"now-w{_w:g}-mu{_mu:g}-s{_s:g}"] = {"weights": (_w, _w, _mu), "shrink": _s}
# Which examples: "oracle" fits B -> truth itself (A = B, A' = the truth: a ceiling for each
# model, not a method); "all-takes" gives every walk take of the case's half as example pairs.
VARIANTS["oracle-offset"] = {"model": "offset", "retime": False, "cleanup": False, "examples": "oracle"}
VARIANTS["oracle-offset+cleanup"] = {"model": "offset", "retime": False, "examples": "oracle"}
VARIANTS["all-takes"] = {"examples": "all-takes"}
VARIANTS["all-takes-nocleanup"] = {"cleanup": False, "examples": "all-takes"}
VARIANTS["offset-all-takes"] = {"model": "offset", "retime": False, "cleanup": False, "examples": "all-takes"}
for _s in (0.3, 0.7):
    VARIANTS[f"all-takes-s{_s:g}"] = {"shrink": _s, "examples": "all-takes"}
VARIANTS["old-defaults"] = {"weights": (8.0, 8.0, 0.1), "shrink": 0.0, "root": "transfer", "retime": True,
                            "cleanup": True}


@dataclass(frozen=True)
class Case:
    kind: str  # "neutral" or "style"
    group: str
    half: str  # "tune" or "held"
    a: str
    a_prime: str
    b: str
    truth: str
    target: str  # the style B' should show

    @property
    def id(self) -> str:
        return f"{self.a}+{self.a_prime}+{self.b}+{self.truth}"


@cache
def _labels() -> dict[tuple[str, str], list[int]]:
    takes: dict[tuple[str, str], list[int]] = defaultdict(list)
    for p in sorted(DATA.glob("dataset-2_*.bvh")):
        m = re.fullmatch(r"dataset-2_(.+)_([a-z]+)_(\d{3})\.bvh", p.name)
        if m:
            takes[(m[1], m[2])].append(int(m[3]))
    return takes


def half_of(content: str, take: int, n_takes: int) -> str:
    if n_takes == 1:
        return "held" if content in HELD_SINGLE else "tune"
    return "held" if take % 2 == 0 else "tune"


def group_of(content: str) -> str:
    if content.startswith("walk-turn"):
        return "direction"
    if content == "run":
        return "locomotion"
    return "in-place"


def label(content: str, style: str, take: int) -> str:
    return f"{content}_{style}_{take:03d}"


def cases() -> list[Case]:
    takes = _labels()
    contents = sorted({c for c, _ in takes} - {"walk"})
    walk = takes[("walk", "normal")]
    out = []
    for half in ("tune", "held"):
        walks = [t for t in walk if half_of("walk", t, len(walk)) == half]
        targets = [
            (c, u) for c in contents for u in takes[(c, "normal")] if half_of(c, u, len(takes[(c, "normal")])) == half
        ]
        for s in STYLES:
            for t in walks:
                for c, u in targets:
                    out.append(Case("neutral", group_of(c), half, label("walk", "normal", t), label("walk", s, t),
                                    label(c, "normal", u), label(c, s, u), s))
        for s1 in STYLES:
            for s2 in STYLES:
                if s1 == s2:
                    continue
                for c, u in targets:
                    a, ap = label("walk", s1, walks[0]), label("walk", s2, walks[0])
                    out.append(Case("style", group_of(c), half, a, ap, label(c, s1, u), label(c, s2, u), s2))
    return out


@cache
def clip(name: str) -> Motion:
    return read_bvh(DATA / f"dataset-2_{name}.bvh")


def config_of(kw: dict) -> AnalogyConfig:
    kw = dict(kw)
    kw.pop("examples", None)
    if "weights" in kw:
        kw["weights"] = Weights(*kw["weights"])
    return AnalogyConfig(**kw)


def examples_of(case: Case, which: str | None) -> tuple[Motion | list[Motion], Motion | list[Motion]]:
    """A and A' of a case: its own pair, every walk take of its half (same two styles), or the
    oracle pair (B, truth)."""
    if which is None:
        return clip(case.a), clip(case.a_prime)
    if which == "oracle":
        return clip(case.b), clip(case.truth)
    takes = _labels()[("walk", "normal")]
    walks = [t for t in takes if half_of("walk", t, len(takes)) == case.half]
    s1, s2 = case.a.split("_")[1], case.a_prime.split("_")[1]
    return [clip(label("walk", s1, t)) for t in walks], [clip(label("walk", s2, t)) for t in walks]


# Bump when what run_one measures changes: cached results carry it in their key.
MEASURES = "3"


@cache
def code_version() -> str:
    if os.environ.get("MANA_QUALITY_CODE"):
        # Reuse the results of an earlier engine: only sound when the change since then cannot
        # alter the variants run (a change of defaults, every variant spelling out its settings).
        return os.environ["MANA_QUALITY_CODE"]
    h = hashlib.sha1(MEASURES.encode())
    for p in sorted((ROOT / "engine").glob("*.py")):
        h.update(p.read_bytes())
    return h.hexdigest()[:10]


def cache_path(case: Case, variant: str) -> Path:
    spec = json.dumps(VARIANTS[variant], sort_keys=True)
    key = hashlib.sha1(f"{code_version()}|{spec}|{case.id}".encode()).hexdigest()[:16]
    return CACHE / code_version() / f"{key}.json"


@cache
def _reference():
    m = clip("walk_normal_001")
    root = travelling_root(m.skeleton, [m])
    joints = np.arange(root + 1, m.skeleton.n_joints)
    return joints, mean_rotations(local_rotations(m)[:, joints])


def style_features(m: Motion) -> np.ndarray:
    """The style classifier's features (``engine.descriptor.style_features``), relative to the
    fixed reference of walk_normal_001 (so that no component sits near |r| = π)."""
    joints, ref = _reference()
    return descriptor.style_features(m, ref, joints)


@cache
def clip_features(name: str) -> np.ndarray:
    return style_features(clip(name))


def ground_speed(m: Motion) -> float:
    """Mean horizontal speed of the travelling root, units per second (net travel over duration)."""
    root = travelling_root(m.skeleton, [m])
    p = positions(m)[:, root, [0, 2]]
    return float(np.linalg.norm(p[-1] - p[0]) / m.duration)


def run_case(job: tuple[Case, list[str]]) -> list[dict]:
    """Every variant of one case (cached one by one); what B and the truth need is computed once."""
    case, variants = job
    out, todo = [], []
    for v in variants:
        try:
            out.append(json.loads(cache_path(case, v).read_text()))
        except (OSError, ValueError):  # missing or damaged: (re)computed
            todo.append(v)
    if not todo:
        return out
    b, truth = clip(case.b), clip(case.truth)
    d_b = pose_distance(b, truth)
    shared = {"cadence_truth": cadence(truth), "speed_truth": ground_speed(truth)}
    for variant in todo:
        spec = VARIANTS[variant]
        t0 = time.perf_counter()
        error = ""
        diag = None
        if spec is None:
            motion = b
        elif spec == "truth":
            motion = truth
        else:
            try:
                a, a_prime = examples_of(case, spec.get("examples"))
                result = analogize(a, a_prime, b, config_of(spec))
                motion, diag = result.motion, result.diagnostics
            except Exception as e:  # noqa: BLE001 - a failed case is a result to report, not a crash
                motion, error = b, f"{type(e).__name__}: {e}"
        seconds = time.perf_counter() - t0 if isinstance(spec, dict) else 0.0
        d = pose_distance(motion, truth) if spec != "truth" else 0.0
        rec = {
            "case": case.id, "variant": variant, "d_b": d_b, "d": d, "gain": d_b / d if d > 0 else float("inf"),
            "seconds": seconds, "cadence": cadence(motion), "speed": ground_speed(motion), **shared,
            "features": style_features(motion).tolist(), "error": error,
            # Foot sliding after cleanup (cm per contact frame) on B's carried contacts and on B''s
            # own (None: no contact of its own found), and the cleanup's largest joint change.
            "slide": diag.foot_slide_after if diag else None,
            "slide_own": diag.foot_slide_own_after if diag else None,
            "joint_change": diag.cleanup_max_joint_change if diag else None,
            "penetration": diag.penetration_after if diag else None,
        }
        path = cache_path(case, variant)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(json.dumps(rec))
        tmp.replace(path)
        out.append(rec)
    return out


def _die_with_parent() -> None:
    """Pool workers end when the benchmark does (Linux: PR_SET_PDEATHSIG), even if it is killed."""
    try:
        import ctypes
        import signal

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)
    except OSError:
        pass


class StyleClassifier:
    """Nearest style centroid of z-scored, content-centred clip features
    (``engine.descriptor.Centroids``).

    Every clip's features are taken relative to the neutral take of the same content and take
    (C_normal_u): what the style changed, not what the motion is. Trained on the captured clips
    of the tuning half.
    """

    def __init__(self, train: list[str]):
        rows, ys = [], []
        for name in train:
            c, s, u = name.rsplit("_", 2)
            rows.append(self.centred(clip_features(name), c, int(u)))
            ys.append(s)
        self.model = descriptor.Centroids.fit(np.array(rows), ys)

    @staticmethod
    def centred(f: np.ndarray, content: str, take: int) -> np.ndarray:
        return f - clip_features(label(content, "normal", take))

    def predict(self, f: np.ndarray, content: str, take: int) -> str:
        return self.model.predict(self.centred(np.asarray(f), content, take))


def tuning_clips(all_cases: list[Case]) -> list[str]:
    takes = _labels()
    out = []
    for (c, s), us in takes.items():
        for u in us:
            if half_of(c, u, len(takes[(c, "normal")])) == "tune":
                out.append(label(c, s, u))
    return sorted(out)


def summarise(recs: dict[tuple[str, str], dict], subset: list[Case], variants: list[str], clf: StyleClassifier):
    """Rows of (variant, group, n, median d, median gain, improved, beats offset, worst, ms, cadence err, style)."""
    rows = []
    for group in ("all", "direction", "locomotion", "in-place"):
        cs = [c for c in subset if group == "all" or c.group == group]
        if not cs:
            continue
        for v in variants:
            r = [recs[(c.id, v)] for c in cs]
            g = np.array([x["gain"] for x in r])
            off = np.array([recs[(c.id, "offset")]["gain"] for c in cs])
            loco = [x for c, x in zip(cs, r, strict=True) if c.group in LOCOMOTION_GROUPS]
            cad = np.median([abs(x["cadence"] - x["cadence_truth"]) for x in loco]) if loco else float("nan")
            hits = [
                clf.predict(x["features"], c.b.rsplit("_", 2)[0], int(c.b.rsplit("_", 2)[2])) == c.target
                for c, x in zip(cs, r, strict=True)
            ]
            slide = [x["slide"] for x in r if x.get("slide") is not None]
            own = [x["slide_own"] for x in r if x.get("slide_own") is not None]
            rows.append({
                "variant": v, "group": group, "n": len(cs), "median_d": float(np.median([x["d"] for x in r])),
                "median_gain": float(np.median(g)), "improved": float(np.mean(g > 1.0)),
                "beats_offset": float(np.mean(g >= off)), "worst": float(g.min()),
                "ms": float(np.median([x["seconds"] for x in r]) * 1e3), "cadence_err": float(cad),
                "style": float(np.mean(hits)), "errors": sum(bool(x["error"]) for x in r),
                "slide": float(np.median(slide)) if slide else float("nan"),
                "slide_own": float(np.median(own)) if own else float("nan"),
                "own_missing": sum(x.get("slide_own") is None for x in r) if slide else 0,
                "joint_change": float(np.median([x["joint_change"] for x in r if x.get("joint_change") is not None]
                                                or [np.nan])),
                "penetration_max": float(max([x["penetration"] for x in r if x.get("penetration") is not None]
                                             or [np.nan])),
            })
    return rows


def agreement(subset: list[Case]) -> list[dict]:
    """How far the examples' change points where the target's does, per group.

    Per case, the change of the per-joint mean rotations (the classifier's mean features,
    radians) from A to A' (``da``) and from B to the truth (``db``), and their cosine. Moving B's
    means by any multiple k of ``da`` leaves at best |db|·sqrt(1 − cos²) of the way, so
    1 / sqrt(1 − cos²) (1 when cos ≤ 0) bounds what scaling the examples' constant change can
    gain in that space: a ceiling for the offset, not for a model that varies in time.
    """
    k = len(_reference()[0]) * 3
    rows = []
    for group in ("all", "direction", "locomotion", "in-place"):
        cos = []
        for c in subset:
            if group in ("all", c.group):
                da = clip_features(c.a_prime)[:k] - clip_features(c.a)[:k]
                db = clip_features(c.truth)[:k] - clip_features(c.b)[:k]
                cos.append(float(da @ db / (np.linalg.norm(da) * np.linalg.norm(db))))
        if cos:
            x = np.array(cos)
            bound = 1 / np.sqrt(1 - np.clip(x, 0, None) ** 2)
            rows.append({"group": group, "n": len(x), "cos": float(np.median(x)),
                         "cos_p10": float(np.quantile(x, 0.1)), "opposed": float(np.mean(x < 0)),
                         "bound": float(np.median(bound)), "bound_125": float(np.mean(bound >= 1.25))})
    return rows


def agreement_table(rows: list[dict]) -> str:
    lines = ["| group | n | median cos(A→A', B→truth) | 10th percentile | cos < 0 | median bound | bound ≥ 1.25 |",
             "|---|---|---|---|---|---|---|"]
    lines += [f"| {r['group']} | {r['n']} | {r['cos']:.2f} | {r['cos_p10']:.2f} | {r['opposed']:.0%} | {r['bound']:.3f}"
              f" | {r['bound_125']:.0%} |" for r in rows]
    return "\n".join(lines)


def table(rows: list[dict]) -> str:
    head = ("| variant | group | n | median d (cm) | median gain | improved | ≥ offset | worst | ms/analogy "
            "| \\|cadence err\\| (steps/s) | style recognised | slide carried / own (cm/frame) |"
            "\n|---|---|---|---|---|---|---|---|---|---|---|---|")
    lines = [head]
    for r in rows:
        lines.append(
            f"| {r['variant']} | {r['group']} | {r['n']} | {r['median_d']:.2f} | {r['median_gain']:.3f} | "
            f"{r['improved']:.0%} | {r['beats_offset']:.0%} | {r['worst']:.3f} | {r['ms']:.0f} | "
            f"{r['cadence_err']:.3f} | {r['style']:.0%} | {r['slide']:.3f} / {r['slide_own']:.3f}"
            + (f" ({r['own_missing']} without own contacts)" if r["own_missing"] else "") + " |"
            + (f" {r['errors']} failed" if r["errors"] else "")
        )
    return "\n".join(lines)


def plot(recs, subset: list[Case], variants: list[str], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shown = [v for v in variants if v not in ("B", "truth")]
    fig, ax = plt.subplots(figsize=(max(8, 0.6 * len(shown)), 5))
    data = [np.log2([recs[(c.id, v)]["gain"] for c in subset]) for v in shown]
    ax.boxplot(data, whis=(0, 100))
    ax.set_xticks(range(1, len(shown) + 1), shown, rotation=60, ha="right", fontsize=8)
    ax.axhline(0.0, color="k", lw=0.8)
    ax.axhline(np.log2(1.25), color="g", lw=0.8, ls="--", label="target median 1.25")
    ax.axhline(np.log2(0.9), color="r", lw=0.8, ls="--", label="floor 0.9")
    ax.set_ylabel("log2 gain = log2 d(B, truth) / d(B', truth)")
    ax.set_title(f"held-out half: {len(subset)} quadruples (whiskers: min-max)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--half", choices=["tune", "held", "both"], default="both")
    p.add_argument("--variants", default=",".join(VARIANTS))
    p.add_argument("--kind", choices=["neutral", "style", "both"], default="both")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--groups", default="direction,locomotion,in-place", help="comma-separated case groups to run")
    p.add_argument("--no-write", action="store_true", help="print only; leave RESULTS.md and the plot alone")
    p.add_argument("--json", type=Path, help="also write the summary rows here")
    p.add_argument("--agreement", action="store_true",
                   help="only print how far the examples' change agrees with the truth's (no analogies run)")
    args = p.parse_args(argv)
    if not DATA.is_dir():
        print(f"no data at {DATA} (set MANA_QUALITY_DATA)", file=sys.stderr)
        return 2
    variants = args.variants.split(",")
    unknown = [v for v in variants if v not in VARIANTS]
    if unknown:
        print(f"unknown variants: {', '.join(unknown)}", file=sys.stderr)
        return 2
    for need in ("B", "truth", "offset"):
        if need not in variants:
            variants.insert(0, need)
    every = cases()
    halves = ["tune", "held"] if args.half == "both" else [args.half]
    groups = set(args.groups.split(","))
    chosen = [c for c in every if c.half in halves and args.kind in ("both", c.kind) and c.group in groups]
    if args.agreement:
        for half in halves:
            rows = agreement([c for c in chosen if c.half == half])
            print(f"### {half} half: the examples' change against the truth's ({rows[0]['n']} cases)\n\n"
                  f"{agreement_table(rows)}\n")
        return 0
    jobs = [(c, variants) for c in chosen]
    t0 = time.perf_counter()
    recs: dict[tuple[str, str], dict] = {}
    with get_context("fork").Pool(args.jobs, initializer=_die_with_parent) as pool:
        for k, batch in enumerate(pool.imap_unordered(run_case, jobs), 1):
            for rec in batch:
                recs[(rec["case"], rec["variant"])] = rec
            if k % 20 == 0 or k == len(jobs):
                print(f"  {k}/{len(jobs)} cases in {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    clf = StyleClassifier(tuning_clips(every))
    out = []
    summary = {}
    for half in halves:
        for kind in (["neutral", "style"] if args.kind == "both" else [args.kind]) + (
            ["all"] if args.kind == "both" else []
        ):
            subset = [c for c in chosen if c.half == half and kind in ("all", c.kind)]
            rows = summarise(recs, subset, variants, clf)
            summary[f"{half}/{kind}"] = rows
            out.append(f"### {half} half, {kind} cases ({len(subset)})\n\n{table(rows)}\n")
    text = "\n".join(out)
    print(text)
    if args.json:
        args.json.write_text(json.dumps(summary, indent=1))
    if not args.no_write and "held" in halves:
        from machine import cpu_model, write_section

        held = [c for c in chosen if c.half == "held"]
        plot(recs, held, variants, ROOT / "bench" / "quality.png")
        head = (
            f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {cpu_model()}, {os.cpu_count()} cores (shared),"
            f" engine code {code_version()}."
            f" Command: `.venv/bin/python bench/quality.py {' '.join(argv or sys.argv[1:])}`."
            " Gains are d(B, truth) / d(B', truth); \"≥ offset\" is the share of cases where the variant's gain is at"
            " least the constant offset's; cadence error is |steps/s of B' − steps/s of the truth| over the locomotion"
            " cases (median); style recognised is the share of cases the classifier names the target style."
        )
        write_section("## Quality benchmark tables (bench/quality.py, generated)", head + "\n\n" + text)
    print(f"{len(recs)} results in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())

