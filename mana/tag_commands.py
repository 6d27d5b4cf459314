"""`mana tag | suggest-tags`: edit clips' tags (tag-edit records), and propose missing ones by
their nearest labelled neighbours (suggestion records) for review and `mana tag --accept`."""

from __future__ import annotations

import argparse
import sys

from . import jsonout, tables
from .catalog_commands import chosen_clips
from .errors import UsageError
from .options import catalog_option, selection_options


def _fraction(text: str) -> float:
    """An argparse type: a number in [0, 1]."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text[:40]!r} is not a number") from None
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"{value} is outside [0, 1]")
    return value


_fraction.__name__ = "number in [0, 1]"


KEYS = ("content", "style")  # catalog.suggest.KEYS (the catalog is imported by the command only)


def add_commands(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "tag",
        help="add or remove clips' tags",
        description="Add and remove KEY:VALUE tags of clips: the clips named (ids or unique prefixes; `-` reads "
        "ids from stdin) or a selection (--tag, --any-tag, --kind, --recipe, --where: as for `mana query`). Each "
        "edit is a tag-edit record (who, when, --note); the clip's data and id never change, and `mana show` "
        "lists the history. --accept makes the clips' suggested tags (`mana suggest-tags`) real tags: those with "
        "at least --min-confidence, of the clips named, or of every clip when none is.",
    )
    catalog_option(p)
    p.add_argument("clips", metavar="CLIP", nargs="*", help="clip ids; - reads them from stdin")
    selection_options(p)
    p.add_argument("--add", action="append", default=[], metavar="KEY:VALUE", help="add this tag (repeatable)")
    p.add_argument("--remove", action="append", default=[], metavar="KEY:VALUE", help="remove this tag (repeatable)")
    p.add_argument("--note", metavar="TEXT", help="why (one line, kept with the edit)")
    p.add_argument("--accept", action="store_true", help="turn suggested tags into tags")
    p.add_argument(
        "--min-confidence",
        type=_fraction,
        metavar="C",
        help="with --accept: suggestions with at least this confidence (default: catalog.suggest."
        "ACCEPT_CONFIDENCE, the threshold 98%% right on dataset-2)",
    )
    p.add_argument("--format", choices=("table", "json"), default="table")
    p.set_defaults(func=_tag)

    p = sub.add_parser(
        "suggest-tags",
        help="propose missing content:/style: tags by nearest labelled clips",
        description="For each clip lacking a KEY: tag, propose one by a vote of its 5 nearest clips with one "
        "(by the descriptor's content part for content, style part for style), weighted by distance; the "
        "confidence is the winner's share of the weights (catalog/suggest.py). Proposals are stored as "
        "suggestion records, apart from tags (the clip view's `suggested_tags`), and listed; `mana tag --accept` "
        "makes them tags.",
    )
    catalog_option(p)
    p.add_argument("--key", choices=KEYS, action="append", help="the key to suggest (default: both)")
    p.add_argument(
        "--min-confidence", type=_fraction, default=0.0, metavar="C", help="keep only suggestions this confident"
    )
    p.add_argument("--format", choices=("table", "json"), default="table")
    p.set_defaults(func=_suggest_tags)


def _tag(args: argparse.Namespace) -> int:
    from catalog import Catalog
    from catalog.suggest import ACCEPT_CONFIDENCE, accepted_tags
    from catalog.tagedits import commit_edits, make_edits

    cat = Catalog(args.catalog)
    if args.accept:
        if args.add or args.remove:
            raise UsageError("--accept goes without --add and --remove")
        ids = chosen_clips(cat, args, allow_none=True)
        clips = cat.clips()
        if ids:
            import pyarrow as pa
            import pyarrow.compute as pc

            wanted = pa.array([cat.resolve(c) for c in ids], type=pa.string())
            clips = clips.filter(pc.is_in(clips.column("clip_id"), value_set=wanted))
        least = ACCEPT_CONFIDENCE if args.min_confidence is None else args.min_confidence
        found = accepted_tags(clips, least)
        records = []
        for cid, tag, confidence in found:
            records += make_edits(cat, [cid], add=[tag], note=f"suggested, confidence {confidence:.3f}",
                                  via="mana tag --accept")  # fmt: skip
        changes = [(cid, [tag], []) for cid, tag, _ in found]
    else:
        if args.min_confidence is not None:
            raise UsageError("--min-confidence goes with --accept")
        ids = chosen_clips(cat, args)
        records = make_edits(cat, ids, args.add, args.remove, args.note)
        changes = [(r["clip_id"], r["added"], r["removed"]) for r in records]
    cat.check_writable()
    commit_edits(cat, records)
    if args.format == "json":
        jsonout.emit({"edited": [{"clip_id": c, "added": a, "removed": r} for c, a, r in changes]})
        return 0
    for cid, added, removed in changes:
        print(f"{cid}: " + " ".join([*(f"+{t}" for t in added), *(f"-{t}" for t in removed)]))
    print(f"{len(changes)} edit(s) committed", file=sys.stderr)
    return 0


def _suggest_tags(args: argparse.Namespace) -> int:
    from catalog import Catalog
    from catalog.suggest import commit_suggestions, suggest

    cat = Catalog(args.catalog)
    records = [r for key in args.key or KEYS for r in suggest(cat, key, args.min_confidence)]
    if records:
        cat.check_writable()
        commit_suggestions(cat, records)
    names = dict(zip(*cat.clips().select(["clip_id", "name"]).to_pydict().values(), strict=True))
    if args.format == "json":
        jsonout.emit({"suggestions": [{"clip_id": r["clip_id"], "name": names.get(r["clip_id"]), "tag": r["tag"],
                                       "confidence": r["confidence"], "neighbours": r["neighbours"]}
                                      for r in records]})  # fmt: skip
        return 0
    t = tables.Table("clip_id", "name", "suggested", "confidence", ids=["clip_id"], title="suggested tags")
    for r in records:
        t.add_row(r["clip_id"], names.get(r["clip_id"]) or "", r["tag"], f"{r['confidence']:.3f}")
    tables.show(t)
    print(f"{len(records)} suggestion(s); `mana tag --accept` makes those of confidence ≥ C tags")
    return 0
