"""`mana init | ingest | query | sql | show | lineage | export | runs | fsck`: the catalog commands."""

from __future__ import annotations

import argparse
import base64
import json
import sys
from pathlib import Path

from . import jsonout, tables
from .errors import UsageError
from .options import catalog_option, selection_options, whole_number


def add_commands(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "init",
        help="create an empty catalog",
        description="Create an empty catalog directory (`mana init CAT` still works, deprecated).",
    )
    catalog_option(p, positional=True)
    p.set_defaults(func=_init)

    p = sub.add_parser(
        "ingest",
        help="add BVH files to a catalog",
        description="Add BVH files, and every *.bvh under folders (recursively), to a catalog (created if "
        "needed). Bad files, missing paths and files that are not .bvh are reported and skipped; exit status 1 "
        "if any failed.",
    )
    p.add_argument("folders", metavar="PATH", nargs="+", type=Path, help="BVH files or folders")
    catalog_option(p)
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

    p = sub.add_parser(
        "query",
        help="find clips by tag, kind and recipe",
        description="Find clips by tags. --format ids prints one clip id per line, for `mana export -`.",
    )
    catalog_option(p)
    selection_options(p)
    p.add_argument("--format", choices=("table", "csv", "json", "ids"), default="table")
    p.set_defaults(func=_query)

    p = sub.add_parser(
        "sql",
        help="SQL over the index (DuckDB)",
        description="Run one read-only query (SELECT, WITH … SELECT, DESCRIBE, SUMMARIZE) over the index with "
        "DuckDB. The table is `clips`; `tags` is a list column (e.g. WHERE list_contains(tags, 'style:elderly')). "
        "The query sees that table and nothing else: no files, no network, no extensions (see README.md).",
    )
    catalog_option(p)
    p.add_argument("statement", metavar="SQL")
    p.add_argument("--format", choices=("table", "csv", "json"), default="table")
    p.set_defaults(func=_sql)

    p = sub.add_parser("show", help="everything about one clip", description="Show a clip's index row and provenance.")
    catalog_option(p)
    p.add_argument("clip", metavar="CLIP", help="clip id or a unique prefix")
    p.add_argument("--format", choices=("table", "json"), default="table")
    p.set_defaults(func=_show)

    p = sub.add_parser(
        "lineage", help="a clip's chain of parents", description="Show the parents of a clip, recursively."
    )
    catalog_option(p)
    p.add_argument("clip", metavar="CLIP")
    p.add_argument("--format", choices=("table", "json"), default="table")
    p.set_defaults(func=_lineage)

    p = sub.add_parser(
        "export",
        help="write clips as BVH files",
        description="Export clips as BVH, one file per clip: the clips named (ids or unique prefixes; `-` reads "
        "ids from stdin, one per line, e.g. from `mana query --format ids`), or the clips a selection finds "
        "(--tag, --any-tag, --kind, --recipe, --where: as for `mana query`).",
    )
    catalog_option(p)
    p.add_argument("clips", metavar="CLIP", nargs="*", help="clip ids; - reads them from stdin")
    selection_options(p)
    p.add_argument("-o", "--output", metavar="DIR", type=Path, required=True)
    p.set_defaults(func=_export)

    p = sub.add_parser(
        "runs",
        help="list enrich runs",
        description="List the enrich runs recorded in CAT/runs/, newest first: id, recipe, status (running, "
        "completed, failed, or 'never finished': killed while running), counts, report. JSON: the records' "
        "fields, and 'alive' for a running one.",
    )
    catalog_option(p)
    p.add_argument("--format", choices=("table", "json"), default="table")
    p.set_defaults(func=_runs)

    p = sub.add_parser(
        "fsck",
        help="check the catalog's files",
        description="Check every index part against the commit record, every row against its shard (digest, "
        "shape, finite values), the skeleton files and run records; list files no row uses and mana's temporary "
        "files. --repair removes only those; damaged committed data is named, never deleted. --recompute also "
        "recomputes derived clips from their recorded lineage (inputs, settings, engine version) and compares "
        "digests: the way to find a forgery or a nondeterminism (about a second per clip).",
    )
    catalog_option(p)
    p.add_argument("--repair", action="store_true")
    p.add_argument("--recompute", action="store_true", help="recompute derived clips from their lineage")
    p.add_argument(
        "--sample",
        type=whole_number(1, 10**9),
        metavar="N",
        help="with --recompute: only N derived clips, drawn at random",
    )
    p.add_argument("--format", choices=("table", "json"), default="table")
    p.set_defaults(func=_fsck)


def _console():
    return tables.console()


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
        jsonout.emit(
            {
                "added": len(report.added),
                "already_present": report.already_present,
                "failed": len(report.failed),
                "failures": [{"path": p, "reason": r} for p, r in report.failed],
                "clips": report.added,
            }
        )
    else:
        _console().print(
            f"added {len(report.added)} clip(s), {report.already_present} already present, "
            f"{len(report.failed)} failed  →  {args.catalog}"
        )
        if report.failed:
            t = tables.Table("file", "reason", title="failed files")
            for p, r in report.failed:
                t.add_row(p, r)
            tables.show(t)
    return 1 if report.failed else 0


def _console_err():
    return tables.console(stderr=True)


def _records(df) -> list[dict]:
    """DataFrame rows as JSON-ready dicts (timestamps as ISO text, arrays as lists, integers
    exact at any size)."""
    return json.loads(df.to_json(orient="records", date_format="iso"))


def _is_bytes(v) -> bool:
    return isinstance(v, (bytes, bytearray, memoryview))


def _blobs_as_text(df):
    """``df`` with every BLOB cell as its bytes in base64 (README, "What `mana sql` and
    `--where` may do"): JSON has no bytes, and pandas would write each as ``{}``."""
    cols = [df.iloc[:, i] for i in range(df.shape[1])]  # by position: `mana sql` names may repeat
    blobs = [i for i, col in enumerate(cols) if col.dtype == object and col.map(_is_bytes).any()]
    if not blobs:
        return df
    out = df.copy()
    for i in blobs:
        out.isetitem(i, cols[i].map(lambda v: base64.b64encode(v).decode("ascii") if _is_bytes(v) else v))
    return out


def _print_frame(df, fmt: str, columns: list[str] | None = None, drop: tuple[str, ...] = ()) -> None:
    """``df`` in ``fmt``; as a table, ``columns`` of it (all by default), ``drop`` the ones
    left out first on a narrow terminal. Columns named ``*_id`` and ``parents`` hold clip ids:
    never cut."""
    df = _blobs_as_text(df)  # one text for bytes in every format
    if fmt == "json":
        jsonout.emit(_records(df))
        return
    if fmt == "csv":
        out = df.copy()
        for c in out.columns:
            if out[c].dtype == object and out[c].map(_is_list).any():
                out[c] = out[c].map(_csv_list)
        out.to_csv(sys.stdout, index=False)
        return
    shown = df[columns] if columns else df
    names = [str(c) for c in shown.columns]
    t = tables.Table(*names, ids=[c for c in names if c.endswith("_id") or c == "parents"], drop=drop)
    for row in shown.itertuples(index=False):
        t.add_row(*[_cell(v) for v in row])
    tables.show(t)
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


# What `mana query` leaves out first on a narrow terminal: the clip's name, id and tags say
# what it is; the numbers are a `mana show` away.
_QUERY_DROP = ("foot_slide_after", "fps", "fit_residual", "recipe", "frames", "kind")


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
    if args.format == "ids":
        for cid in df["clip_id"]:
            print(cid)
    else:
        _print_frame(df, args.format, cols, _QUERY_DROP)
    # A tag or recipe no clip has is most likely a typo: say so on stderr (stdout stays the
    # answer: ids, valid JSON or CSV), and fail when it left the answer empty (README,
    # "Commands"), in every format: `--format ids | mana export -` must not export nothing quietly.
    hints = unknown_terms(cat.clips(), [*args.tag, *args.any_tag], args.recipe)
    for hint in hints:
        print(f"mana query: {hint}", file=sys.stderr)
    return 1 if hints and df.empty else 0


def _sql(args: argparse.Namespace) -> int:
    from catalog.query import sql

    _print_frame(sql(_open(args.catalog), args.statement), args.format)
    return 0


def _show(args: argparse.Namespace) -> int:
    cat = _open(args.catalog)
    row = cat.clip_row(args.clip)  # with the tags and recipes of all its derivations
    prov = cat.provenance(row["clip_id"])
    later = row.pop("derivations")
    out = {k: (v.isoformat() if hasattr(v, "isoformat") else v) for k, v in row.items()}
    if args.format == "json":
        jsonout.emit({**out, "provenance": prov, "derivations": later}, default=str)
        return 0
    # Each later derivation (a derivation record) in one line: recipe, key, run.
    for i, d in enumerate(later, 1):
        run = d["flow_run_name"] or d["flow_run_id"] or "-"
        out[f"derivation {i + 1}"] = f"recipe {d['recipe']}, key {d['derivation_key']}, run {run}, batch {d['batch']}"
    from catalog.tagedits import describe_edit

    for i, e in enumerate(out.pop("tag_history"), 1):
        out[f"tag edit {i}"] = describe_edit(e)
    out["suggested_tags"] = [f"{s['tag']} ({s['confidence']:.3f})" for s in out.get("suggested_tags") or []]
    if out.get("descriptor") is not None:  # 423 numbers: `--format json` has them all
        out["descriptor"] = f"{len(out['descriptor'])} values (`mana similar`; all in --format json)"
    title = f"{row['name']}  {row['clip_id']}" if row.get("name") else row["clip_id"]
    t = tables.Table("field", "value", title=title)
    for k, v in sorted(out.items(), key=lambda kv: kv[0] != "name"):  # the name first
        if v is not None and not (isinstance(v, list) and not v):  # nothing to say: no line
            t.add_row(k, _cell(v) if not isinstance(v, str) else v)
    tables.show(t)
    return 0


def _lineage(args: argparse.Namespace) -> int:
    from catalog.query import lineage
    from catalog.tagedits import describe_edit

    tree = lineage(_open(args.catalog), args.clip)
    if args.format == "json":
        jsonout.emit(tree)
        return 0
    from rich.text import Text

    edits = [f"tags edited: {describe_edit(e)}" for e in tree["tag_history"]]

    def label(n: dict) -> str:
        role = f"[{n['role']}{n.get('pair', '') if n['role'] != 'b' else ''}] " if n.get("role") else ""
        if n.get("missing"):
            return f"{role}{n['clip_id']} (missing)"
        what = f"recipe {n['recipe']}" if n["kind"] == "derived" else (n["source"] or "captured")
        if "weight" in n:  # an example pair's weight in its child's fit (the B''s provenance)
            what += f"  weight {n['weight']:.2f}"
        return f"{role}{n['name']}  {n['clip_id']}  {what}" if n.get("name") else f"{role}{n['clip_id']}  {what}"

    def also(d: dict) -> str:  # a derivation record: the same clip made again (catalog/README.md)
        run = f", run {d['flow_run_name'] or d['flow_run_id']}" if d["flow_run_id"] or d["flow_run_name"] else ""
        return f"also derived by recipe {d['recipe']} (derivation {d['derivation_key'][:12]}{run})"

    # Text, not markup: the roles "[b]", "[a0]" and names in brackets are no rich styles.
    if not tables.is_terminal(sys.stdout):
        # Plain: each parent two spaces deeper than its child, no tree guides.
        def lines(n: dict, depth: int = 0):
            yield "  " * depth + label(n)
            for p in n["parents"]:
                yield from lines(p, depth + 1)
            for d in n.get("also_derived", []):
                yield "  " * (depth + 1) + also(d)
                for p in d["parents"]:
                    yield from lines(p, depth + 2)

        for line in [*lines(tree), *edits]:
            print(tables.plain_text(line))
        return 0
    from rich.tree import Tree

    def grow(node: Tree, n: dict) -> None:
        for p in n["parents"]:
            grow(node.add(Text(label(p))), p)
        for d in n.get("also_derived", []):
            grow(node.add(Text(also(d))), d)

    root = Tree(Text(label(tree)))
    grow(root, tree)
    _console().print(root)
    for line in edits:
        _console().print(Text(line))
    return 0


def _stdin_ids() -> list[str]:
    """Clip ids from stdin, one per line; blank lines and a `clip_id` heading (the first line
    of `mana query --format csv | cut -d, -f1`) are skipped."""
    if tables.is_terminal(sys.stdin):
        raise UsageError("CLIP '-' reads clip ids from stdin, which is a terminal: pipe them in")
    ids = [line.strip() for line in sys.stdin]
    return [i for i in ids if i and i != "clip_id"]


def chosen_clips(cat, args: argparse.Namespace, allow_none: bool = False) -> list[str]:
    """The clips a command names: its CLIP arguments (`-` reads ids from stdin) or the clips its
    selection (``selection_options``) finds, never both. Neither is a usage error, or the empty
    list with ``allow_none``."""
    from catalog.query import query

    selection = args.tag or args.any_tag or args.kind or args.recipe or args.where
    if args.clips and selection:
        raise UsageError("give CLIP ids or a selection (--tag, --any-tag, --kind, --recipe, --where), not both")
    if selection:
        found = query(
            cat, tags_all=args.tag, tags_any=args.any_tag, kind=args.kind, recipe=args.recipe, where=args.where
        )
        if found.empty:
            raise UsageError("no clip matches the selection (see `mana query` with the same options)")
        return list(found["clip_id"])
    if not args.clips:
        if allow_none:
            return []
        raise UsageError("give CLIP ids, - to read them from stdin, or a selection such as --tag")
    clips = [c for arg in args.clips for c in (_stdin_ids() if arg == "-" else [arg])]
    if not clips:
        raise UsageError("no clip ids on stdin")
    return clips


def _export(args: argparse.Namespace) -> int:
    from catalog.export import export

    cat = _open(args.catalog)
    for path in export(cat, chosen_clips(cat, args), args.output):
        print(path)
    return 0


def _runs(args: argparse.Namespace) -> int:
    from catalog.fsck import run_alive
    from catalog.runs import all_runs

    runs, problems = all_runs(_open(args.catalog))
    # A record left "running" by a process that is gone: the run was killed.
    alive = [run_alive(r) if r.status == "running" else None for r in runs]
    for problem in problems:
        print(f"mana runs: {problem}", file=sys.stderr)
    fields = ("run_id", "run_name", "recipe", "status", "started_at", "finished_at", "targets", "computed")
    fields += ("cached", "skipped", "failed", "task_runner", "report")
    if args.format == "json":
        out = [{**{k: getattr(r, k) for k in fields}, "alive": a} for r, a in zip(runs, alive, strict=True)]
        jsonout.emit(out, default=str)
        return 1 if problems else 0
    t = tables.Table(
        "run", "recipe", "status", "started (UTC)", "finished", "computed", "done before", "failed", "report",
        ids=["run"], drop=["finished", "done before", "started (UTC)", "computed", "report"],
    )  # fmt: skip
    for r, a in zip(runs, alive, strict=True):
        t.add_row(
            r.run_id,
            r.recipe,
            "never finished" if a is False else r.status or "completed",
            _when(r.started_at),
            _when(r.finished_at),
            r.computed,
            r.skipped + r.cached,
            r.failed,
            r.report or "",
        )
    tables.show(t)
    print(f"{len(runs)} run(s)")
    return 1 if problems else 0


def _when(iso) -> str:
    """An ISO time of a run record as 'YYYY-MM-DD HH:MM:SS' (records are written in UTC)."""
    if not isinstance(iso, str):
        return ""
    return iso[:19].replace("T", " ")


def _fsck(args: argparse.Namespace) -> int:
    from catalog.fsck import fsck

    if args.sample is not None and not args.recompute:
        raise UsageError("--sample goes with --recompute")
    r = fsck(_open(args.catalog), repair=args.repair, recompute=args.recompute, sample=args.sample)
    if args.format == "json":
        keys = ("rows", "parts", "problems", "orphans", "notes", "removed", "repaired", "kept", "cannot_repair",
                "recomputed")
        jsonout.emit({k: getattr(r, k) for k in keys})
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
            ("repaired", r.repaired),
            ("kept", r.kept),
            ("cannot repair", r.cannot_repair),
        ):
            for line in lines:
                print(f"{kind}: {line}")
        if r.problems and not args.repair:
            print("fsck --repair removes only orphan and temporary files; it never deletes damaged committed data")
    return 0 if not r.problems and not r.orphans else 1
