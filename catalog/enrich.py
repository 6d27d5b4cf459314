"""Enrichment logic, free of orchestration: plan a recipe, compute batches of targets, commit.

The Prefect tasks in ``tasks/`` wrap these three functions one to one; everything here is
testable without Prefect. A batch is computed from the catalog path (each worker opens the
catalog itself: no HDF5 handles cross task boundaries) and returns plain data.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from engine.analogy import analogize
from engine.motion import Motion

from .cache import CachedResult, ResultCache
from .derived import DerivedClip, Parent, add_derived
from .recipes import Recipe, Resolved, resolve
from .schema import QUALITY
from .store import Catalog


@dataclass(frozen=True)
class Job:
    """One target to compute: its clip id, digest, tags and derivation key."""

    target: str
    digest: str
    tags: tuple[str, ...]
    key: str


@dataclass
class Plan:
    resolved: Resolved
    todo: list[Job]
    done: dict[str, str]  # target clip id → existing B' clip id (same derivation key)

    @property
    def recipe(self) -> Recipe:
        return self.resolved.recipe

    def pair_ids(self) -> list[tuple[str, str]]:
        return [(a["clip_id"], ap["clip_id"]) for a, ap in self.resolved.pairs]


@dataclass
class Outcome:
    """A target's result: status "computed" (engine ran), "cached" (result found in the cache)
    or "failed" (with a one-line reason). ``channels`` is B' on B's skeleton."""

    job: Job
    status: str
    channels: np.ndarray | None = None
    frame_time: float | None = None
    diagnostics: dict = field(default_factory=dict)
    error: str | None = None


def plan(catalog: Catalog, recipe: Recipe) -> Plan:
    """Resolve the recipe and split its targets into those already derived and those to do."""
    resolved = resolve(catalog, recipe)
    table = catalog.table()
    existing = {}
    if table.num_rows:
        for row in table.select(["clip_id", "kind", "derivation_key"]).to_pylist():
            if row["kind"] == "derived" and row["derivation_key"]:
                existing[row["derivation_key"]] = row["clip_id"]
    todo, done = [], {}
    for t in resolved.targets:
        key = resolved.derivation_key(t)
        if key in existing:
            done[t["clip_id"]] = existing[key]
        else:
            todo.append(Job(target=t["clip_id"], digest=t["digest"], tags=tuple(t["tags"]), key=key))
    return Plan(resolved=resolved, todo=todo, done=done)


def _summary(diag: dict) -> dict:
    keep = (*QUALITY, "stage_ms", "widened", "cleanup_note")
    return {k: diag[k] for k in keep if k in diag}


def compute_batch(
    catalog_root: str | os.PathLike[str], recipe: Recipe, pairs: list[tuple[str, str]], jobs: list[Job]
) -> list[Outcome]:
    """Compute B' for each job: from the cache when its key is there, else by ``analogize``.

    Every computed result goes into the cache at once. A target that fails (bad shard,
    mismatched skeleton, alignment impossible) is reported and the batch goes on.
    """
    catalog = Catalog(catalog_root)
    cache = ResultCache(catalog.cache_dir / "results")
    config = recipe.config()
    examples = None
    out = []
    for job in jobs:
        hit = cache.get(job.key)
        if hit is not None:
            out.append(Outcome(job, "cached", hit.channels, hit.frame_time, hit.diagnostics))
            continue
        try:
            if examples is None:
                examples = ([catalog.read_motion(a) for a, _ in pairs], [catalog.read_motion(ap) for _, ap in pairs])
            b = catalog.read_motion(job.target)
            r = analogize(examples[0], examples[1], b, config)
        except (ValueError, OSError) as e:
            msg = str(e).splitlines()[0] if str(e) else type(e).__name__
            out.append(Outcome(job, "failed", error=msg))
            continue
        diag = _summary(r.diagnostics.to_dict())
        cache.put(job.key, CachedResult(r.motion.channels, r.motion.frame_time, diag))
        out.append(Outcome(job, "computed", r.motion.channels, r.motion.frame_time, diag))
    return out


def commit_outcomes(
    catalog: Catalog, the_plan: Plan, outcomes: list[Outcome], run: dict | None = None
) -> dict[str, str]:
    """Write the successful outcomes as derived clips in one commit; target id → B' clip id."""
    resolved = the_plan.resolved
    recipe = resolved.recipe
    ok = [o for o in outcomes if o.status != "failed"]
    if not ok:
        return {}
    items = []
    pair_parents = []
    for k, (a, ap) in enumerate(resolved.pairs):
        pair_parents += [Parent("a", a["clip_id"], a["digest"], k), Parent("a_prime", ap["clip_id"], ap["digest"], k)]
    ids = []
    for o in ok:
        b = catalog.read_motion(o.job.target)
        motion = Motion(b.skeleton, o.channels, o.frame_time, b.name)
        items.append(
            DerivedClip(
                motion=motion,
                parents=[*pair_parents, Parent("b", o.job.target, o.job.digest)],
                recipe=recipe.name,
                params=recipe.params(),
                b_tags=list(o.job.tags),
                set_tags=list(recipe.set_tags),
                metrics={k: o.diagnostics.get(k) for k in QUALITY},
                run=run or {},
                derivation_key=o.job.key,
            )
        )
        ids.append(o.job.target)
    add_derived(catalog, items)
    # The derived clip id is content: recompute it from the committed rows by key.
    keys = {o.job.key: o.job.target for o in ok}
    table = catalog.table().select(["clip_id", "derivation_key"]).to_pylist()
    return {keys[r["derivation_key"]]: r["clip_id"] for r in table if r["derivation_key"] in keys}


def batches(jobs: list[Job], size: int) -> list[list[Job]]:
    return [jobs[i : i + size] for i in range(0, len(jobs), size)]
