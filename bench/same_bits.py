"""Fingerprints of B' on the quadruples of ``bench/quadruples.py``, to show a change of code
left every result the same to the last bit.

Each quadruple is run under a few settings that reach every stage of ``analogize``
(defaults, §3.6 retiming, cycle-aware alignment, the paper's transferred world-frame root,
the constant offset, no cleanup); the SHA-256 of B''s channels (float64 bytes), its frame time
and its numeric diagnostics are written as JSON.

    .venv/bin/python bench/same_bits.py --out before.json      # on the old code
    .venv/bin/python bench/same_bits.py --check before.json    # on the new: exit 1 on any change
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from quadruples import QUADRUPLES, sample_path  # noqa: E402

from engine.analogy import analogize  # noqa: E402
from engine.bvh import read_bvh  # noqa: E402
from engine.config import AnalogyConfig  # noqa: E402

SETTINGS = {
    "defaults": {},
    "retime": {"retime": True},
    "cycles": {"cycles": "auto", "retime": True},
    "paper-root": {"root": "transfer", "root_mode": "world"},
    "offset": {"model": "offset"},
    "no-cleanup": {"cleanup": False, "shrink": 0.0},
}


def _numbers(d: dict) -> dict:
    """Every diagnostic but the wall times, as JSON would hold it."""
    return json.loads(json.dumps({k: v for k, v in d.items() if k != "stage_ms"}, default=str))


def fingerprints() -> dict:
    clips = {}
    result = {}
    for quad in QUADRUPLES:
        for label in quad[:3]:
            if label not in clips:
                clips[label] = read_bvh(sample_path(label))
        a, ap, b = (clips[x] for x in quad[:3])
        for name, kw in SETTINGS.items():
            r = analogize(a, ap, b, AnalogyConfig(**kw))
            ch = np.ascontiguousarray(r.motion.channels, dtype=np.float64)
            result[f"{quad[0]} : {quad[1]} :: {quad[2]} [{name}]"] = {
                "channels": hashlib.sha256(ch.tobytes()).hexdigest(),
                "shape": list(ch.shape),
                "frame_time": r.motion.frame_time,
                "diagnostics": _numbers(r.diagnostics.to_dict()),
            }
    return result


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--out", type=Path, help="write the fingerprints here")
    g.add_argument("--check", type=Path, help="compare with fingerprints written before")
    args = p.parse_args()
    now = fingerprints()
    if args.out:
        args.out.write_text(json.dumps(now, indent=1) + "\n")
        print(f"{len(now)} fingerprints -> {args.out}")
        return 0
    before = json.loads(args.check.read_text())
    changed = [k for k in sorted(set(before) | set(now)) if before.get(k) != now.get(k)]
    for k in changed:
        print(f"changed: {k}")
        old, new = before.get(k) or {}, now.get(k) or {}
        for f in sorted(set(old) | set(new)):
            if old.get(f) != new.get(f):
                print(f"  {f}: {old.get(f)!r} -> {new.get(f)!r}")
    print(f"{len(now) - len(changed)} of {len(now)} the same")
    return 1 if changed else 0


if __name__ == "__main__":
    sys.exit(main())
