"""Enrichment logic, free of orchestration: prepare a recipe's plan, compute batches of targets,
commit.

The plan is made once per run (``prepare``) and everything after it works from it: the flow,
a dry run, the run's summary (``catalog/runs.py``). The Prefect tasks in ``tasks/`` wrap these
functions one to one; everything here is testable without Prefect. A batch is computed from
the catalog path (each worker opens the catalog itself: no HDF5 handles cross task boundaries)
and returns plain data.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from engine.analogy import transfer
from engine.errors import EngineError
from engine.examples import ExampleSet
from engine.examples import prepare as prepare_examples
from engine.motion import Motion, Skeleton
from engine.pairs import PairLimits

from .cache import RATIO_MARGIN, CachedResult, ResultCache, Target, b_prime_problem
from .derived import DerivedClip, Parent, stage_all
from .describe import captured_name
from .descriptors import columns_of
from .errors import CatalogError, CatalogLocked
from .examplesets import clip_name, pair_weights, weighted_pairs
from .identity import check_motion, skeleton_id
from .lock import lock_timeout
from .recipes import Recipe, Resolved, resolve
from .schema import QUALITY
from .space import RUN_RESERVE, check_room, clips_bytes, disk_full_message
from .store import Catalog
from .style_score import StyleScorer

# The index columns a run's own Catalog leaves out (``Catalog(..., without=...)``): its commits,
# its style scores and its report never read a clip's descriptor, 1.7 KiB a clip that the flow's
# process would hold for the whole run (bench/RESULTS.md, "Enrich pipeline").
RUN_WITHOUT = ("descriptor",)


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
    frames: int | None = None  # the target's frame count and frame time (s), as its row says:
    frame_time: float | None = None  # what its B' is checked against (``cache.Target``)


@dataclass
class Plan:
    resolved: Resolved
    todo: list[Job]
    done: dict[str, str]  # target clip id → existing B' clip id (same derivation key)
    known_failures: dict[str, str] = field(default_factory=dict)  # target → the engine's reason, cached
    # The style classifier of the run's commits (catalog/style_score.py): trained once per run.
    scorer: StyleScorer = field(default_factory=StyleScorer)

    @property
    def recipe(self) -> Recipe:
        return self.resolved.recipe

    @cached_property
    def _names(self) -> dict[str, str]:
        rows = [*self.resolved.targets, *(t for t, _ in self.resolved.counterparts)]
        return {t["clip_id"]: clip_name(t) for t in rows}

    def name_of(self, target: str) -> str:
        """A target's readable name: its row's own, else the stem of the file it was ingested
        from, else its clip id."""
        return self._names.get(target, target)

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
    fault: str | None = None  # a full disk stopped the batch here (one line): the run stops with it
    # B''s descriptor columns (catalog/descriptors.py, ``columns_of``), made by the worker from the
    # B' it holds, its kinematics already computed: the flow's one process then does not redo
    # them serially at commit. None where the worker did not make B' (a cache hit, a failure).
    described: dict | None = None


def prepare(catalog: Catalog, recipe: Recipe, retry_failed: bool = False) -> Plan:
    """Resolve the recipe and split its targets into those already derived, those the engine
    already failed on with the same derivation key (unless ``retry_failed``), and those to do.

    Made once per run: a dry run and a real run of the same recipe work from the same Plan."""
    resolved = resolve(catalog, recipe)
    table = catalog.table()
    existing = {}
    if table.num_rows:
        for row in table.select(["clip_id", "kind", "derivation_key"]).to_pylist():
            if row["kind"] == "derived" and row["derivation_key"]:
                existing[row["derivation_key"]] = row["clip_id"]
    # A B' another recipe or run made first is done too: its derivation record holds the key
    # (catalog/README.md, "Derivation records").
    records = catalog.derivations().select(["derivation_key", "clip_id"]).to_pylist()
    existing |= {r["derivation_key"]: r["clip_id"] for r in records}
    cache = catalog.results()
    todo, done, failures = [], {}, {}
    for t in resolved.targets:
        key = resolved.derivation_key(t)
        if key in existing:
            done[t["clip_id"]] = existing[key]
        elif not retry_failed and (reason := cache.failure(key, t["digest"])):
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
                    frames=t["frames"],
                    frame_time=1.0 / t["fps"] if t["fps"] else None,
                )
            )
    return Plan(resolved=resolved, todo=todo, done=done, known_failures=failures)


def _summary(diag: dict, n_pairs: int) -> dict:
    keep = (*QUALITY, "stage_ms", "widened", "cleanup_note")  # QUALITY has the pair scores and verdict
    out = {k: diag[k] for k in keep if k in diag}
    out["pair_weights"] = pair_weights(diag, n_pairs)  # how much each example pair counted here
    return out


def _read_target(catalog: Catalog, job: Job) -> Motion:
    if job.shard and job.skeleton_id:
        return catalog.read_at(job.target, job.shard, job.skeleton_id)
    return catalog.read_motion(job.target)


_EXAMPLES: dict[tuple[str, str], Motion] = {}  # (catalog root, clip id) → Motion, per process
_EXAMPLES_LOCK = threading.Lock()
# An example set holds a style for every kind of motion: ~10 pairs, 20 clips per recipe. The
# set in use is never evicted, however large, or each batch would read part of it again; this
# many clips are kept in all, so a worker serving one recipe after another keeps the earlier's.
_EXAMPLES_MAX = 64
# (catalog root, pairs, config) → the examples prepared for every target (engine/examples.py).
_PREPARED: dict[tuple, ExampleSet] = {}
_PREPARED_MAX = 4


def _prepared(catalog: Catalog, pairs: list[tuple[str, str]], config) -> ExampleSet:
    """The recipe's examples read and prepared once per worker process (their A'→A alignments,
    DOF matrices, features), then reused by every target of its later batches: with K pairs a
    target then costs its own K alignments, not 2K."""
    key = (str(catalog.root.resolve()), tuple(map(tuple, pairs)), config)
    with _EXAMPLES_LOCK:
        got = _PREPARED.get(key)
    if got is not None:
        return got
    a, a_prime = _examples(catalog, pairs)
    got = prepare_examples(a, a_prime, config)
    with _EXAMPLES_LOCK:
        if len(_PREPARED) >= _PREPARED_MAX:
            _PREPARED.pop(next(iter(_PREPARED)))
        _PREPARED[key] = got
    return got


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
            got[c] = catalog.read_at(r["clip_id"], r["shard"], r["skeleton_id"])
        with _EXAMPLES_LOCK:
            in_use = {(root, c) for c in got}
            for c in missing:
                _EXAMPLES[(root, c)] = got[c]
            old = [k for k in _EXAMPLES if k not in in_use]
            for k in old[: max(0, len(_EXAMPLES) - max(_EXAMPLES_MAX, len(in_use)))]:
                del _EXAMPLES[k]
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
    mismatched skeleton, alignment impossible) is reported and the batch goes on; only the
    engine's verdicts on its inputs are cached as failures (``failure_is_permanent``). A full
    disk is no target's failure: the batch stops there, its last Outcome saying so
    (``Outcome.fault``), and the run with it.
    """
    catalog = Catalog(catalog_root)
    cache = catalog.results()
    config = recipe.config()
    out = []
    for job in jobs:
        try:
            o, b, b_prime = _compute_one(catalog, cache, config, pairs, job, motions=extra is not None)
        except OSError as e:
            if (full := disk_full_message(e)) is None:
                raise
            out.append(Outcome(job, "failed", error=full, fault=full))
            break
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
    hit = cache.get(job.key, _target(job, width, config))
    if hit is not None:
        o = Outcome(job, "cached", frame_time=hit.frame_time, diagnostics=hit.diagnostics)
        try:
            b = _read_target(catalog, job) if motions else None
        except (CatalogError, OSError):  # then only the report goes without B's player
            b = None
        if b is None:
            return o, None, None
        o.skeleton, o.name = b.skeleton, b.name
        return o, b, Motion(b.skeleton, hit.channels, hit.frame_time, b.name)
    try:
        _examples(catalog, pairs)  # read once per process, then from its memo
        b = _read_target(catalog, job)
    except Exception as e:  # never cached: a shard may be repaired, memory freed
        return Outcome(job, "failed", error=_reason(e)), None, None
    # A full disk is found before the engine works for a result the cache could not keep.
    check_room(cache.root, 2 * b.channels.nbytes, RUN_RESERVE)
    try:
        r = transfer(_prepared(catalog, pairs, config), b)
        check_motion(r.motion, f"B' of {job.target}")  # what the commit would refuse is a failure now
        why = b_prime_problem(r.motion.channels, r.motion.frame_time, _target(job, width, config))
        if why:
            raise CatalogError(f"B' of {job.target}: {why}")
    except Exception as e:  # any failure fails this target only; the batch goes on
        if failure_is_permanent(e):
            cache.put_failure(job.key, _reason(e), job.digest)
        return Outcome(job, "failed", error=_reason(e)), b, None
    diag = _summary(r.diagnostics.to_dict(), len(pairs))
    kept = cache.put(job.key, CachedResult(r.motion.channels, r.motion.frame_time, diag), job.digest)
    o = Outcome(job, "computed", frame_time=r.motion.frame_time, diagnostics=diag, skeleton=b.skeleton, name=b.name,
                described=columns_of(r.motion))
    if not kept:  # then B' goes to the commit with the outcome (catalog/cache.py, ``put``)
        o.channels = r.motion.channels
    return o, b, r.motion


def failure_is_permanent(e: Exception) -> bool:
    """Whether a target's failure is remembered under its derivation key (reported as "failed
    before" by later runs, without engine work, until ``--retry-failed``): only the engine's
    verdict on these inputs (``EngineError``: mismatched skeletons, an alignment it cannot
    make), or a B' the catalog refuses (``check_motion``: non-finite or out-of-bounds values),
    which the same inputs would make again. Anything else — a bug, a worker out of memory — may
    not happen next time, and fails the target for this run only."""
    return isinstance(e, EngineError | CatalogError)  # in that try, a CatalogError is check_motion's


def _target(job: Job, width: int | None, config) -> Target:
    """What the job's B' must fit (``cache.Target``): its target as the index row says."""
    limits = config.pair_limits
    ratio = limits.length_ratio if limits is not None else PairLimits().length_ratio
    return Target(job.digest, width, job.frames, job.frame_time, max(ratio, 1.0) * RATIO_MARGIN)


def _width(catalog: Catalog, job: Job) -> int | None:
    """The channel count of the target's skeleton (what its B' must have), when the job names it."""
    return catalog.skeleton(job.skeleton_id).n_channels if job.skeleton_id else None


def _reason(e: Exception) -> str:
    return str(e).splitlines()[0] if str(e) else type(e).__name__


def commit_outcomes(
    catalog: Catalog, the_plan: Plan, outcomes: list[Outcome], run: dict | None = None
) -> dict[str, str]:
    """Write the successful outcomes as derived clips in one commit; target id → B' clip id.
    ``run``: what made them, kept in each B''s row (``DerivedClip.run``: the flow run, and the
    mana version and git commit the caller gives).

    An outcome without channels (as ``compute_batch`` returns them) has its B' read from the
    result cache, checked as every cache read is; one whose entry is gone, damaged or
    implausible is turned into a failure, and not committed. So is a B' the commit would
    refuse (``check_motion``: non-finite values, a wrong shape): that target fails with the
    reason and the rest of the batch is committed.
    """
    resolved = the_plan.resolved
    recipe = resolved.recipe
    cache = catalog.results()
    config = recipe.config()
    motions: dict[int, Motion] = {}
    for i, o in enumerate(outcomes):
        if o.status == "failed":
            continue
        try:
            skeleton, name = (o.skeleton, o.name) if o.skeleton is not None else _skeleton_of(catalog, o.job)
            if o.channels is None:
                o.channels = cache.channels(o.job.key, _target(o.job, skeleton.n_channels, config))
                if o.channels is None:  # removed or damaged since its worker wrote it
                    raise CatalogError("its result left the cache (or was damaged) before the commit; rerun to redo it")
            motion = Motion(skeleton, o.channels, o.frame_time, name)
            check_motion(motion, f"B' of {o.job.target}")
            why = b_prime_problem(motion.channels, motion.frame_time, _target(o.job, skeleton.n_channels, config))
            if why:  # a B' that does not fit its target is never committed (catalog/cache.py)
                raise CatalogError(f"B' of {o.job.target}: {why}")
        except (CatalogError, EngineError) as e:  # the catalog's refusal, or a B' that does not fit B's skeleton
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
    example_pairs = resolved.example_pairs()
    for o, motion in ok:
        o.diagnostics["style_score"] = _style_score(catalog, the_plan, o, motion)
        # A result cached before the engine weighed its pairs: equal weights over those it kept.
        weights = o.diagnostics.get("pair_weights") or pair_weights(o.diagnostics, len(example_pairs))
        o.diagnostics["pair_weights"] = weights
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
                style_score=o.diagnostics["style_score"],
                example_pairs=weighted_pairs(example_pairs, weights),
                described=o.described,
            )
        )
    staged = stage_all(items)
    # A full disk is said before the commit starts its shard (catalog/space.py); the batch's B'
    # stay in the cache, for a rerun to commit.
    check_room(f"{catalog.shards}/", clips_bytes(m for _, m in ok), RUN_RESERVE)
    catalog.commit(staged)
    # The derived clip id is content: the id the commit gives it, or already gave it.
    return {o.job.target: st.row["clip_id"] for (o, _), st in zip(ok, staged, strict=True)}


def _style_score(catalog: Catalog, the_plan: Plan, o: Outcome, b_prime: Motion) -> float | None:
    """B''s style score (catalog/style_score.py), None where there is none or the engine
    cannot measure it."""
    try:
        return the_plan.scorer.score(catalog, b_prime, o.job.target, skeleton_id(b_prime.skeleton), list(o.job.tags),
                                     list(the_plan.recipe.set_tags))
    except EngineError:
        return None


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
    ``patience`` seconds from the first refusal (default ``COMMIT_PATIENCE`` lock timeouts; each
    try itself waits one lock timeout). ``on_wait(message)`` is told each time the lock was not free.

    Raises ``CommitAbandoned`` when time is up: the batch's B' are in the result cache, so a
    rerun commits them without computing them again.
    """
    patience = COMMIT_PATIENCE * lock_timeout() if patience is None else patience
    deadline = None  # counted from the first refusal: the work before the lock is not waiting
    while True:
        try:
            return commit_outcomes(catalog, the_plan, outcomes, run)
        except CatalogLocked as e:
            if deadline is None:
                deadline = time.monotonic() + patience
            elif time.monotonic() >= deadline:
                raise CommitAbandoned(
                    f"{e}, and still after {patience:g} s of retries; "
                    f"the computed results are kept in {catalog.results().root}: "
                    "rerun to commit them without recomputing"
                ) from None
            if on_wait is not None:
                on_wait(str(e))


def _skeleton_of(catalog: Catalog, job: Job) -> tuple[Skeleton, str]:
    """B's skeleton (with its OFFSETs) and name, for its B': no need to read B's frames."""
    b = (
        catalog.read_at(job.target, job.shard, job.skeleton_id, channels=False)
        if job.shard and job.skeleton_id
        else catalog.read_motion(job.target)
    )
    return b.skeleton, b.name


def batches(jobs: list[Job], size: int) -> list[list[Job]]:
    return [jobs[i : i + size] for i in range(0, len(jobs), size)]
