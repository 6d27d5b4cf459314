"""Deep verification: a derived clip recomputed from its recorded lineage, as a scrub does.

A derived clip's row names its parents (the example pairs A_k, A'_k and the target B, by clip
id and digest), the engine settings in full and the engine version. Recomputing B' from them
and comparing the content digest with the row's finds a forged clip (data and digest rewritten
together, which fsck's own digest check cannot see) and a nondeterministic engine alike.
"""

from __future__ import annotations

import json
import random
import time
from dataclasses import dataclass

from engine import ENGINE_VERSION
from engine import params as engine_params
from engine.analogy import analogize
from engine.errors import EngineError
from engine.motion import Motion

from .errors import CatalogError, first_line
from .identity import motion_digest
from .store import Catalog


@dataclass(frozen=True)
class Recomputed:
    """One derived clip recomputed: ``status`` "same", "differs" or "skipped" (``why``)."""

    clip_id: str
    status: str
    why: str = ""
    seconds: float = 0.0


def derived_ids(catalog: Catalog, sample: int | None = None, seed: int = 0) -> list[str]:
    """The derived clips to recompute: all, or ``sample`` of them drawn with ``seed``."""
    t = catalog.table()
    ids = [r["clip_id"] for r in t.select(["clip_id", "kind"]).to_pylist() if r["kind"] == "derived"]
    if sample is not None and sample < len(ids):
        ids = sorted(random.Random(seed).sample(ids, sample))
    return ids


def recompute(catalog: Catalog, clip_id: str) -> Recomputed:
    """Recompute one derived clip from its lineage and compare digests."""
    t0 = time.perf_counter()
    row = catalog.row(clip_id)

    def done(status: str, why: str = "") -> Recomputed:
        return Recomputed(row["clip_id"], status, why, time.perf_counter() - t0)

    if row["engine_version"] != ENGINE_VERSION:
        return done("skipped", f"made by engine version {row['engine_version']}, this mana has {ENGINE_VERSION}")
    try:
        settings = json.loads(row["params"] or "null")
        if not isinstance(settings, dict):
            raise ValueError("not a JSON object")
        config = engine_params.make_config(settings)
    except (ValueError, TypeError, EngineError) as e:
        return done("differs", f"its recorded settings are not settings ({first_line(e)})")
    parents = row["parents"] or []
    pairs: dict[int, dict[str, dict]] = {}
    b = None
    for p in parents:
        if p["role"] == "b":
            b = p
        elif p["role"] in ("a", "a_prime"):
            pairs.setdefault(int(p["pair"] or 0), {})[p["role"]] = p
    if b is None or not pairs or any(set(v) != {"a", "a_prime"} for v in pairs.values()):
        return done("differs", "its lineage does not name a target and whole example pairs")
    try:
        motions = {}
        for p in [b, *(v[r] for v in pairs.values() for r in ("a", "a_prime"))]:
            m = catalog.read_motion(p["clip_id"])
            if motion_digest(m) != p["digest"]:
                return done("skipped", f"parent {p['clip_id']} is not the data it was made from")
            motions[p["clip_id"]] = m
    except CatalogError as e:
        return done("skipped", f"a parent cannot be read ({first_line(e)})")
    order = sorted(pairs)
    a_list = [motions[pairs[k]["a"]["clip_id"]] for k in order]
    ap_list = [motions[pairs[k]["a_prime"]["clip_id"]] for k in order]
    target = motions[b["clip_id"]]
    try:
        result = analogize(a_list, ap_list, target, config).motion
    except Exception as e:  # the engine refusing now what it made then is a difference too
        return done("differs", f"the engine now fails on its inputs ({first_line(e)})")
    again = motion_digest(Motion(target.skeleton, result.channels, result.frame_time))
    if again != row["digest"]:
        return done("differs", "recomputed from its lineage, its content differs (forged, or not reproducible)")
    return done("same")
