"""The HTML report of one enrich run, from its record in ``CAT/runs/<run_id>.json``."""

from __future__ import annotations

import json
from pathlib import Path

from catalog import Catalog, CatalogError

from .report import write_report


def run_record(catalog: Catalog, run_id: str) -> dict:
    """The run's record; ``run_id`` may be a unique prefix (or "latest")."""
    runs = sorted((catalog.root / "runs").glob("*.json"), key=lambda p: p.stat().st_mtime)
    if run_id == "latest" and runs:
        return json.loads(runs[-1].read_text())
    hits = [p for p in runs if p.stem.startswith(run_id)]
    if len(hits) != 1:
        what = "no run" if not hits else f"{len(hits)} runs"
        raise CatalogError(f"{run_id}: {what} with that id in {catalog.root / 'runs'}")
    return json.loads(hits[0].read_text())


def report_path(catalog: Catalog, run: dict) -> Path:
    return catalog.root / "reports" / f"{run['recipe']}-{str(run['run_id'])[:8]}.html"


def write_run_report(catalog: Catalog, run: dict, out: str | Path | None = None) -> Path:
    """Write the report of a run: its recipe, example pairs, and the targets it computed, took
    from the cache or failed on (targets derived by earlier runs are in their own reports)."""
    rows = [r for r in run["rows"] if r["status"] != "already derived"]
    targets = []
    for r in rows:
        try:
            b = catalog.read_motion(r["target"])
        except CatalogError:  # the reason it failed (a corrupt shard, say): list it without a player
            b = None
        bp = catalog.read_motion(r["b_prime"]) if r.get("b_prime") else None
        targets.append(
            {
                "target": r["target"],
                "name": b.name if b is not None else r["target"],
                "b_prime_id": r.get("b_prime") or "",
                "status": r["status"] if not r.get("reason") else f"failed: {r['reason']}",
                "frames": b.n_frames if b is not None else None,
                "frames_b_prime": bp.n_frames if bp is not None else None,
                "fit_residual": r.get("fit_residual"),
                "length_ratio": r.get("length_ratio"),
                "foot_slide_after": r.get("foot_slide_after"),
                "title": f"{b.name if b is not None else r['target']}  →  {run['recipe']}",
                "b": b,
                "b_prime": bp,
            }
        )
    examples = []
    for a, ap in run.get("examples", []):
        try:
            examples.append((catalog.read_motion(a).name or a, catalog.read_motion(ap).name or ap))
        except CatalogError:
            examples.append((a, ap))
    path = Path(out) if out else report_path(catalog, run)
    path.parent.mkdir(parents=True, exist_ok=True)
    title = f"mana enrich — {run['recipe']} (run {run.get('run_name') or run['run_id']})"
    return write_report(path, title, run.get("recipe_params", {"name": run["recipe"]}), examples, targets)
