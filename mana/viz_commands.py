"""`mana preview | plot-dof | report-files | report | browse`: look at motions.

Imports of matplotlib and the engine are deferred to the command that runs, so `mana --help`
stays quick.
"""

from __future__ import annotations

import argparse
import functools
import sys
import time
from collections.abc import Callable
from pathlib import Path

from .engine_options import add_engine_options, engine_config, engine_settings
from .errors import UsageError
from .options import catalog_option, selection_options, whole_number

ROLES = ("A", "A'", "B", "B'")


def add_commands(sub: argparse._SubParsersAction) -> None:
    def catalog_arg(p: argparse.ArgumentParser) -> None:
        p.add_argument(
            "--catalog",
            "-c",
            metavar="CAT",
            type=Path,
            help="read clips from this catalog: CLIPs are clip ids (without it they are files; $MANA_CATALOG "
            "is not used here)",
        )

    p = sub.add_parser(
        "preview",
        help="stick-figure filmstrip (PNG) or animation (GIF) of clips side by side",
        description="Draw clips (usually A A' B B') from one fixed camera: a PNG with one row per clip and "
        "columns at matched moments of normalised time, or an animated GIF with the clips side by side.",
    )
    p.add_argument("clips", metavar="CLIP", nargs="+", help="BVH files, or clip ids with --catalog")
    p.add_argument("-o", "--output", metavar="OUT.png|OUT.gif", type=Path, required=True)
    catalog_arg(p)
    p.add_argument("--moments", type=int, default=6, metavar="N", help="PNG columns (default 6)")
    p.add_argument("--fps", type=float, default=30.0, help="GIF display rate (default 30)")
    p.set_defaults(func=_one_line(_preview))

    p = sub.add_parser(
        "plot-dof",
        help="one DOF's curves for A, A', B, B' and the fitted a(t), b(t) (the paper's Fig. 4)",
        description="Run the analogy A : A' :: B and plot one DOF: the curves of A, A', B and B' over "
        "normalised time, and a(t), b(t) below. B' is the computed one unless B_PRIME is given.",
    )
    p.add_argument("clips", metavar="CLIP", nargs="+", help="A A_PRIME B [B_PRIME]: BVH files or clip ids")
    p.add_argument(
        "--dof",
        required=True,
        metavar="NAME",
        help="a BVH channel (Hips.Xrotation: raw values, a(t), b(t) of the matching analogy DOF) "
        "or an analogy DOF (Spine.rx, root.height)",
    )
    p.add_argument("-o", "--output", metavar="OUT.png", type=Path, required=True)
    catalog_arg(p)
    _analogy_args(p)
    p.set_defaults(func=_one_line(_plot_dof))

    p = sub.add_parser(
        "report-files",
        help="analogise each B with (A, A') and write an HTML report (a folder that opens offline)",
        description="Make B' for every B from the example pair (A, A') and write a report folder, DIR/index.html "
        "and DIR/clips/, with the recipe, a sortable table of the targets, and a 3D player of B and B' "
        "(no network needed; each target's clips load when it is shown).",
    )
    p.add_argument("a", metavar="A.bvh", type=Path)
    p.add_argument("a_prime", metavar="A_PRIME.bvh", type=Path)
    p.add_argument("targets", metavar="B.bvh", type=Path, nargs="+")
    p.add_argument("-o", "--output", metavar="REPORT_DIR", type=Path, required=True,
                   help="the report's folder (its page: REPORT_DIR/index.html)")
    p.add_argument("--title", help="page title (default: A : A')")
    _analogy_args(p)
    p.set_defaults(func=_one_line(_report_files))

    p = sub.add_parser(
        "report",
        help="the HTML report of an enrich run",
        description="Write the HTML report of an enrich run from its record in CAT/runs/, as a folder "
        "(DIR/index.html and DIR/clips/; enrich writes it to CAT/reports/ by itself; this makes it again, "
        "anywhere).",
    )
    catalog_option(p)
    p.add_argument("--run", metavar="RUN_ID", default="latest", help="a run id or unique prefix (default: latest)")
    p.add_argument("-o", "--output", metavar="REPORT_DIR", type=Path, required=True,
                   help="the report's folder (its page: REPORT_DIR/index.html)")
    p.set_defaults(func=_run_report)

    p = sub.add_parser(
        "browse",
        help="a folder to browse the catalog, or a selection, in a web browser (offline)",
        description="Write DIR/index.html and DIR/clips/: every clip of the catalog, or of a selection as for "
        "`mana query`, with its tags and index columns, filters by tag and by column range, a 3D player "
        "(each clip's positions load when its row is opened), lineage and similar clips. Opens from file://.",
    )
    catalog_option(p)
    selection_options(p)
    p.add_argument("-o", "--output", metavar="DIR", type=Path, required=True)
    p.add_argument("--title", help="page title (default: mana browse — CAT's folder name)")
    p.add_argument(
        "--similar",
        type=whole_number(0, 100),
        default=5,
        metavar="K",
        help="nearest clips listed per clip, when the catalog can find them (default 5; 0: none)",
    )
    p.add_argument("--clips-per-file", type=whole_number(1, 10_000), default=20, metavar="N",
                   help="clips per data file in DIR/clips/ (default 20)")  # fmt: skip
    p.set_defaults(func=_browse)


# Figures show the paper's analogy: the examples' path transferred and B retimed (§3.6).
_FIGURE_DEFAULTS = {"root": "transfer", "retime": True}


def _analogy_args(p: argparse.ArgumentParser) -> None:
    add_engine_options(p, defaults=_FIGURE_DEFAULTS, brief="as for `mana analogize`")


def _config(args: argparse.Namespace):
    return engine_config(engine_settings(args))


def _one_line(func: Callable[[argparse.Namespace], int]) -> Callable[[argparse.Namespace], int]:
    """Report a VizError as one line and exit status 1, like the CLI's other user errors."""

    @functools.wraps(func)
    def run(args: argparse.Namespace) -> int:
        from viz.preview import VizError

        try:
            return func(args)
        except VizError as e:
            print(f"mana {args.command}: error: {e}", file=sys.stderr)
            return 1

    return run


def _load(refs: list[str] | list[Path], catalog: Path | None) -> list:
    """Motions from BVH paths, or from clip ids (or unique prefixes) in a catalog."""
    from viz.preview import VizError

    if catalog is not None:
        from catalog import Catalog

        if not catalog.is_dir():
            raise VizError(f"{catalog}: no such catalog")
        cat = Catalog(catalog)
        return [cat.read_motion(str(r)) for r in refs]
    from engine.bvh import read_bvh

    out = []
    for r in refs:
        path = Path(r)
        if not path.exists():  # a FIFO or a device exists, and read_bvh says what it is
            raise VizError(f"{path}: no such file")
        out.append(read_bvh(path))
    return out


def _preview(args: argparse.Namespace) -> int:
    from catalog.files import check_output
    from viz.preview import VizError, preview

    check_output(args.output)
    if args.moments < 1:
        raise VizError("--moments must be at least 1")
    if not 0 < args.fps < float("inf"):  # also refuses nan
        raise VizError("--fps must be positive")
    motions = _load(args.clips, args.catalog)
    roles = ROLES if len(motions) == 4 else [f"#{i + 1}" for i in range(len(motions))]
    names = [m.name.removesuffix(".bvh") for m in motions]
    labels = [f"{role}: {n}" if n else role for role, n in zip(roles, names, strict=True)]
    if args.output.suffix.lower() == ".png":
        # Row labels sit in a narrow column: the role on its own line reads better there.
        labels = [lab.replace(": ", "\n", 1) for lab in labels]
    layout = preview(motions, labels, args.output, moments=args.moments, fps=args.fps)
    w, h = layout.size
    what = f"{layout.n_images} images" if layout.n_images > 1 else f"{len(motions)} rows × {args.moments} moments"
    print(f"preview: {args.output}  ({w}×{h} px, {what})")
    return 0


def _plot_dof(args: argparse.Namespace) -> int:
    from catalog.files import check_output
    from engine.analogy import analogize
    from viz.curves import CurveInputs, VizError, plot_dof

    if len(args.clips) not in (3, 4):
        raise VizError(f"need A A_PRIME B [B_PRIME], got {len(args.clips)} clip(s)")
    check_output(args.output)
    motions = _load(args.clips, args.catalog)
    a, ap, b = motions[:3]
    result = analogize(a, ap, b, _config(args))
    inputs = CurveInputs(a, ap, b, result=result, b_prime=motions[3] if len(motions) == 4 else None)
    plot = plot_dof(inputs, args.dof, args.output)
    shown = f"channel {plot.channel}, a(t), b(t) of DOF {plot.dof}" if plot.channel else f"DOF {plot.dof}"
    print(f"plot-dof: {args.output}  ({shown})")
    return 0


def _report_files(args: argparse.Namespace) -> int:
    from engine.analogy import analogize
    from engine.errors import EngineError
    from engine.params import values
    from viz.report import check_report_output, write_report

    check_report_output(args.output)
    a, ap = _load([args.a, args.a_prime], None)
    bs = _load(args.targets, None)
    config = _config(args)
    targets = []
    for path, b in zip(args.targets, bs, strict=True):
        t0 = time.perf_counter()
        row: dict = {"target": path.stem, "B' id": f"{path.stem}'", "status": "ok", "B frames": b.n_frames}
        try:
            result = analogize(a, ap, b, config)
        except EngineError as e:  # this target cannot be analogised: listed as failed, the rest go on
            row.update(status=f"failed: {str(e).splitlines()[0]}", frames=None, fit_residual=None, length_ratio=None)
            row.update(b=b, b_prime=None)
        else:
            d = result.diagnostics
            row.update(frames=result.motion.n_frames, fit_residual=d.fit_residual, length_ratio=d.length_ratio)
            row.update(foot_slide_after=d.foot_slide_after, cleanup_max_joint_change=d.cleanup_max_joint_change)
            row.update(verdict=d.verdict)
            row.update(b=b, b_prime=result.motion)
        row["ms"] = round((time.perf_counter() - t0) * 1e3, 1)
        targets.append(row)
    recipe = {"a": str(args.a), "a_prime": str(args.a_prime), **values(config)}
    title = args.title or f"{args.a.stem} : {args.a_prime.stem}"
    page = write_report(args.output, title, recipe, [(args.a.stem, args.a_prime.stem)], targets,
                        example_clips=[(a, ap)])  # fmt: skip
    failed = sum(1 for t in targets if t["status"] != "ok")
    print(f"report: {page}  ({len(targets)} target(s), {failed} failed)")
    return 0


def _run_report(args: argparse.Namespace) -> int:
    from catalog import Catalog
    from catalog.runs import find_run
    from viz.report import check_report_output
    from viz.runs import write_run_report

    check_report_output(args.output)
    cat = Catalog(args.catalog)
    path = write_run_report(cat, find_run(cat, args.run), args.output)
    print(path)
    return 0


def _browse(args: argparse.Namespace) -> int:
    import pyarrow as pa
    import pyarrow.compute as pc

    from catalog import Catalog
    from catalog.files import check_output
    from catalog.query import query
    from viz.browse import MAX_SIMILAR, catalog_neighbours, write_browse

    check_output(args.output, folder=True)
    cat = Catalog(args.catalog)
    table = cat.clips()
    if args.tag or args.any_tag or args.kind or args.recipe or args.where:
        found = query(cat, tags_all=args.tag, tags_any=args.any_tag, kind=args.kind, recipe=args.recipe,
                      where=args.where)  # fmt: skip
        wanted = pa.array([str(c) for c in found["clip_id"]], pa.string())
        table = table.filter(pc.is_in(table.column("clip_id"), value_set=wanted))  # in the index's order
        if table.num_rows == 0:
            raise UsageError("no clip matches the selection (see `mana query` with the same options)")
    ids = [str(c) for c in table.column("clip_id").to_pylist()]
    similar = catalog_neighbours(cat, ids, args.similar) if args.similar else None
    if args.similar and similar is None:
        print(f"mana browse: {len(ids)} clips, more than {MAX_SIMILAR}: no similar links "
              "(browse a selection, or use `mana similar`)", file=sys.stderr)  # fmt: skip
    title = args.title or f"mana browse — {Path(cat.root).resolve().name}"
    done = write_browse(args.output, table, cat.read_motions, similar=similar, title=title,
                        clips_per_file=args.clips_per_file)  # fmt: skip
    print(f"browse: {done.index}  ({done.clips} clips, {done.with_positions} with positions, "
          f"{done.files} clip files)")  # fmt: skip
    return 0
