"""What ``mana enrich`` and ``nightly`` say of a recipe's example set: the example clips left
unpaired (a dry run lists them by name), the targets that are an example A themselves (a
captured counterpart, named: not enriched), and each target's pair weights, heaviest first
(catalog/examplesets.py)."""

from __future__ import annotations

from catalog.examplesets import short_labels, weighted_pairs, weights_text
from catalog.runs import COUNTERPART, RunRow, RunSummary
from engine.errors import printable

# How many pairs a target's line names, heaviest first (the run record and report hold all).
SHOWN_PAIRS = 5


def named(clip: str | None, name: str | None) -> str:
    """A clip as a curator reads it: the name it was ingested under, with its clip id."""
    clip = clip or "?"
    return f"{printable(name)} ({clip})" if name and name != clip else clip


def counterpart_text(row: RunRow) -> str:
    """``its A' dataset-2_run_elderly_001 (c…) is captured``, for a row of status COUNTERPART."""
    return f"its A' {named(row.counterpart, row.counterpart_name)} is captured"


def set_lines(summary: RunSummary, dry_run: bool = False) -> list[str]:
    """Lines after a run's table (or a dry run's list): the targets with a captured
    counterpart, the unpaired example clips (in a dry run), and, with several pairs, each
    target's pair weights."""
    out = [
        f"  {COUNTERPART} {named(r.target, r.name)}: {counterpart_text(r)}, not enriched"
        for r in summary.rows
        if r.status == COUNTERPART
    ]
    if dry_run:
        for u in summary.unpaired:
            side = "A" if u["side"] == "a" else "A'"
            out.append(f"  unpaired {side} {named(u['clip_id'], u['name'])}: {printable(u['why'])}")
    if len(summary.examples) > 1:
        # Each pair by what tells its A from the others' (its kind of motion, in an example set).
        pairs = summary.example_pairs()
        for p, label in zip(pairs, short_labels([p["a_name"] for p in pairs]), strict=True):
            p["label"] = label
        for r in summary.rows:
            if r.pair_weights and (ranked := weighted_pairs(pairs, r.pair_weights)):
                weights = printable(weights_text(ranked, SHOWN_PAIRS, "label"))
                out.append(f"  pair weights of {named(r.target, r.name)}: {weights}")
    return out


def set_json(summary: RunSummary) -> dict:
    """The same for ``--format json``: ``examples`` (number, ids and names of each pair),
    ``unpaired``, ``counterparts`` (target and its A') and ``pair_weights`` (target id → every
    pair with its weight, heaviest first)."""
    return {
        "examples": summary.example_pairs(),
        "unpaired": summary.unpaired,
        "counterparts": [
            {"target": r.target, "name": r.name, "a_prime": r.counterpart, "a_prime_name": r.counterpart_name}
            for r in summary.rows
            if r.status == COUNTERPART
        ],
        "pair_weights": {r.target: ranked for r in summary.rows if (ranked := summary.weighted_pairs(r))},
    }
