"""`mana init | ingest | query | sql | show | lineage | export | fsck`: the catalog commands."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .cli import whole_number


def add_commands(sub: argparse._SubParsersAction) -> None:
    def catalog_arg(p: argparse.ArgumentParser) -> None:
        p.add_argument("--catalog", "-c", metavar="CAT", type=Path, required=True, help="catalog directory")

    p = sub.add_parser("init", help="create an empty catalog", description="Create an empty catalog directory.")
    p.add_argument("catalog", metavar="CAT", type=Path)
    p.set_defaults(func=_init)

    p = sub.add_parser(
        "ingest",
        help="add BVH files to a catalog",
        description="Scan folders recursively for BVH files and add them (the catalog is created if needed). "
        "Bad files are reported and skipped; exit status 1 if any failed.",
    )
    p.add_argument("folders", metavar="DIR", nargs="+", type=Path)
    catalog_arg(p)
    p.add_argument("--tag", action="append", default=[], metavar="KEY:VALUE", help="tag every clip (repeatable)")
    p.add_argument(
        "--label-pattern",
        metavar="PATTERN",
        help="turn file names into tags: a template like '{subject}_{trial}' or a regex with named "
        "groups (default: the Bandai Namco scheme dataset-N_{content}_{style}_{take})",
    )
    p.add_argument(
        "--workers",
        type=whole_number(1, 256),
        metavar="N",
        help="parser processes (default: cores - 1; in-process for < 64 files)",
    )
    p.add_argument("--format", choices=("table", "json"), default="table")
    p.set_defaults(func=_ingest)

    p = sub.add_parser("query", help="find clips by tag, kind and recipe", description="Find clips by tags.")
    catalog_arg(p)
    p.add_argument("--tag", action="append", default=[], metavar="TAG", help="clips must have every --tag")
    p.add_argument("--any-tag", action="append", default=[], metavar="TAG", help="...and at least one --any-tag")
    p.add_argument("--kind", choices=("captured", "derived"))
    p.add_argument("--recipe", metavar="NAME")
    p.add_argument("--where", metavar="SQL", help="one SQL expression on the columns, e.g. 'foot_slide_after < 0.5'")
    p.add_argument("--format", choices=("table", "csv", "json"), default="table")
    p.set_defaults(func=_query)

    p = sub.add_parser(
        "sql",
        help="SQL over the index (DuckDB)",
        description="Run one read-only query (SELECT, WITH … SELECT, DESCRIBE, SUMMARIZE) over the index with "
        "DuckDB. The table is `clips`; `tags` is a list column (e.g. WHERE list_contains(tags, 'style:elderly')). "
        "The query sees that table and nothing else: no files, no network, no extensions (see README.md).",
    )
    catalog_arg(p)
    p.add_argument("statement", metavar="SQL")
    p.add_argument("--format", choices=("table", "csv", "json"), default="table")
    p.set_defaults(func=_sql)

    p = sub.add_parser("show", help="everything about one clip", description="Show a clip's index row and provenance.")
    catalog_arg(p)
    p.add_argument("clip", metavar="CLIP", help="clip id or a unique prefix")
    p.add_argument("--format", choices=("table", "json"), default="table")
    p.set_defaults(func=_show)

    p = sub.add_parser(
        "lineage", help="a clip's chain of parents", description="Show the parents of a clip, recursively."
    )
    catalog_arg(p)
    p.add_argument("clip", metavar="CLIP")
    p.add_argument("--format", choices=("table", "json"), default="table")
    p.set_defaults(func=_lineage)

    p = sub.add_parser("export", help="write clips as BVH files", description="Export clips as BVH, one file per clip.")
    catalog_arg(p)
    p.add_argument("clips", metavar="CLIP", nargs="+")
    p.add_argument("-o", "--output", metavar="DIR", type=Path, required=True)
    p.set_defaults(func=_export)

    p = sub.add_parser(
        "fsck",
        help="check the catalog's files",
        description="Check every index part against the commit record, every row against its shard (digest, "
        "shape, finite values), the skeleton files and run records; list files no row uses and mana's temporary "
        "files. --repair removes only those; damaged committed data is named, never deleted.",
    )
    catalog_arg(p)
    p.add_argument("--repair", action="store_true")
    p.add_argument("--format", choices=("table", "json"), default="table")
    p.set_defaults(func=_fsck)


def _console():
    from rich.console import Console

    return Console()


def _open(path: Path):
    from catalog import Catalog

    return Catalog(path)


def _init(args: argparse.Namespace) -> int:
    from catalog import Catalog

    Catalog.create(args.catalog)
    print(f"catalog ready: {args.catalog}")
    return 0


def _ingest(args: argparse.Namespace) -> int:
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from catalog import Catalog
    from catalog.ingest import ingest

    cat = Catalog.create(args.catalog)
    with Progress(
        TextColumn("parsing"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=_console_err(),
        transient=True,
        disable=args.format == "json" or not sys.stderr.isatty(),
    ) as bar:
        task = bar.add_task("parse", total=None)
        report = ingest(
            cat,
            args.folders,
            tags=args.tag,
            label_pattern=args.label_pattern,
            workers=args.workers,
            progress=lambda done, total: bar.update(task, completed=done, total=total),
        )
    if args.format == "json":
        print(
            json.dumps(
                {
                    "added": len(report.added),
                    "already_present": report.already_present,
                    "failed": len(report.failed),
                    "failures": [{"path": p, "reason": r} for p, r in report.failed],
                    "clips": report.added,
                },
                indent=2,
            )
        )
    else:
        from rich.table import Table

        con = _console()
        con.print(
            f"added {len(report.added)} clip(s), {report.already_present} already present, "
            f"{len(report.failed)} failed  →  {args.catalog}"
        )
        if report.failed:
            t = Table("file", "reason", title="failed files")
            for p, r in report.failed:
                t.add_row(p, r)
            con.print(t)
    return 1 if report.failed else 0


def _console_err():
    from rich.console import Console

    return Console(stderr=True)


def _records(df) -> list[dict]:
    """DataFrame rows as JSON-ready dicts (timestamps as ISO text, arrays as lists)."""
    return json.loads(df.to_json(orient="records", date_format="iso"))


def _print_frame(df, fmt: str, columns: list[str] | None = None) -> None:
    if fmt == "json":
        print(json.dumps(_records(df), indent=2))
        return
    if fmt == "csv":
        out = df.copy()
        for c in out.columns:
            if out[c].dtype == object and out[c].map(_is_list).any():
                out[c] = out[c].map(_csv_list)
        out.to_csv(sys.stdout, index=False)
        return
    from rich.table import Table
    from rich.text import Text

    shown = df[columns] if columns else df
    t = Table(*[str(c) for c in shown.columns])
    for row in shown.itertuples(index=False):
        t.add_row(*[Text(_cell(v)) for v in row])  # Text: a name like "[b]x" is no rich markup
    _console().print(t)
    print(f"{len(df)} row(s)")


def _is_list(v) -> bool:
    return isinstance(v, (list, tuple)) or (hasattr(v, "tolist") and getattr(v, "ndim", 0) > 0)


def _csv_list(v) -> str | None:
    """A list cell as JSON text; a missing list (None, NaN or NA: a captured clip's parents,
    say) as an empty cell."""
    if not _is_list(v):
        return None
    return json.dumps(v.tolist() if hasattr(v, "tolist") else list(v), default=str)


def _cell(v) -> str:
    if hasattr(v, "tolist"):
        v = v.tolist()
    if isinstance(v, list):
        return ", ".join(str(x.get("clip_id", x)) if isinstance(x, dict) else str(x) for x in v)
    if isinstance(v, float):
        return "" if v != v else f"{v:.4g}"
    return "" if v is None else str(v)


def _query(args: argparse.Namespace) -> int:
    from catalog.query import query, unknown_terms

    cat = _open(args.catalog)
    df = query(
        cat,
        tags_all=args.tag,
        tags_any=args.any_tag,
        kind=args.kind,
        recipe=args.recipe,
        where=args.where,
    )
    cols = ["name", "clip_id", "kind", "frames", "fps", "recipe", "fit_residual", "foot_slide_after", "tags"]
    _print_frame(df, args.format, cols)
    # A tag or recipe no clip has is most likely a typo: say so on stderr (stdout stays the
    # answer, valid JSON or CSV), and fail when it left the answer empty (README, "Commands").
    hints = unknown_terms(cat.table(), [*args.tag, *args.any_tag], args.recipe)
    for hint in hints:
        print(f"mana query: {hint}", file=sys.stderr)
    return 1 if hints and df.empty else 0


def _sql(args: argparse.Namespace) -> int:
    from catalog.query import sql

    _print_frame(sql(_open(args.catalog), args.statement), args.format)
    return 0


def _show(args: argparse.Namespace) -> int:
    cat = _open(args.catalog)
    row = cat.row(args.clip)
    prov = cat.provenance(row["clip_id"])
    out = {k: (v.isoformat() if hasattr(v, "isoformat") else v) for k, v in row.items()}
    if args.format == "json":
        print(json.dumps({**out, "provenance": prov}, indent=2, default=str))
        return 0
    from rich.table import Table
    from rich.text import Text

    title = f"{row['name']}  {row['clip_id']}" if row.get("name") else row["clip_id"]
    t = Table("field", "value", title=Text(title))
    for k, v in sorted(out.items(), key=lambda kv: kv[0] != "name"):  # the name first
        if v is not None:
            t.add_row(k, Text(_cell(v) if not isinstance(v, str) else v))
    _console().print(t)
    return 0


def _lineage(args: argparse.Namespace) -> int:
    from catalog.query import lineage

    tree = lineage(_open(args.catalog), args.clip)
    if args.format == "json":
        print(json.dumps(tree, indent=2))
        return 0
    from rich.text import Text
    from rich.tree import Tree

    def label(n: dict) -> str:
        role = f"[{n['role']}{n.get('pair', '') if n['role'] != 'b' else ''}] " if n.get("role") else ""
        if n.get("missing"):
            return f"{role}{n['clip_id']} (missing)"
        what = f"recipe {n['recipe']}" if n["kind"] == "derived" else (n["source"] or "captured")
        return f"{role}{n['name']}  {n['clip_id']}  {what}" if n.get("name") else f"{role}{n['clip_id']}  {what}"

    # Text, not markup: the roles "[b]", "[a0]" and names in brackets are no rich styles.
    def grow(node: Tree, n: dict) -> None:
        for p in n["parents"]:
            grow(node.add(Text(label(p))), p)

    root = Tree(Text(label(tree)))
    grow(root, tree)
    _console().print(root)
    return 0


def _export(args: argparse.Namespace) -> int:
    from catalog.export import export

    for path in export(_open(args.catalog), args.clips, args.output):
        print(path)
    return 0


def _fsck(args: argparse.Namespace) -> int:
    from catalog.fsck import fsck

    r = fsck(_open(args.catalog), repair=args.repair)
    if args.format == "json":
        keys = ("rows", "parts", "problems", "orphans", "notes", "removed", "kept", "cannot_repair")
        print(json.dumps({k: getattr(r, k) for k in keys}, indent=2))
    else:
        print(
            f"{r.parts} index part(s), {r.rows} index rows checked: {len(r.problems)} problem(s), "
            f"{len(r.orphans)} orphan file(s)"
        )
        for kind, lines in (
            ("problem", r.problems),
            ("orphan", r.orphans),
            ("note", r.notes),
            ("removed", r.removed),
            ("kept", r.kept),
            ("cannot repair", r.cannot_repair),
        ):
            for line in lines:
                print(f"{kind}: {line}")
        if r.problems and not args.repair:
            print("fsck --repair removes only orphan and temporary files; it never deletes damaged committed data")
    return 0 if not r.problems and not r.orphans else 1
