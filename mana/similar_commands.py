"""`mana similar`: the clips nearest one clip by its motion descriptor's content or style."""

from __future__ import annotations

import argparse
import sys

from . import jsonout, tables
from .options import catalog_option, whole_number

MAX_K = 100_000


def add_commands(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "similar",
        help="the clips nearest one clip, by content or style",
        description="The clips nearest CLIP by its motion descriptor (catalog/similar.py), nearest first, with "
        "distances: --by content (what the body does) or --by style (how). --format ids prints one clip id per "
        "line, for `mana export -`.",
    )
    p.add_argument("clip", metavar="CLIP", help="a clip id or a unique prefix")
    catalog_option(p)
    p.add_argument("-k", type=whole_number(1, MAX_K), default=10, metavar="N", help="how many (default 10)")
    p.add_argument("--by", choices=("content", "style"), default="content")
    p.add_argument("--tag", action="append", default=[], metavar="TAG", help="neighbours must have every --tag")
    p.add_argument("--format", choices=("table", "json", "ids"), default="table")
    p.set_defaults(func=_similar)


def _similar(args: argparse.Namespace) -> int:
    from catalog import Catalog
    from catalog.ingest import check_tag
    from catalog.similar import neighbours

    tags = tuple(check_tag(t) for t in args.tag)
    found = neighbours(Catalog(args.catalog), args.clip, args.k, args.by, tags)
    if args.format == "ids":
        for n in found:
            print(n.clip_id)
    elif args.format == "json":
        jsonout.emit({"clip": args.clip, "by": args.by, "k": args.k,
                      "neighbours": [{"clip_id": n.clip_id, "name": n.name, "distance": n.distance,
                                      "tags": n.tags} for n in found]})
    else:
        t = tables.Table("clip_id", "name", "distance", "tags", ids=["clip_id"], drop=["tags"],
                         title=f"nearest {args.clip} by {args.by}")
        for n in found:
            t.add_row(n.clip_id, n.name or "", f"{n.distance:.3f}", " ".join(n.tags))
        tables.show(t)
    if not found:
        print("mana similar: no other described clip" + (" has every --tag" if tags else ""), file=sys.stderr)
    return 0 if found else 1
