"""Options several commands share: the catalog, a selection of its clips, whole-number counts."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path


def whole_number(lo: int, hi: int) -> Callable[[str], int]:
    """An argparse type: a whole number in [lo, hi] (counts of workers, batch sizes …)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"{value} is outside [{lo}, {hi}]")
        return value

    parse.__name__ = "whole number"  # argparse names the type in its messages
    return parse


CATALOG_ENV = "MANA_CATALOG"


def catalog_option(p: argparse.ArgumentParser, required: bool = True, positional: bool = False) -> None:
    """``--catalog/-c CAT``, the one spelling of a command's catalog; ``$MANA_CATALOG`` when not
    given. ``required``: without either, a one-line usage error. ``positional``: also accept the
    old ``mana init CAT`` form (deprecated)."""
    p.add_argument(
        "--catalog",
        "-c",
        metavar="CAT",
        type=Path,
        help=f"catalog directory (default: ${CATALOG_ENV})",
    )
    if positional:
        p.add_argument("catalog_positional", metavar="CAT", nargs="?", type=Path, help="deprecated: use --catalog")
    p.set_defaults(catalog_parser=p, catalog_required=required)


def selection_options(p: argparse.ArgumentParser) -> None:
    """A selection of clips, as ``mana query`` makes it (``export``, ``browse``)."""
    p.add_argument("--tag", action="append", default=[], metavar="TAG", help="clips must have every --tag")
    p.add_argument("--any-tag", action="append", default=[], metavar="TAG", help="...and at least one --any-tag")
    p.add_argument("--kind", choices=("captured", "derived"))
    p.add_argument("--recipe", metavar="NAME")
    p.add_argument("--where", metavar="SQL", help="one SQL expression on the columns, e.g. 'foot_slide_after < 0.5'")
