"""`mana enrich | nightly | serve | demo`: the Prefect pipeline from the command line.

Runs report to the Prefect server the user's configuration names (PREFECT_API_URL, or the
active Prefect profile). With none, Prefect runs a temporary local API for the duration of the
command, with its state (PREFECT_HOME) inside the catalog: nothing needs a server to be set up,
nor the network.
"""

from __future__ import annotations

import argparse
import os
from contextlib import contextmanager
from functools import partial
from pathlib import Path

from flows.prefect_env import (
    check_answers,
    configured_api,
    free_port,
    local_timezone,
    start_server,
)
from flows.runners import RUNNERS

from . import jsonout
from .demo_command import demo
from .engine_options import add_engine_options, engine_config, engine_settings, engine_table, given
from .errors import UsageError
from .options import catalog_option, whole_number
from .run_output import print_recipe_line, print_summary, progress_display

ROOT = Path(__file__).resolve().parents[1]
# Bounds of the counts users give: more workers than this only thrashes one machine (a cluster
# is given with --address), and a batch is one task's work, about 2 s per target.
MAX_WORKERS = 256
MAX_BATCH = 10_000
# `mana serve`'s deployment: not prefect.yaml's `nightly`, which serve would pause when it stops.
SERVE_NAME = "mana-serve"


def _timezone(name: str) -> str:
    from zoneinfo import ZoneInfo

    try:
        ZoneInfo(name)
    except (ValueError, KeyError, OSError):  # ZoneInfoNotFoundError is a KeyError
        raise argparse.ArgumentTypeError(f"{name!r} is not an IANA time zone (e.g. Europe/Paris, UTC)") from None
    return name


def add_commands(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "enrich",
        help="run a recipe over a catalog (Prefect flow)",
        description="Derive B' for every target of a recipe that is not derived yet. Give a recipe file, "
        "or the ad-hoc form: --name, --a/--a-prime pairs, --target-tag, --set-tag.",
    )
    catalog_option(p)
    p.add_argument("--recipe", metavar="R.toml", type=Path)
    p.add_argument("--name", help="ad-hoc recipe name")
    p.add_argument("--a", action="append", default=[], metavar="CLIP", help="example A (repeat with --a-prime)")
    p.add_argument("--a-prime", action="append", default=[], metavar="CLIP", help="example A' paired with --a")
    p.add_argument("--target-tag", action="append", default=[], metavar="TAG", help="targets must have these")
    p.add_argument("--exclude-tag", action="append", default=[], metavar="TAG", help="targets must not have these")
    p.add_argument("--set-tag", action="append", default=[], metavar="KEY:VALUE", help="output tags")
    add_engine_options(p.add_argument_group("engine settings of the ad-hoc recipe (its [engine] table)"))
    _runner_args(p)
    p.add_argument(
        "--batch-size",
        type=whole_number(1, MAX_BATCH),
        metavar="N",
        help="targets per task (default: about 4 batches per worker, at most 50)",
    )
    p.add_argument("--dry-run", action="store_true", help="list what would be computed and what is done")
    p.add_argument("--format", choices=("table", "json"), default="table")
    p.add_argument("--verbose", action="store_true", help="show Prefect's logs")
    p.set_defaults(func=_enrich)

    p = sub.add_parser(
        "nightly", help="run every recipe in a folder", description="Run every *.toml recipe in a folder."
    )
    catalog_option(p)
    p.add_argument("--recipes", metavar="DIR", type=Path, required=True)
    _runner_args(p)
    p.add_argument("--format", choices=("table", "json"), default="table")
    p.add_argument("--verbose", action="store_true")
    p.set_defaults(func=_nightly)

    p = sub.add_parser(
        "serve",
        help="serve the nightly flow on a schedule (needs a Prefect server)",
        description="Serve the nightly flow as a Prefect deployment with a cron schedule. Uses the server at "
        "PREFECT_API_URL or in your Prefect profile, or starts `prefect server start` on 127.0.0.1 for you.",
    )
    catalog_option(p)
    p.add_argument("--recipes", metavar="DIR", type=Path, required=True)
    p.add_argument("--cron", default="0 2 * * *", help="schedule (default: 02:00 every night)")
    p.add_argument("--interval", type=float, metavar="SECONDS", help="run every N seconds instead of --cron")
    p.add_argument(
        "--name",
        default=SERVE_NAME,
        help=f"deployment name (default {SERVE_NAME}; prefect.yaml's is `nightly`: serve does not take it over)",
    )
    p.add_argument(
        "--timezone",
        type=_timezone,
        default=None,
        metavar="ZONE",
        help="IANA time zone of the schedule, e.g. Europe/Paris (default: this machine's)",
    )
    p.add_argument("--port", type=int, default=4200, help="port for the server mana starts (default 4200)")
    p.set_defaults(func=_serve)

    p = sub.add_parser(
        "demo",
        help="the whole job on data_samples/",
        description="Build a catalog from data_samples/, enrich it with a demo recipe, query and export the results.",
    )
    p.add_argument(
        "--catalog",
        "-c",
        metavar="CAT",
        type=Path,
        default=Path("out/demo/catalog"),
        help="where to make the demo's new catalog (default: out/demo/catalog; $MANA_CATALOG is not used)",
    )
    p.add_argument("--samples", type=Path, default=ROOT / "data_samples")
    p.add_argument("--recipe", type=Path, default=ROOT / "recipes" / "set-elderly.toml")
    p.add_argument("--export", type=Path, default=Path("out/demo/export"))
    p.set_defaults(func=demo)


def _runner_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--runner",
        choices=RUNNERS,
        default="local",
        help="task runner: local (threads for small jobs, processes for large ones), processes, threads, "
        "or dask (default: local)",
    )
    p.add_argument("--address", metavar="tcp://HOST:PORT", help="dask scheduler of an existing cluster")
    p.add_argument(
        "--retry-failed",
        action="store_true",
        help="recompute targets the engine failed on before with the same inputs (default: report them again)",
    )
    p.add_argument(
        "--workers",
        type=whole_number(1, MAX_WORKERS),
        default=os.cpu_count() or 2,
        metavar="N",
        help=f"local parallelism (1 to {MAX_WORKERS})",
    )


def _how(args: argparse.Namespace) -> dict:
    """How a run of the command runs (``flows.command.own_run``'s keywords)."""
    return {"runner": args.runner, "address": args.address, "workers": args.workers, "verbose": args.verbose}


@contextmanager
def _runner_errors():
    """A runner asked for with options it does not take is the user's error, said in one line."""
    from flows.runners import RunnerError

    try:
        yield
    except RunnerError as e:
        raise UsageError(str(e)) from None


def _adhoc_recipe(args: argparse.Namespace) -> dict:
    if not args.name:
        raise UsageError("give --recipe R.toml, or --name with --a/--a-prime/--target-tag for an ad-hoc recipe")
    if not args.a or len(args.a) != len(args.a_prime):
        raise UsageError("--a and --a-prime must be given the same number of times (one pair each)")
    recipe = {
        "name": args.name,
        "examples": {"pairs": [[a, ap] for a, ap in zip(args.a, args.a_prime, strict=True)]},
        "targets": {"tags": args.target_tag, "exclude": args.exclude_tag},
        "output": {"set_tags": args.set_tag},
    }
    engine_config(engine_settings(args))  # a value out of range is said with its option
    settings = engine_table(args)
    if settings:  # as a recipe file would give them
        recipe["engine"] = settings
    return recipe


def _recipe_of(args: argparse.Namespace) -> str | dict:
    """The recipe file, or the ad-hoc recipe of the options."""
    if args.recipe and given(args):
        raise UsageError("engine options are for the ad-hoc form: with --recipe, set them in its [engine] table")
    return str(args.recipe) if args.recipe else _adhoc_recipe(args)


def _enrich(args: argparse.Namespace) -> int:
    from flows.command import start_first

    if not args.dry_run:  # a catalog's first run: Prefect's API starts while this plans
        start_first(args.catalog, unplanned=True, **_how(args))
    from catalog import Catalog
    from catalog.enrich import prepare
    from catalog.recipe_parse import recipe_of
    from catalog.runs import RunSummary

    recipe = _recipe_of(args)
    # Planned here, once, before Prefect is set up: a broken recipe fails at once, `local` picks
    # its pool by the job's size, and a dry run or a run with nothing to compute is answered
    # from the plan without starting Prefect (on a catalog's first run, its keeper, started
    # first, is ended having written nothing) for a flow that would do nothing. The flow runs
    # this same plan.
    # The Catalog read to plan is not kept: it holds the index as read (descriptors included),
    # which the flow's own Catalog reads again as it commits; kept for the run, the two copies
    # grew the command's memory with the catalog's size (bench/RESULTS.md, "Enrich pipeline").
    the_plan = prepare(Catalog(args.catalog), recipe_of(recipe), args.retry_failed)
    if args.dry_run or not the_plan.todo:
        from flows.local_api import drop_local_api

        drop_local_api()
        summary = RunSummary.planned(the_plan, run_id=None)
        print_summary(summary, args.format, args.dry_run, the_plan.name_of)
        return 1 if summary.failed and not args.dry_run else 0
    from flows.command import run_enrich
    from flows.scheduler import add_progress_listener

    start_first(args.catalog, **_how(args))  # there is work: before this imports Prefect
    with _runner_errors():
        summary = run_enrich(
            args.catalog,
            recipe,
            the_plan,
            **_how(args),
            display=partial(progress_display, args.format == "table", add_progress_listener),
            batch_size=args.batch_size,
            retry_failed=args.retry_failed,
        )
    print_summary(summary, args.format)
    return 1 if summary.failed else 0


def _nightly(args: argparse.Namespace) -> int:
    from flows.command import run_nightly, start_first

    start_first(args.catalog, **_how(args))  # Prefect's API starts while the flow's modules load
    from flows.scheduler import add_progress_listener

    with _runner_errors():
        # Its state is Failed when a recipe failed: the summary is its data all the same.
        result = run_nightly(
            args.catalog,
            args.recipes,
            **_how(args),
            display=partial(progress_display, args.format == "table", add_progress_listener),
            retry_failed=args.retry_failed,
        )
    if args.format == "json":
        out = {k: v for k, v in result.items() if k != "pid"}
        jsonout.emit(out | {"recipes": [s.to_dict() for s in result["recipes"]]}, default=str)
    else:
        from catalog.runs import style_text, warnings_text

        for s in result["recipes"]:
            print_recipe_line(s)
        for b in result["broken"]:
            print(f"broken recipe {b['recipe']}: {b['reason']}")
        for b in result["stopped"]:
            print(f"stopped recipe {b['recipe']}: {b['reason']}")
        print(
            f"nightly: {result['computed']} computed, {result['failed']} failed, "
            f"{warnings_text(result['recipes'])}{style_text(result['recipes'])}, "
            f"{len(result['broken'])} broken recipe(s)"
            + (f", {len(result['stopped'])} stopped recipe(s)" if result["stopped"] else "")
        )
    return 1 if result["failed"] or result["broken"] or result["stopped"] else 0


def _serve(args: argparse.Namespace) -> int:
    from catalog import Catalog
    from catalog.lifeline import supervise
    from catalog.recipe_parse import load_recipe
    from catalog.runfolders import RunFolders

    Catalog(args.catalog).check_writable()
    supervise()  # the server, the deployment's flow runs and their workers end with this process
    recipes = sorted(args.recipes.glob("*.toml"))
    if not recipes:
        raise UsageError(f"{args.recipes}: no *.toml recipes")
    for r in recipes:
        load_recipe(r)
    server = None
    url, profile, _ = configured_api()
    if url:
        check_answers(url, profile)
    else:
        if not free_port(args.port):
            raise UsageError(f"port {args.port} is busy; set PREFECT_API_URL to that server or pick --port")
        home = RunFolders(Catalog(args.catalog).root).prefect_server_home
        print(f"starting prefect server on 127.0.0.1:{args.port} (state in {home})", flush=True)
        server = start_server(args.port, home)
        url = os.environ["PREFECT_API_URL"] = f"http://127.0.0.1:{args.port}/api"
        from prefect.context import refresh_global_settings_context

        refresh_global_settings_context()
    from prefect.schedules import Cron, Interval

    from flows.enrich import nightly
    from flows.names import name_scheduled_runs

    _refuse_a_deployment_of_a_pool(args.name)
    tz = args.timezone or local_timezone()
    schedule = Interval(args.interval, timezone=tz) if args.interval else Cron(args.cron, timezone=tz)
    what = f"every {args.interval:g} s" if args.interval else f"cron {args.cron!r}"
    print(
        f"serving deployment nightly/{args.name} ({what}, {tz}) at {url}"
        + (f" (profile {profile})" if server is None else ""),
        flush=True,
    )
    naming = name_scheduled_runs(args.name)
    try:
        # Stopping pauses this deployment's schedule (Prefect's pause_on_shutdown), and only this
        # one: runs nobody serves would pile up as Late.
        nightly.serve(
            name=args.name,
            parameters={"catalog": str(args.catalog.resolve()), "recipes": str(args.recipes.resolve())},
            schedules=[schedule],
            tags=["mana", "nightly", f"catalog:{args.catalog.resolve().name}"],
        )
    finally:
        naming.set()
        if server is not None:
            server.terminate()
            server.wait(timeout=30)
    return 0


def _refuse_a_deployment_of_a_pool(name: str) -> None:
    """A deployment of the same name made by `prefect deploy` (it has a work pool): serving it
    would take it over and pause its schedule on stop. One line, and nothing changed."""
    from prefect import get_client
    from prefect.exceptions import ObjectNotFound

    with get_client(sync_client=True) as client:
        try:
            d = client.read_deployment_by_name(f"nightly/{name}")
        except ObjectNotFound:
            return
    if d.work_pool_name:
        raise UsageError(
            f"deployment nightly/{name} exists on work pool {d.work_pool_name} (prefect deploy); "
            f"serving it would pause its schedule when serve stops: give serve another --name"
        )
