"""Enrichment logic, free of orchestration: plan a recipe, compute batches of targets, commit.

The Prefect tasks in ``tasks/`` wrap these three functions one to one; everything here is
testable without Prefect. A batch is computed from the catalog path (each worker opens the
catalog itself: no HDF5 handles cross task boundaries) and returns plain data.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import h5py
import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from engine.analogy import analogize
from engine.motion import Motion, Skeleton

from .cache import CachedResult, ResultCache
from .derived import DerivedClip, Parent, stage_all
from .describe import captured_name
from .recipes import Recipe, Resolved, resolve
from .schema import QUALITY
from .store import SHARD_ERRORS, Catalog, CatalogError, CatalogLocked, check_motion, lock_timeout


@dataclass(frozen=True)
class Job:
    """One target to compute: its clip id, digest, tags and derivation key; where it is stored
    (its index row's shard and skeleton), so that workers and the commit read it straight from
    its shard without looking it up in an index that grows by one part per committed batch."""

    target: str
    digest: str
    tags: tuple[str, ...]
    key: str
    shard: str | None = None
    skeleton_id: str | None = None
    name: str | None = None  # the target's readable name (its row's ``name``), for B''s


@dataclass
class Plan:
    resolved: Resolved
    todo: list[Job]
    done: dict[str, str]  # target clip id → existing B' clip id (same derivation key)
    known_failures: dict[str, str] = field(default_factory=dict)  # target → the engine's reason, cached

    @property
    def recipe(self) -> Recipe:
        return self.resolved.recipe

    def pair_ids(self) -> list[tuple[str, str]]:
        return [(a["clip_id"], ap["clip_id"]) for a, ap in self.resolved.pairs]


@dataclass
class Outcome:
    """A target's result: status "computed" (engine ran), "cached" (result found in the cache)
    or "failed" (with a one-line reason). ``channels`` is B' on B's skeleton: None as
    ``compute_batch`` returns it (B' is in the result cache), filled in by ``commit_outcomes``."""

    job: Job
    status: str
    channels: np.ndarray | None = None
    frame_time: float | None = None
    diagnostics: dict = field(default_factory=dict)
    error: str | None = None
    extra: object = None  # what compute_batch's ``extra`` made of B and B'
    skeleton: Skeleton | None = None  # B's (with its OFFSETs), when the worker read B: B' has it too
    name: str = ""


def plan(catalog: Catalog, recipe: Recipe, retry_failed: bool = False) -> Plan:
    """Resolve the recipe and split its targets into those already derived, those the engine
    already failed on with the same derivation key (unless ``retry_failed``), and those to do."""
    resolved = resolve(catalog, recipe)
    table = catalog.table()
    existing = {}
    if table.num_rows:
        for row in table.select(["clip_id", "kind", "derivation_key"]).to_pylist():
            if row["kind"] == "derived" and row["derivation_key"]:
                existing[row["derivation_key"]] = row["clip_id"]
    cache = ResultCache(catalog.cache_dir / "results")
    todo, done, failures = [], {}, {}
    for t in resolved.targets:
        key = resolved.derivation_key(t)
        if key in existing:
            done[t["clip_id"]] = existing[key]
        elif not retry_failed and (reason := cache.failure(key)):
            failures[t["clip_id"]] = reason
        else:
            todo.append(
                Job(
                    target=t["clip_id"],
                    digest=t["digest"],
                    tags=tuple(t["tags"]),
                    key=key,
                    shard=t["shard"],
                    skeleton_id=t["skeleton_id"],
                    name=t.get("name") or (captured_name(t["source"]) if t.get("source") else None),
                )
            )
    return Plan(resolved=resolved, todo=todo, done=done, known_failures=failures)


def summary_of(the_plan: Plan, run_id: str, run_name: str | None = None) -> dict:
    """A run's summary before any work: what the plan found done, failed before and to do.
    The enrich flow adds each batch's outcomes to it; it is also the whole answer for a run
    with nothing to compute. Keys: see ``mana enrich --format json``."""
    recipe = the_plan.recipe
    failed = the_plan.known_failures
    return {
        "recipe": recipe.name,
        "run_id": run_id,
        "run_name": run_name,
        "recipe_params": {
            "name": recipe.name,
            "description": recipe.description,
            "set_tags": list(recipe.set_tags),
            **recipe.params(),
        },
        "examples": [list(p) for p in the_plan.pair_ids()],
        "targets": len(the_plan.resolved.targets),
        "task_runner": None,
        "computed": 0,
        "cached": 0,
        "skipped": len(the_plan.done),
        "failed": len(failed),
        "failures": [{"target": t, "reason": r, "known": True} for t, r in failed.items()],
        "clips": [],
        "excluded_pairs": [],
        "rows": [{"target": t, "b_prime": c, "status": "already derived"} for t, c in the_plan.done.items()]
        + [{"target": t, "status": "failed before", "reason": r} for t, r in failed.items()],
    }


def note_excluded_pairs(summary: dict, the_plan: Plan, outcome: Outcome) -> None:
    """Count, in a run's summary, the targets for which each example pair was left out of the
    fit (``engine/pairs.py``): a pair that ``pair_by`` matched but is unfit (a fragment of a
    take) must show in the summary, not only in each B''s row. ``summary["excluded_pairs"]``
    holds one entry per such pair: its index, clip ids, how many targets and the first verdict."""
    pairs = the_plan.pair_ids()
    for p in outcome.diagnostics.get("excluded_pairs") or []:
        entry = next((e for e in summary["excluded_pairs"] if e["pair"] == p), None)
        if entry is None:
            a, ap = pairs[p] if 0 <= p < len(pairs) else (None, None)
            entry = {"pair": p, "a": a, "a_prime": ap, "targets": 0, "verdict": outcome.diagnostics.get("verdict")}
            summary["excluded_pairs"].append(entry)
        entry["targets"] += 1


def _summary(diag: dict) -> dict:
    keep = (*QUALITY, "stage_ms", "widened", "cleanup_note")  # QUALITY has the pair scores and verdict
    return {k: diag[k] for k in keep if k in diag}


def _in_shard(catalog: Catalog, clip_id: str, shard: str, skeleton_id: str, channels: bool = True):
    """A clip read straight from its shard (committed rows and shards are never rewritten):
    the Motion, or with ``channels=False`` only its (skeleton with OFFSETs, name)."""
    try:
        with h5py.File(catalog.shards / shard, "r") as f:
            g = f["clips"][clip_id]
            sk = catalog.clip_skeleton(skeleton_id, g)
            if not channels:
                return sk, str(g.attrs.get("name", ""))
            return Catalog._motion_from_group(sk, g)
    except CatalogError:
        raise
    except SHARD_ERRORS as e:
        raise CatalogError(f"{clip_id}: cannot read from shard {shard} ({_reason(e)})") from None


def _read_target(catalog: Catalog, job: Job) -> Motion:
    if job.shard and job.skeleton_id:
        return _in_shard(catalog, job.target, job.shard, job.skeleton_id)
    return catalog.read_motion(job.target)


_EXAMPLES: dict[tuple[str, str], Motion] = {}  # (catalog root, clip id) → Motion, per process
_EXAMPLES_LOCK = threading.Lock()
_EXAMPLES_MAX = 16


def _examples(catalog: Catalog, pairs: list[tuple[str, str]]) -> tuple[list[Motion], list[Motion]]:
    """The example motions, read once per worker process and reused by its later batches.

    Safe to share: a clip id is its content's digest, so it always names the same data, and a
    Motion's memoised kinematics are computed from read-only channels. Reused Motions also
    keep those kinematics from one batch to the next, as a plain loop over targets would.
    """
    root = str(catalog.root.resolve())
    with _EXAMPLES_LOCK:
        got = {c: _EXAMPLES[(root, c)] for p in pairs for c in p if (root, c) in _EXAMPLES}
    missing = [c for c in dict.fromkeys(c for p in pairs for c in p) if c not in got]
    if missing:
        t = catalog.table()  # one snapshot of the index for all of them
        rows = t.filter(pc.is_in(t.column("clip_id"), value_set=pa.array(missing, type=pa.string())))
        found = {r["clip_id"]: r for r in rows.select(["clip_id", "shard", "skeleton_id"]).to_pylist()}
        for c in missing:
            r = found.get(c) or catalog.row(c)  # row(): the catalog's own error for an unknown id
            got[c] = _in_shard(catalog, r["clip_id"], r["shard"], r["skeleton_id"])
        with _EXAMPLES_LOCK:
            for c in missing:
                if len(_EXAMPLES) >= _EXAMPLES_MAX:
                    _EXAMPLES.pop(next(iter(_EXAMPLES)))
                _EXAMPLES[(root, c)] = got[c]
    return [got[a] for a, _ in pairs], [got[ap] for _, ap in pairs]


def compute_batch(
    catalog_root: str | os.PathLike[str],
    recipe: Recipe,
    pairs: list[tuple[str, str]],
    jobs: list[Job],
    extra: Callable[[Motion | None, Motion | None], object] | None = None,
) -> list[Outcome]:
    """Compute B' for each job: from the cache when its key is there, else by ``analogize``.

    ``extra(b, b_prime)``, if given, is called for every job while its B and B' are in memory
    (either may be None: a failed target, an unreadable B) and its result kept in
    ``Outcome.extra``: the enrich flow makes the run report's player data there, from
    Motions that already hold their kinematics.

    Every computed result goes into the cache at once. A target that fails (bad shard,
    mismatched skeleton, alignment impossible) is reported and the batch goes on; the engine's
    failures are cached as such (a reading error is not: the shard may be repaired).
    """
    catalog = Catalog(catalog_root)
    cache = ResultCache(catalog.cache_dir / "results")
    config = recipe.config()
    out = []
    for job in jobs:
        o, b, b_prime = _compute_one(catalog, cache, config, pairs, job, motions=extra is not None)
        if extra is not None:
            o.extra = extra(b, b_prime)
        out.append(o)
    return out


def _compute_one(
    catalog: Catalog, cache: ResultCache, config, pairs: list[tuple[str, str]], job: Job, motions: bool
) -> tuple[Outcome, Motion | None, Motion | None]:
    """One job's Outcome, with its B and B' Motions (None where there are none; for a cache hit
    only if ``motions``: a hit needs no engine work, so nothing else reads B).

    The Outcome carries no channels: B' goes to the commit through the cache, where it already
    is, not through the task's result — a process pool or dask would pickle, ship and unpickle
    every B' into the flow's process, whose memory would then grow with the number of targets.
    """
    try:
        width = _width(catalog, job)
    except CatalogError as e:
        return Outcome(job, "failed", error=_reason(e)), None, None
    hit = cache.get(job.key, width)
    if hit is not None:
        o = Outcome(job, "cached", frame_time=hit.frame_time, diagnostics=hit.diagnostics)
        try:
            b = _read_target(catalog, job) if motions else None
        except (ValueError, OSError):
            b = None
        if b is None:
            return o, None, None
        o.skeleton, o.name = b.skeleton, b.name
        return o, b, Motion(b.skeleton, hit.channels, hit.frame_time, b.name)
    try:
        ex = _examples(catalog, pairs)  # read once per process, then from its memo
        b = _read_target(catalog, job)
    except (ValueError, OSError) as e:
        return Outcome(job, "failed", error=_reason(e)), None, None
    try:
        r = analogize(ex[0], ex[1], b, config)
    except ValueError as e:
        cache.put_failure(job.key, _reason(e))
        return Outcome(job, "failed", error=_reason(e)), b, None
    try:
        check_motion(r.motion, f"B' of {job.target}")  # what the commit would refuse is a failure now
    except CatalogError as e:
        cache.put_failure(job.key, _reason(e))
        return Outcome(job, "failed", error=_reason(e)), b, None
    diag = _summary(r.diagnostics.to_dict())
    cache.put(job.key, CachedResult(r.motion.channels, r.motion.frame_time, diag))
    o = Outcome(job, "computed", frame_time=r.motion.frame_time, diagnostics=diag, skeleton=b.skeleton, name=b.name)
    return o, b, r.motion


def _width(catalog: Catalog, job: Job) -> int | None:
    """The channel count of the target's skeleton (what its B' must have), when the job names it."""
    return catalog.skeleton(job.skeleton_id).n_channels if job.skeleton_id else None


def _reason(e: Exception) -> str:
    return str(e).splitlines()[0] if str(e) else type(e).__name__


def commit_outcomes(
    catalog: Catalog, the_plan: Plan, outcomes: list[Outcome], run: dict | None = None
) -> dict[str, str]:
    """Write the successful outcomes as derived clips in one commit; target id → B' clip id.

    An outcome without channels (as ``compute_batch`` returns them) has its B' read from the
    result cache, checked as every cache read is; one whose entry is gone, damaged or
    implausible is turned into a failure, and not committed. So is a B' the commit would
    refuse (``check_motion``: non-finite values, a wrong shape): that target fails with the
    reason and the rest of the batch is committed.
    """
    resolved = the_plan.resolved
    recipe = resolved.recipe
    cache = ResultCache(catalog.cache_dir / "results")
    motions: dict[int, Motion] = {}
    for i, o in enumerate(outcomes):
        if o.status == "failed":
            continue
        try:
            skeleton, name = (o.skeleton, o.name) if o.skeleton is not None else _skeleton_of(catalog, o.job)
            if o.channels is None:
                o.channels = cache.channels(o.job.key, skeleton.n_channels)
                if o.channels is None:  # removed or damaged since its worker wrote it
                    raise CatalogError("its result left the cache (or was damaged) before the commit; rerun to redo it")
            motion = Motion(skeleton, o.channels, o.frame_time, name)
            check_motion(motion, f"B' of {o.job.target}")
        except ValueError as e:  # CatalogError, or a B' that does not fit B's skeleton
            o.status, o.error = "failed", _reason(e)
            continue
        motions[i] = motion
    ok = [(o, motions[i]) for i, o in enumerate(outcomes) if i in motions]
    if not ok:
        return {}
    items = []
    pair_parents = []
    for k, (a, ap) in enumerate(resolved.pairs):
        pair_parents += [Parent("a", a["clip_id"], a["digest"], k), Parent("a_prime", ap["clip_id"], ap["digest"], k)]
    for o, motion in ok:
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
                b_name=o.job.name,
            )
        )
    staged = stage_all(items)
    catalog.commit(staged)
    # The derived clip id is content: the id the commit gives it, or already gave it.
    return {o.job.target: st.row["clip_id"] for (o, _), st in zip(ok, staged, strict=True)}


# A run waits this many lock timeouts (10 min by default) for another writer before it gives
# up on a commit: its work is done and cached, so waiting is cheaper than a rerun.
COMMIT_PATIENCE = 10


class CommitAbandoned(CatalogError):
    """A batch could not be committed in time; its results are in the cache."""


def commit_patiently(
    catalog: Catalog,
    the_plan: Plan,
    outcomes: list[Outcome],
    run: dict | None = None,
    patience: float | None = None,
    on_wait: Callable[[str], None] | None = None,
) -> dict[str, str]:
    """``commit_outcomes``, tried again while another writer holds the catalog's lock, for up to
    ``patience`` seconds (default ``COMMIT_PATIENCE`` lock timeouts; each try itself waits one
    lock timeout). ``on_wait(message)`` is told each time the lock was not free.

    Raises ``CommitAbandoned`` when time is up: the batch's B' are in the result cache, so a
    rerun commits them without computing them again.
    """
    patience = COMMIT_PATIENCE * lock_timeout() if patience is None else patience
    deadline = time.monotonic() + patience
    while True:
        try:
            return commit_outcomes(catalog, the_plan, outcomes, run)
        except CatalogLocked as e:
            if time.monotonic() >= deadline:
                raise CommitAbandoned(
                    f"{e}, and still after {patience:g} s of retries; "
                    f"the computed results are kept in {catalog.cache_dir / 'results'}: "
                    "rerun to commit them without recomputing"
                ) from None
            if on_wait is not None:
                on_wait(str(e))


def _skeleton_of(catalog: Catalog, job: Job) -> tuple[Skeleton, str]:
    """B's skeleton (with its OFFSETs) and name, for its B': no need to read B's frames."""
    if job.shard and job.skeleton_id:
        return _in_shard(catalog, job.target, job.shard, job.skeleton_id, channels=False)
    b = catalog.read_motion(job.target)
    return b.skeleton, b.name


def batches(jobs: list[Job], size: int) -> list[list[Job]]:
    return [jobs[i : i + size] for i in range(0, len(jobs), size)]
