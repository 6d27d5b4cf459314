"""The HTML report of one enrich run, from its record in ``CAT/runs/<run_id>.json``."""

from __future__ import annotations

import json
from pathlib import Path

from catalog import Catalog, CatalogError
from catalog.recipes import NAME_RULE, is_name
from engine.motion import Motion

from .report import EncodedClip, ReportWriter, encode_target


def run_record(catalog: Catalog, run_id: str) -> dict:
    """The run's record; ``run_id`` may be a unique prefix (or "latest"). A record left
    "running" by a killed run holds every batch it committed, and makes their report."""
    runs = [p for p in (catalog.root / "runs").glob("*.json") if not p.name.startswith(".")]  # not temp files
    runs.sort(key=lambda p: p.stat().st_mtime)
    if run_id == "latest" and runs:
        return _load(runs[-1])
    hits = [p for p in runs if p.stem.startswith(run_id)]
    if len(hits) != 1:
        what = "no run" if not hits else f"{len(hits)} runs"
        raise CatalogError(f"{run_id}: {what} with that id in {catalog.root / 'runs'}")
    return _load(hits[0])


def _load(path: Path) -> dict:
    try:
        run = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise CatalogError(f"{path}: unreadable run record ({str(e).splitlines()[0]})") from None
    if not isinstance(run, dict) or "recipe" not in run or "run_id" not in run:
        raise CatalogError(f"{path}: not a run record")
    return run


def report_path(catalog: Catalog, run: dict) -> Path:
    """``CAT/reports/<recipe>-<run id prefix>.html``, built only from a checked recipe name and
    run id (a run record is a file on disk: it may have been edited)."""
    recipe, run_id = run.get("recipe"), str(run.get("run_id"))[:8]
    if not is_name(recipe):
        raise CatalogError(f"run {run_id}: recipe {recipe!r} is not a recipe name: {NAME_RULE}")
    if not (run_id.isascii() and run_id.isalnum()):
        raise CatalogError(f"run {run_id!r}: a run id is ASCII letters and digits")
    return catalog.root / "reports" / f"{recipe}-{run_id}.html"


def run_writer(catalog: Catalog, run: dict, out: str | Path | None = None) -> ReportWriter:
    """A streaming writer for a run's report (recipe and examples from the run record);
    targets are added with ``add_target``. The example pairs' clips go in the page once, for
    the player next to every target (a pair that cannot be read is listed without them)."""
    examples, clips = [], []
    for a, ap in run.get("examples", []):
        got = [m if isinstance(m, Motion) else None for m in catalog.read_motions([a, ap])]
        names = [m.name if m is not None and m.name else c for m, c in zip(got, (a, ap), strict=True)]
        examples.append((names[0], names[1]))
        clips.append((got[0], got[1]))
    title = f"mana enrich — {run['recipe']} (run {run.get('run_name') or run['run_id']})"
    recipe = run.get("recipe_params", {"name": run["recipe"]})
    return ReportWriter(Path(out) if out else report_path(catalog, run), title, recipe, examples, example_clips=clips)


def add_target(writer: ReportWriter, recipe: str, row: dict, encoded: dict[str, EncodedClip | None]) -> None:
    """One row of a run record (target, tags, b_prime, status, reason, metrics) with its encoded B
    and B' (``encode_target``; empty where there is nothing to show)."""
    b, bp = encoded.get("b"), encoded.get("bp")
    name = (b.meta.get("name") if b else None) or row["target"]
    writer.add(
        {
            "target": row["target"],
            "name": name,
            "tags": " ".join(row.get("tags") or []),
            "b_prime_id": row.get("b_prime") or "",
            "status": row["status"] if not row.get("reason") else f"failed: {row['reason']}",
            "frames": b.meta["source_frames"] if b else None,
            "frames_b_prime": bp.meta["source_frames"] if bp else None,
            "fit_residual": row.get("fit_residual"),
            "length_ratio": row.get("length_ratio"),
            "foot_slide_after": row.get("foot_slide_after"),
            "cleanup_max_joint_change": row.get("cleanup_max_joint_change"),
            # Which example pair was left out, and why (engine/pairs.py): "" when all were fit.
            "verdict": row.get("verdict") or "",
            "title": f"{name}  →  {recipe}",
        },
        encoded,
    )


def write_run_report(catalog: Catalog, run: dict, out: str | Path | None = None) -> Path:
    """Write the report of a run: its recipe, example pairs, and the targets it computed, took
    from the cache or failed on (targets derived by earlier runs are in their own reports).

    Streams: the clips are read (one index lookup for all of them) and written one target at
    a time, so memory does not grow with the number of targets.
    """
    rows = [r for r in run["rows"] if r["status"] != "already derived"]
    bs = catalog.read_motions([r["target"] for r in rows])
    bps = catalog.read_motions([r.get("b_prime") or "" for r in rows])
    with run_writer(catalog, run, out) as w:
        for r, b, bp in zip(rows, bs, bps, strict=True):
            b = b if isinstance(b, Motion) else None  # a failed target's B may be what failed (a damaged shard)
            bp = bp if isinstance(bp, Motion) and r.get("b_prime") else None
            add_target(w, run["recipe"], r, encode_target(b, bp))
    return w.path


def all_runs(catalog: Catalog) -> tuple[list[dict], list[str]]:
    """Every run record in ``CAT/runs/``, newest first (by ``started_at``, else the file's
    time), and a one-line problem for each record that cannot be read."""
    runs, problems = [], []
    for path in (catalog.root / "runs").glob("*.json"):
        if path.name.startswith("."):  # temp files
            continue
        try:
            run = _load(path)
        except CatalogError as e:
            problems.append(str(e))
            continue
        started = run.get("started_at")
        if not isinstance(started, str):
            from datetime import UTC, datetime

            started = datetime.fromtimestamp(path.stat().st_mtime, UTC).isoformat()
        runs.append((started, run))
    runs.sort(key=lambda sr: sr[0], reverse=True)
    return [r for _, r in runs], sorted(problems)
