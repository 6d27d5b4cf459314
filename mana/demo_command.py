"""`mana demo`: the whole job on data_samples/, into a new catalog of its own."""

from __future__ import annotations

import argparse
import os
import shutil
from functools import partial
from pathlib import Path

from .errors import UsageError
from .run_output import print_summary, progress_display

# The demo marks the catalog it makes, and replaces only a folder with this mark (or an empty
# one): never what mana did not create (README, after "What `mana sql` and `--where` may do").
DEMO_MARK = ".mana-demo"
DEMO_MARK_TEXT = "made by `mana demo`: the next `mana demo --catalog` here replaces this folder\n"


def replace_demo_catalog(path: Path) -> None:
    """Make ``path`` an empty folder for a new demo catalog: create it, or empty it if it is
    empty already or a catalog an earlier demo made; refuse anything else (a UsageError,
    nothing deleted). The mark goes last, so a demo killed while deleting is still replaced."""
    mark = path / DEMO_MARK
    if path.is_symlink() or (path.exists() and not path.is_dir()):
        raise UsageError(f"{path}: not a folder; give --catalog a new or empty folder")
    if path.is_dir() and any(path.iterdir()):
        try:
            marked = mark.is_file() and not mark.is_symlink() and mark.read_text() == DEMO_MARK_TEXT
        except (OSError, UnicodeDecodeError):
            marked = False
        if not marked:
            raise UsageError(
                f"{path}: exists, is not empty and is not a catalog `mana demo` made; "
                "nothing deleted (give --catalog a new or empty folder)"
            )
        for child in path.iterdir():
            if child.name == DEMO_MARK:
                continue
            if child.is_dir() and not child.is_symlink():
                shutil.rmtree(child)
            else:
                child.unlink()
        mark.unlink()
    path.mkdir(parents=True, exist_ok=True)


def demo(args: argparse.Namespace) -> int:
    from catalog import Catalog
    from catalog.files import check_output

    check_output(args.export, folder=True)  # before anything is replaced
    replace_demo_catalog(args.catalog)
    # The catalog first: Prefect makes its home (CAT/.prefect) when it is set up (by the run,
    # below), and a folder holding that is no longer empty to `Catalog.create`.
    cat = Catalog.create(args.catalog)
    check_output(args.export, folder=True)  # again: the new catalog may hold it
    (args.catalog / DEMO_MARK).write_text(DEMO_MARK_TEXT)
    from catalog.enrich import prepare
    from catalog.export import export
    from catalog.ingest import ingest
    from catalog.query import query
    from catalog.recipe_parse import load_recipe

    report = ingest(cat, [args.samples])
    print(f"ingested {len(report.added)} clips from {args.samples} into {args.catalog}")
    recipe = load_recipe(args.recipe)
    workers = os.cpu_count() or 2
    the_plan = prepare(cat, recipe)
    from flows.command import run_enrich
    from flows.scheduler import add_progress_listener

    display = partial(progress_display, True, add_progress_listener)
    summary = run_enrich(args.catalog, str(args.recipe), the_plan, workers=workers, display=display)
    print_summary(summary, "table")
    tags = " ".join(f"--tag {t}" for t in recipe.set_tags)
    print(f"\nfind the results:  mana query --catalog {args.catalog} --kind derived --recipe {recipe.name} {tags}")
    derived = query(cat, kind="derived", recipe=recipe.name)
    for path in export(cat, list(derived["clip_id"][:3]), args.export):
        print(f"exported {path}")
    if summary.report:
        print(f"report (open in a browser): {summary.report}")
    if len(derived):
        from viz.preview import preview

        first = derived.iloc[0]
        # The example pair that counted most for it (its provenance ranks them), else the first.
        pairs = (cat.provenance(first["clip_id"]) or {}).get("example_pairs") or [{"pair": 0}]
        roles = {p["role"]: p["clip_id"] for p in first["parents"] if p["role"] == "b" or p["pair"] == pairs[0]["pair"]}
        clips = [cat.read_motion(c) for c in (roles["a"], roles["a_prime"], roles["b"], first["clip_id"])]
        png = args.export / "preview.png"  # in the folder the user named, next to the exports
        preview(clips, ["A", "A'", "B", "B'"], png)
        print(f"preview (A, A', B, B'): {png}")
    return 1 if summary.failed else 0
