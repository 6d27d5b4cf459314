"""The HTML report of one enrich run, from its record (``catalog.runs.RunSummary``)."""

from __future__ import annotations

from pathlib import Path

from catalog import Catalog, CatalogError
from catalog.examplesets import short_labels, weighted_pairs, weights_text
from catalog.recipes import NAME_RULE, is_name
from catalog.runfolders import RunFolders
from catalog.runs import ALREADY_DERIVED, COUNTERPART, RunRow, RunSummary
from engine.motion import Motion

from .report import EncodedClip, ReportWriter, encode_target


def report_path(catalog: Catalog, run: RunSummary) -> Path:
    """``CAT/reports/<recipe>-<run id prefix>/``, the report's folder (its page ``index.html``),
    built only from a checked recipe name and run id (a run record is a file on disk: it may
    have been edited)."""
    recipe, run_id = run.recipe, str(run.run_id)[:8]
    if not is_name(recipe):
        raise CatalogError(f"run {run_id}: recipe {recipe!r} is not a recipe name: {NAME_RULE}")
    if not (run_id.isascii() and run_id.isalnum()):
        raise CatalogError(f"run {run_id!r}: a run id is ASCII letters and digits")
    return RunFolders(catalog.root).reports_dir / f"{recipe}-{run_id}"


def run_writer(catalog: Catalog, run: RunSummary, out: str | Path | None = None) -> ReportWriter:
    """A streaming writer for a run's report (recipe and examples from the run's summary);
    targets are added with ``add_target``. The example pairs' clips go in the page once, for
    the player next to every target (a pair that cannot be read is listed without them). The
    targets the plan set apart as an example A themselves are in it already, each naming its
    captured counterpart (its A')."""
    examples, clips = [], []
    for a, ap in run.examples:
        got = [m if isinstance(m, Motion) else None for m in catalog.read_motions([a, ap])]
        names = [m.name if m is not None and m.name else c for m, c in zip(got, (a, ap), strict=True)]
        examples.append((names[0], names[1]))
        clips.append((got[0], got[1]))
    title = f"mana enrich — {run.recipe} (run {run.run_name or run.run_id})"
    recipe = run.recipe_params or {"name": run.recipe}
    path = Path(out) if out else report_path(catalog, run)
    # With several pairs the pair weights take the tags' room at first: fifteen columns do not
    # fit a 1,280 px window (the filter still finds tags; the columns menu shows them).
    hidden = ("tags",) if len(examples) > 1 else ()
    return _RunReport(path, title, recipe, examples, example_clips=clips, run=run, hidden_columns=hidden)


# How many pairs a target's pair_weights cell names, heaviest first (the player's example-pair
# menu gives every pair's weight for the target shown).
SHOWN_PAIRS = 4


class _RunReport(ReportWriter):
    """A run's report: the targets set apart as an example A themselves (a captured
    counterpart) go last, after the targets the run made, each shown with its own pair: the
    target as A and its captured counterpart as A'."""

    def __init__(self, *args, run: RunSummary, **kw):
        super().__init__(*args, **kw)
        self.run = run
        # Each pair by what tells its A from the others' (its kind of motion, in an example set).
        self.labels = short_labels([a for a, _ in self.examples])

    def close(self) -> Path:
        own = {a: k for k, (a, _) in enumerate(self.run.examples)}
        for row in self.run.rows:
            if row.status == COUNTERPART:
                add_target(self, self.run.recipe, row, {}, pair=own.get(row.target))
        return super().close()


def add_target(
    writer: ReportWriter, recipe: str, row: RunRow, encoded: dict[str, EncodedClip | None], pair: int | None = None
) -> None:
    """One row of a run (target, tags, B', status, reason, metrics, pair weights) with its
    encoded B and B' (``encode_target``; empty where there is nothing to show). ``pair``: the
    example pair the player shows it with first (default: the one that counted most for it)."""
    b, bp = encoded.get("b"), encoded.get("bp")
    name = (b.meta.get("name") if b else None) or row.name or row.target
    status = row.status if not row.reason else f"failed: {row.reason}"
    if row.status == COUNTERPART:
        status = f"{COUNTERPART}: {row.counterpart_name or row.counterpart}"
    # How much each example pair counted in this target's fit, heaviest first.
    short = getattr(writer, "labels", None) or short_labels([a for a, _ in writer.examples])
    labels = [{"pair": k, "a_name": a, "a_prime_name": ap, "label": short[k]}
              for k, (a, ap) in enumerate(writer.examples)]  # fmt: skip
    ranked = weighted_pairs(labels, row.pair_weights) if row.pair_weights and len(labels) > 1 else []
    writer.add(
        {
            "target": row.target,
            "name": name,
            "tags": " ".join(row.tags),
            "b_prime_id": row.b_prime or "",
            "status": status,
            "frames": b.meta["source_frames"] if b else None,
            "frames_b_prime": bp.meta["source_frames"] if bp else None,
            "fit_residual": row.fit_residual,
            "length_ratio": row.length_ratio,
            "foot_slide_after": row.foot_slide_after,
            "cleanup_max_joint_change": row.cleanup_max_joint_change,
            "style_score": row.style_score,  # catalog/style_score.py: 0 like B's style, 1 like the target's
            # Which example pair was left out, and why (engine/pairs.py): "" when all were fit.
            "verdict": row.verdict or "",
            **({"pair_weights": weights_text(ranked, SHOWN_PAIRS, "label")} if len(labels) > 1 else {}),
            "title": f"{name}  →  {recipe}",
            "pair": pair if pair is not None else ranked[0]["pair"] if ranked else None,
            "weights": [float(w) for w in row.pair_weights] if ranked else None,
        },
        encoded,
    )


def write_run_report(catalog: Catalog, run: RunSummary, out: str | Path | None = None) -> Path:
    """Write the report of a run: its recipe, example pairs, and the targets it computed, took
    from the cache or failed on (targets derived by earlier runs are in their own reports), to
    the folder ``out`` (default ``report_path``); returns its page, ``index.html``.

    Streams: the clips are read (one index lookup for all of them) and written one target at
    a time, so memory does not grow with the number of targets.
    """
    rows = [r for r in run.rows if r.status not in (ALREADY_DERIVED, COUNTERPART)]  # counterparts: run_writer
    bs = catalog.read_motions([r.target for r in rows])
    bps = catalog.read_motions([r.b_prime or "" for r in rows])
    w = run_writer(catalog, run, out)
    with w:
        for r, b, bp in zip(rows, bs, bps, strict=True):
            b = b if isinstance(b, Motion) else None  # a failed target's B may be what failed (a damaged shard)
            bp = bp if isinstance(bp, Motion) and r.b_prime else None
            add_target(w, run.recipe, r, encode_target(b, bp))
    return w.page
