"""What one enrich run did: its ``RunSummary``, as ``CAT/runs/<run_id>.json`` stores it.

One typed record, written by the enrich flow as it goes (planned, then after each committed
batch, then finished) and read by the CLI, the run report, the Prefect artifacts, ``mana runs``
and fsck. The JSON keeps every key the untyped records before it had (``computed``,
``failures``, ``rows``, …) and adds ``schema_version``; a record without one is version 1 and
reads the same (counts, failures and new clips are derived from its rows either way).
"""

from __future__ import annotations

import json
import statistics
from collections import Counter
from dataclasses import asdict, dataclass, field, fields
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING

import psutil

from engine.errors import shown
from engine.flags import NAMES as WARNING_NAMES
from engine.flags import warning_names

from .errors import CatalogError
from .examplesets import clip_name, pair_weights, weighted_pairs
from .runfolders import RunFolders
from .store import Catalog

if TYPE_CHECKING:
    from .enrich import Outcome, Plan

SCHEMA_VERSION = 2  # 1: the records before this module, which had no "schema_version"

# A row's status: the engine ran, the result came from the cache, it failed in this run; or,
# from the plan, B' was derived by an earlier run, the engine failed on it before, or the
# target is an example A itself, whose A' is its captured counterpart (it is not enriched).
COMPUTED, CACHED, FAILED = "computed", "cached", "failed"
ALREADY_DERIVED, FAILED_BEFORE = "already derived", "failed before"
COUNTERPART = "captured counterpart"

# The diagnostics of a B' its row keeps (engine/metrics.py, engine/pairs.py).
ROW_METRICS = (
    "fit_residual",
    "length_ratio",
    "foot_slide_after",
    "cleanup_max_joint_change",
    "excluded_pairs",
    "verdict",
)


@dataclass(frozen=True)
class RunRow:
    """One target of a run: its clip id and readable name, its B' (clip id), what happened and
    its quality metrics (fit residual, dimensionless; length ratio; foot slide after cleanup,
    file units per frame; largest joint change of the cleanup, degrees). Frozen: a row says
    what happened, and its record's JSON line is made once (``RunSummary.to_json``)."""

    target: str
    status: str
    name: str = ""
    b_prime: str | None = None
    tags: list[str] = field(default_factory=list)
    fit_residual: float | None = None
    length_ratio: float | None = None
    foot_slide_after: float | None = None
    cleanup_max_joint_change: float | None = None
    excluded_pairs: list[int] | None = None
    verdict: str | None = None
    reason: str | None = None
    warnings: list[str] = field(default_factory=list)  # engine/flags.py: the index's ``warnings``
    style_score: float | None = None  # catalog/style_score.py: the index's ``style_score``
    # How much each example pair counted in B''s fit, by pair number (catalog/examplesets.py,
    # ``pair_weights``): summing to 1 over the pairs used, 0.0 for a pair left out.
    pair_weights: list[float] | None = None
    counterpart: str | None = None  # status COUNTERPART: the target's A' (clip id) …
    counterpart_name: str | None = None  # … and its readable name

    @classmethod
    def from_dict(cls, d: dict) -> RunRow:
        if not isinstance(d, dict) or not isinstance(d.get("target"), str) or not isinstance(d.get("status"), str):
            raise ValueError("a row without a target and status")
        values = {f.name: d[f.name] for f in fields(cls) if f.name in d}
        values |= {"tags": list(values.get("tags") or []), "warnings": list(values.get("warnings") or []),
                   "name": values.get("name") or ""}  # fmt: skip
        return cls(**values)

    def to_dict(self) -> dict:
        """The row as its record's JSON has it (a new dict; ``dataclasses.asdict`` deep-copies,
        ten times slower)."""
        return {name: getattr(self, name) for name in _ROW_FIELDS}


_ROW_FIELDS = tuple(f.name for f in fields(RunRow))


@dataclass
class ExcludedPair:
    """An example pair left out of the fit (``engine/pairs.py``) for ``targets`` targets."""

    pair: int
    a: str | None
    a_prime: str | None
    targets: int
    verdict: str | None


@dataclass
class RunSummary:
    """An enrich run: its recipe and examples, where it ran, and a row per target."""

    recipe: str
    run_id: str | None
    run_name: str | None = None
    recipe_params: dict = field(default_factory=dict)
    examples: list[list[str]] = field(default_factory=list)  # the example pairs' clip ids [a, a']
    example_names: list[list[str]] = field(default_factory=list)  # … and their readable names
    unpaired: list[dict] = field(default_factory=list)  # example clips without a partner (``Unpaired``)
    targets: int = 0  # how many the recipe selected
    task_runner: str | None = None
    rows: list[RunRow] = field(default_factory=list)
    excluded_pairs: list[ExcludedPair] = field(default_factory=list)
    would_compute: list[str] = field(default_factory=list)  # the targets the plan had to compute
    prefect: dict | None = None  # which Prefect API the run reported to
    status: str | None = None  # "running", "completed" or "failed"; None before the run starts
    started_at: str | None = None
    finished_at: str | None = None
    pid: int | None = None
    pid_started: float | None = None  # the process's start time (s since the epoch): a pid alone can be reused
    host: str | None = None
    report: str | None = None
    error: str | None = None
    schema_version: int = SCHEMA_VERSION

    def __post_init__(self) -> None:
        # Each row's JSON text, made once (rows are frozen): the record is written after every
        # batch, and encoding all rows each time made a run's records quadratic in its targets.
        self._row_json: dict[int, tuple[RunRow, str]] = {}

    def __getstate__(self) -> dict:  # a pickled summary (a flow's result) leaves the text behind
        return {k: v for k, v in self.__dict__.items() if k != "_row_json"}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state, _row_json={})

    # -- made from a plan, filled by outcomes ------------------------------------------------

    @classmethod
    def planned(cls, plan: Plan, run_id: str | None, run_name: str | None = None) -> RunSummary:
        """A run's summary before any work: the targets the plan found derived or failed
        before, and those it would compute; it is the whole answer for a dry run or a run
        with nothing to compute."""
        recipe = plan.recipe
        rows = [RunRow(t, ALREADY_DERIVED, plan.name_of(t), b_prime=c) for t, c in plan.done.items()]
        rows += [RunRow(t, FAILED_BEFORE, plan.name_of(t), reason=r) for t, r in plan.known_failures.items()]
        rows += [
            RunRow(t["clip_id"], COUNTERPART, plan.name_of(t["clip_id"]), tags=list(t["tags"]),
                   counterpart=ap["clip_id"], counterpart_name=clip_name(ap))
            for t, ap in plan.resolved.counterparts
        ]  # fmt: skip
        return cls(
            recipe=recipe.name,
            run_id=run_id,
            run_name=run_name,
            recipe_params={
                "name": recipe.name,
                "description": recipe.description,
                "set_tags": list(recipe.set_tags),
                **recipe.params(),
            },
            examples=[list(p) for p in plan.pair_ids()],
            example_names=[[p["a_name"], p["a_prime_name"]] for p in plan.resolved.example_pairs()],
            unpaired=[u.to_dict() for u in plan.resolved.unpaired],
            targets=len(plan.resolved.targets) + len(plan.resolved.counterparts),
            rows=rows,
            would_compute=[j.target for j in plan.todo],
        )

    def add(self, outcome: Outcome, b_prime: str | None, name: str = "") -> RunRow:
        """Record one target's outcome (after its batch's commit: ``b_prime`` is the id the
        commit gave its B', None for a failure) and count the example pairs left out for it."""
        o = outcome
        row = RunRow(
            target=o.job.target,
            status=o.status,
            name=name,
            b_prime=b_prime,
            tags=list(o.job.tags),
            reason=o.error,
            **{k: o.diagnostics.get(k) for k in ROW_METRICS},
            warnings=warning_names(o.diagnostics) if o.status != FAILED else [],
            style_score=o.diagnostics.get("style_score") if o.status != FAILED else None,
            pair_weights=pair_weights(o.diagnostics, len(self.examples)) if o.status != FAILED else None,
        )
        self.rows.append(row)
        for p in o.diagnostics.get("excluded_pairs") or []:
            entry = next((e for e in self.excluded_pairs if e.pair == p), None)
            if entry is None:
                a, ap = self.examples[p] if 0 <= p < len(self.examples) else (None, None)
                entry = ExcludedPair(p, a, ap, 0, o.diagnostics.get("verdict"))
                self.excluded_pairs.append(entry)
            entry.targets += 1
        return row

    def start(self, pid: int, host: str) -> None:
        self.status, self.started_at, self.finished_at, self.pid, self.host = "running", _now(), None, pid, host
        self.pid_started = process_started(pid)

    def finish(self, report: str | None = None) -> None:
        self.status, self.finished_at, self.report = "completed", _now(), report

    def fail(self, error: BaseException) -> None:
        if isinstance(error, KeyboardInterrupt):
            text = "interrupted (Ctrl-C)"
        else:
            text = str(error).splitlines()[0] if str(error) else type(error).__name__
        self.status, self.finished_at, self.error = "failed", _now(), text

    # -- what the rows say -------------------------------------------------------------------

    def _count(self, *statuses: str) -> int:
        return sum(r.status in statuses for r in self.rows)

    @property
    def computed(self) -> int:
        return self._count(COMPUTED)

    @property
    def cached(self) -> int:
        return self._count(CACHED)

    @property
    def skipped(self) -> int:
        """Targets derived by earlier runs (same derivation key)."""
        return self._count(ALREADY_DERIVED)

    @property
    def failed(self) -> int:
        return self._count(FAILED, FAILED_BEFORE)

    @property
    def with_counterpart(self) -> int:
        """Targets that are an example A themselves (their A' is a captured counterpart)."""
        return self._count(COUNTERPART)

    def example_pairs(self) -> list[dict]:
        """The example pairs as ``Resolved.example_pairs`` gives them (number, ids, names)."""
        names = self.example_names if len(self.example_names) == len(self.examples) else self.examples
        return [
            {"pair": k, "a": a, "a_prime": ap, "a_name": n[0], "a_prime_name": n[1]}
            for k, ((a, ap), n) in enumerate(zip(self.examples, names, strict=True))
        ]

    def weighted_pairs(self, row: RunRow) -> list[dict]:
        """A target's example pairs with their weights, heaviest first (none for a target
        without weights: failed, not computed by this run)."""
        return weighted_pairs(self.example_pairs(), row.pair_weights) if row.pair_weights else []

    @property
    def failures(self) -> list[dict]:
        """``{"target", "reason"}`` per failed target, with ``"known": True`` for a failure
        remembered from an earlier run (``--retry-failed`` tries it again)."""
        out = []
        for r in self.rows:
            if r.status == FAILED_BEFORE:
                out.append({"target": r.target, "reason": r.reason, "known": True})
            elif r.status == FAILED:
                out.append({"target": r.target, "reason": r.reason})
        return out

    @property
    def warnings(self) -> dict[str, int]:
        """How many of the B' this run made (computed or from the cache) have each warning
        (engine/flags.py), in ``NAMES`` order, warnings no B' has left out."""
        # One pass over the rows (the record is saved after every batch), each row's names once.
        counts = Counter(n for r in self.rows if r.status in (COMPUTED, CACHED) for n in set(r.warnings))
        return {n: counts[n] for n in WARNING_NAMES if counts[n]}

    @property
    def with_warnings(self) -> int:
        """How many of the B' this run made have any warning."""
        return sum(bool(r.warnings) for r in self.rows if r.status in (COMPUTED, CACHED))

    @property
    def median_style_score(self) -> float | None:
        """The median style score (catalog/style_score.py, 0 like B's style, 1 like the target's)
        of the B' this run made that have one; None when none has."""
        return median_style_score([self])

    @property
    def clips(self) -> list[str]:
        """The B' this run committed (computed or taken from the cache), in target order."""
        return [r.b_prime for r in self.rows if r.status in (COMPUTED, CACHED) and r.b_prime]

    # -- as JSON -----------------------------------------------------------------------------

    def to_dict(self) -> dict:
        """The JSON form: the fields, with the counts, failures and new clips the rows make,
        in the order the records had before they were typed."""
        return self._ordered([r.to_dict() for r in self.rows])

    def _ordered(self, rows: list) -> dict:
        d = {f.name: getattr(self, f.name) for f in fields(self) if f.name not in ("rows", "excluded_pairs")}
        d = {k: list(v) if isinstance(v, list) else dict(v) if isinstance(v, dict) else v for k, v in d.items()}
        head = {k: d.pop(k) for k in (
            "recipe", "run_id", "run_name", "recipe_params", "examples", "example_names", "unpaired", "targets")}
        head["task_runner"] = d.pop("task_runner")
        counts = {k: getattr(self, k) for k in (
            "computed", "cached", "skipped", "failed", "with_counterpart", "with_warnings", "warnings",
            "median_style_score")}
        derived = {"failures": self.failures, "clips": self.clips}
        excluded = [asdict(e) for e in self.excluded_pairs]
        return head | counts | derived | {"excluded_pairs": excluded, "rows": rows} | d

    def to_json(self) -> str:
        """The record's text: one key a line, one row a line (C's JSON encoder: an indented
        dump takes Python's, 50 times slower), each row encoded once."""
        cache = self._row_json
        lines = []
        for row in self.rows:
            got = cache.get(id(row))
            if got is None or got[0] is not row:
                got = cache[id(row)] = (row, json.dumps(row.to_dict(), default=str))
            lines.append(got[1])
        if len(cache) > 2 * len(self.rows) + 64:  # rows replaced: forget those gone
            keep = {id(r) for r in self.rows}
            self._row_json = {k: v for k, v in cache.items() if k in keep}
        out = []
        for k, v in self._ordered([]).items():
            text = json.dumps(v, default=str)
            if k == "rows" and lines:
                text = "[\n    " + ",\n    ".join(lines) + "\n  ]"
            out.append(f"  {json.dumps(k)}: {text}")
        return "{\n" + ",\n".join(out) + "\n}\n"

    @classmethod
    def from_dict(cls, d: dict) -> RunSummary:
        """A summary from its JSON form, of this schema version or the version 1 before it
        (no ``schema_version``); raises ValueError when it is not a run record."""
        if not isinstance(d, dict) or not isinstance(d.get("recipe"), str) or "run_id" not in d:
            raise ValueError("not a run record")
        version = d.get("schema_version", 1)
        if not isinstance(version, int) or not 1 <= version <= SCHEMA_VERSION:
            raise ValueError(f"run record schema version {version!r} (this mana reads 1 to {SCHEMA_VERSION})")
        rows, excluded = d.get("rows") or [], d.get("excluded_pairs") or []
        if not isinstance(rows, list) or not isinstance(excluded, list):
            raise ValueError("its rows are not a list")
        simple = {f.name: d[f.name] for f in fields(cls) if f.name in d and f.name not in ("rows", "excluded_pairs")}
        try:
            return cls(
                **{**simple, "schema_version": SCHEMA_VERSION},
                rows=[RunRow.from_dict(r) for r in rows],
                excluded_pairs=[ExcludedPair(**e) for e in excluded],
            )
        except TypeError as e:
            raise ValueError(str(e)) from None


def warnings_text(summaries: list[RunSummary]) -> str:
    """The runs' warnings as the CLI's summary lines say them:
    ``24 with warnings: fit_residual 24, cleanup_max_joint_change 24`` (``0 with warnings``)."""
    n = sum(s.with_warnings for s in summaries)
    counts = {k: sum(s.warnings.get(k, 0) for s in summaries) for k in WARNING_NAMES}
    named = ", ".join(f"{k} {c}" for k, c in counts.items() if c)
    return f"{n} with warnings" + (f": {named}" if named else "")


def median_style_score(summaries: list[RunSummary]) -> float | None:
    """The median style score of every B' the runs made (computed or from the cache) that has
    one; None when none has."""
    scores = [r.style_score for s in summaries for r in s.rows
              if r.status in (COMPUTED, CACHED) and r.style_score is not None]  # fmt: skip
    return float(statistics.median(scores)) if scores else None


def style_text(summaries: list[RunSummary]) -> str:
    """The runs' median style score as the CLI's summary lines say it (``, median style score
    0.62``); "" when no B' has one."""
    m = median_style_score(summaries)
    return "" if m is None else f", median style score {m:.2f}"


def process_started(pid: int) -> float | None:
    """When the process ``pid`` started (s since the epoch), or None if there is none."""
    try:
        return psutil.Process(pid).create_time()
    except (psutil.Error, ValueError, OverflowError):
        return None


def _now() -> str:
    return datetime.now(UTC).isoformat()


def save_run(catalog: Catalog, summary: RunSummary) -> Path:
    """The run's record in ``CAT/runs/`` (its report is made from it), written atomically."""
    return RunFolders(catalog.root).write_run_record(str(summary.run_id), summary.to_json())


def load_run(path: Path) -> RunSummary:
    """A run record; a CatalogError naming the file when it cannot be read as one."""
    try:
        return RunSummary.from_dict(json.loads(path.read_text(encoding="utf-8")))
    except (OSError, ValueError) as e:
        why = str(e).splitlines()[0] if str(e) else type(e).__name__
        if why == "not a run record":
            raise CatalogError(f"{path}: not a run record") from None
        raise CatalogError(f"{path}: unreadable run record ({why})") from None


def find_run(catalog: Catalog, run_id: str) -> RunSummary:
    """The run's record; ``run_id`` may be a unique prefix (or "latest"). A record left
    "running" by a killed run holds every batch it committed."""
    paths = sorted(RunFolders(catalog.root).run_record_paths(), key=lambda p: p.stat().st_mtime)
    if run_id == "latest" and paths:
        return load_run(paths[-1])
    hits = [p for p in paths if p.stem.startswith(run_id)]
    if len(hits) != 1:
        what = "no run" if not hits else f"{len(hits)} runs"
        raise CatalogError(f"{shown(run_id)}: {what} with that id in {RunFolders(catalog.root).runs_dir}")
    return load_run(hits[0])


def all_runs(catalog: Catalog) -> tuple[list[RunSummary], list[str]]:
    """Every run record in ``CAT/runs/``, newest first (by ``started_at``, else the file's
    time), and a one-line problem for each record that cannot be read."""
    runs, problems = [], []
    for path in RunFolders(catalog.root).run_record_paths():
        try:
            run = load_run(path)
        except CatalogError as e:
            problems.append(str(e))
            continue
        started = run.started_at
        if not isinstance(started, str):
            started = datetime.fromtimestamp(path.stat().st_mtime, UTC).isoformat()
        runs.append((started, run))
    runs.sort(key=lambda sr: sr[0], reverse=True)
    return [r for _, r in runs], sorted(problems)
