"""`mana enrich | nightly | serve | demo`: the Prefect pipeline from the command line.

Runs report to the Prefect server the user's configuration names (PREFECT_API_URL, or the
active Prefect profile). With none, Prefect runs a temporary local API for the duration of the
command, with its state (PREFECT_HOME) inside the catalog: nothing needs a server to be set up,
nor the network.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import socket
import subprocess
import sys
import time
from contextlib import nullcontext
from pathlib import Path

from flows.local_api import room_for_prefect, start_local_api, use_local_api
from flows.runners import RUNNERS, task_runner

from . import jsonout, tables
from .engine_options import add_engine_options, engine_config, engine_settings, engine_table, given
from .errors import UsageError
from .options import catalog_option, whole_number
from .progress import LogLines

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


def prefect_environment(catalog: Path, verbose: bool = False) -> dict:
    """Choose the Prefect API a run reports to, and say which on stderr; must be called
    before anything else of Prefect is imported.

    The user's own Prefect configuration first, as Prefect resolves it (PREFECT_API_URL in the
    environment, or in the active profile of PREFECT_HOME/profiles.toml, ``prefect config
    set``): the run goes to that server, with its logs. Only when none names an API, the
    temporary local API, with its state (PREFECT_HOME) in the catalog and quiet unless
    ``verbose``. Returns what was chosen: {"api": URL or "temporary", "profile", "home"}
    (the run record keeps it)."""
    from catalog import Catalog
    from catalog.runfolders import RunFolders

    url, profile, prefect_home = configured_api()
    if url:
        _check_answers(url, profile)
        used = {"api": url, "profile": profile, "home": prefect_home}
        env = {} if verbose else {"PREFECT_LOGGING_HANDLERS_CONSOLE_LEVEL": "WARNING"}
        print(f"prefect: server {url} (profile {profile})", file=sys.stderr, flush=True)
    else:
        home = os.environ.get("PREFECT_HOME") or str(RunFolders(Catalog(catalog).root).prefect_home)
        room_for_prefect(Path(home))  # a full disk is said now, not at the API's start-up timeout
        used = {"api": "temporary", "profile": None, "home": home}
        env = {
            "PREFECT_HOME": home,
            "PREFECT_LOGGING_LEVEL": "INFO" if verbose else "WARNING",
            "PREFECT_LOGGING_TO_API_ENABLED": "false" if not verbose else "true",
            # The temporary API's first start creates and migrates CAT/.prefect/prefect.db: ~10 s
            # on 2 idle cores, past Prefect's default limit of 20 s on a busy machine.
            "PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS": "120",
        }
        print(f"prefect: temporary local API (state in {home})", file=sys.stderr, flush=True)
    env["PREFECT_LOGGING_SERVER_LEVEL"] = "CRITICAL"
    for k, v in env.items():
        os.environ.setdefault(k, v)
    # The flow's run record says which API it reported to (flows/enrich.py).
    os.environ["MANA_PREFECT_USED"] = json.dumps(used)
    from prefect.context import refresh_global_settings_context

    refresh_global_settings_context()  # Prefect read its settings on import: read them again
    return used


def _check_answers(url: str, profile: str | None) -> None:
    """A UsageError naming the server if nothing answers at ``url`` (any HTTP answer counts:
    a server that wants a key still answers), rather than Prefect's traceback minutes later."""
    import urllib.error
    import urllib.request

    try:
        urllib.request.urlopen(url.rstrip("/") + "/health", timeout=10).close()
    except urllib.error.HTTPError:
        return
    except (OSError, ValueError) as e:
        why = getattr(e, "reason", None) or e
        raise UsageError(
            f"prefect: server {url} (profile {profile}) does not answer ({why}); start it, or unset "
            "PREFECT_API_URL (`prefect config unset PREFECT_API_URL`) for mana's own"
        ) from None


def configured_api() -> tuple[str | None, str | None, str]:
    """The API URL the user's Prefect configuration names, as Prefect itself resolves it (the
    environment, the active profile, prefect.toml): (URL or None, profile name, PREFECT_HOME)."""
    os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
    home_before = Path(os.environ.get("PREFECT_HOME") or Path.home() / ".prefect")
    made_home = not home_before.exists()
    from prefect.context import SettingsContext
    from prefect.settings import get_current_settings

    settings = get_current_settings()
    if not settings.api.url and made_home and home_before.is_dir() and not any(home_before.iterdir()):
        # Importing Prefect made its default home, empty; mana keeps its own Prefect state elsewhere.
        home_before.rmdir()
    return settings.api.url, SettingsContext.get().profile.name, str(settings.home)


def local_timezone() -> str:
    """This machine's time zone as an IANA name (for schedules): TZ, else the /etc/localtime
    link, else /etc/timezone; "UTC" if none names a zone Python knows."""
    from zoneinfo import ZoneInfo

    candidates = [os.environ.get("TZ", "").lstrip(":")]
    try:
        link = os.readlink("/etc/localtime")
        candidates.append(link.split("zoneinfo/", 1)[1] if "zoneinfo/" in link else "")
    except OSError:
        pass
    try:
        candidates.append(Path("/etc/timezone").read_text().strip())
    except (OSError, UnicodeDecodeError):
        pass
    for name in candidates:
        if name and not name.startswith("/"):
            try:
                ZoneInfo(name)
                return name
            except (ValueError, KeyError, OSError):  # ZoneInfoNotFoundError is a KeyError
                continue
    return "UTC"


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
    p.set_defaults(func=_demo)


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


def _runner(args: argparse.Namespace, todo: int | None = None, check_only: bool = False):
    from flows.runners import RunnerError, check_runner

    try:
        if check_only:
            return check_runner(args.runner, args.address)
        return task_runner(args.runner, args.address, args.workers, todo)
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


def _silence_shutdown_noise() -> None:
    import logging

    for name in ("sqlalchemy", "sqlalchemy.pool", "prefect.server", "asyncio"):
        logging.getLogger(name).setLevel(logging.CRITICAL)
    logging.getLogger("prefect.flow_runs").addFilter(_skip_catalog_errors)
    logging.getLogger("prefect.flow_runs").addFilter(_skip_interrupt_crash)


def _skip_catalog_errors(record) -> bool:
    """Log filter: leave out Prefect's report (with traceback) of a flow that failed on a catalog
    error (the catalog stayed locked, say) or a full disk: that is the user's to read, and
    `mana` prints it as one line."""
    from catalog import CatalogError
    from catalog.space import no_space

    e = record.exc_info[1] if record.exc_info else None
    return not (isinstance(e, CatalogError) or no_space(e) is not None)


def _skip_interrupt_crash(record) -> bool:
    """Log filter: leave out Prefect's "Crash detected! Execution was aborted by an interrupt
    signal." of a run stopped by Ctrl-C: `mana` says that it was interrupted, in one line (the
    run's state on the server is Crashed all the same)."""
    return not (str(record.msg).startswith("Crash detected!") and "interrupt" in record.getMessage())


def _prefect_label() -> str:
    """What a run waits for before its first batch: Prefect's temporary API starting, or the
    configured server."""
    from prefect.settings import get_current_settings

    url = get_current_settings().api.url
    return f"connecting to Prefect at {url}…" if url else "starting Prefect (temporary local API)…"


def progress_display(show: bool, add_listener):
    """The progress of enrich runs on stderr. On a terminal, a bar whose label says what it
    waits for: Prefect starting, then ``enrich RECIPE done/total``. Off a terminal (a log),
    plain lines: the wait, then each recipe's start, every tenth or 30 s, and end (``LogLines``).
    ``add_listener`` registers the flow's progress callback ``(done, total, recipe)``."""
    if not show:
        return nullcontext()
    if not tables.is_terminal(sys.stderr):
        # Off a terminal, `prefect_environment`'s line has said which API the run waits for.
        add_listener(LogLines())
        return nullcontext()
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    bar = Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=tables.console(stderr=True),
        transient=True,
    )
    task = bar.add_task(_prefect_label(), total=None)
    add_listener(lambda done, total, name: bar.update(task, completed=done, total=total, description=f"enrich {name}"))
    return bar


def _enrich(args: argparse.Namespace) -> int:
    from catalog import Catalog
    from catalog.enrich import prepare
    from catalog.lifeline import supervise
    from catalog.recipes import recipe_of
    from catalog.runs import RunSummary

    recipe = _recipe_of(args)
    # Planned here, once, before Prefect starts: a broken recipe fails at once, `local` picks
    # its pool by the job's size, and a dry run or a run with nothing to compute is answered
    # from the plan without starting Prefect's temporary API (~7 s here, ~16 s on a new
    # catalog) for a flow that would do nothing. The flow runs this same plan.
    the_recipe = recipe_of(recipe)
    cat = Catalog(args.catalog)
    the_plan = prepare(cat, the_recipe, args.retry_failed)
    if args.dry_run or not the_plan.todo:
        summary = RunSummary.planned(the_plan, run_id=None)
        _print_summary(summary, args.format, args.dry_run, the_plan.name_of)
        return 1 if summary.failed and not args.dry_run else 0
    cat.check_writable()  # before anything imports Prefect, which may make its home in the catalog
    _runner(args, check_only=True)  # a runner that cannot be made is said before Prefect is set up
    prefect_environment(args.catalog, args.verbose)
    supervise()  # before anything starts a process: all of them end with this one
    start_local_api(args.address)  # it starts while the flow's modules load
    runner = _runner(args, len(the_plan.todo))
    _silence_shutdown_noise()
    from flows.enrich import add_progress_listener, run_enrich

    with progress_display(args.format == "table", add_progress_listener):
        summary = run_enrich(
            args.catalog,
            recipe,
            runner,
            the_plan,
            batch_size=args.batch_size,
            workers=args.workers,
            retry_failed=args.retry_failed,
        )
    _print_summary(summary, args.format)
    return 1 if summary.failed else 0


def _print_summary(summary, fmt: str, dry_run: bool = False, name_of=None) -> None:
    """A ``catalog.runs.RunSummary`` as ``mana enrich`` prints it: a table of targets and the
    counts, or with ``fmt="json"`` the counts, failures and new clips. ``name_of``: a target's
    readable name (``catalog.enrich.Plan.name_of``) for the targets a dry run would compute."""
    from catalog.runs import style_text, warnings_text

    from .set_output import set_json, set_lines

    already = summary.skipped + summary.cached
    if fmt == "json":
        out = {
            "recipe": summary.recipe,
            "run_id": summary.run_id,
            "computed": summary.computed,
            "skipped": already,
            "failed": summary.failed,
            "failures": summary.failures,
            "clips": summary.clips,
            "cached": summary.cached,
            "already_derived": summary.skipped,
            "task_runner": summary.task_runner,
            "excluded_pairs": summary.to_dict()["excluded_pairs"],
            "prefect": summary.prefect,
            "report": summary.report,
        }
        if dry_run:
            out["would_compute"] = summary.would_compute
        jsonout.emit(out | set_json(summary))
        return
    con = tables.console()
    if dry_run:
        con.print(
            f"recipe {summary.recipe}: {len(summary.would_compute)} to compute, "
            f"{summary.skipped} already derived, {len(summary.failures)} failed before, "
            f"{summary.with_counterpart} with a captured counterpart; {len(summary.examples)} example pair(s)"
        )
        for t in summary.would_compute:
            con.print(f"  would compute {_named(t, name_of(t) if name_of else None)}")
        for line in set_lines(summary, dry_run=True):
            con.print(line)
        return
    t = tables.Table(
        "target", "clip", "B'", "status", "fit residual", "length ratio", "foot slide", "verdict",
        title=f"recipe {summary.recipe}", ids=["clip", "B'"], drop=["foot slide", "length ratio", "fit residual"],
    )  # fmt: skip

    def num(v):
        return "" if v is None else f"{v:.3g}"

    for r in summary.rows:
        t.add_row(
            r.name or r.target, r.target, r.b_prime or "", r.status, num(r.fit_residual), num(r.length_ratio),
            num(r.foot_slide_after), r.verdict or "",
        )  # fmt: skip
    tables.show(t)
    con.print(
        f"computed {summary.computed}, already done {already} "
        f"({summary.skipped} derived before, {summary.cached} from cache), failed {summary.failed}, "
        + warnings_text([summary])
        + style_text([summary])
        + (f" · ran on {summary.task_runner}" if summary.computed or summary.cached else "")
    )
    names = {r.target: r.name for r in summary.rows}
    for f in summary.failures:
        con.print(
            f"  failed {_named(f['target'], names.get(f['target']))}: {f['reason']}"
            + (" (failed before; --retry-failed)" if f.get("known") else "")
        )
    for e in summary.excluded_pairs:
        con.print(f"  example pair {e.pair} ({e.a}, {e.a_prime}) left out for {e.targets} target(s): {e.verdict}")
    for line in set_lines(summary):
        con.print(line)
    if summary.clips:
        con.print("new clips: " + " ".join(summary.clips))
    if summary.report:  # last: where to look next
        con.print(f"report: {summary.report}")


def _named(clip: str, name: str | None) -> str:
    """A target as a curator reads it: the name it was ingested under, with its clip id."""
    return f"{name} ({clip})" if name and name != clip else clip


# What a nightly run lists target by target: what changed, failed or was left out; the targets
# already derived before are only counted (most of them, most nights), and so are those with a
# captured counterpart (the same every night: `mana enrich --dry-run` names them).
_QUIET_STATUSES = {"already derived", "captured counterpart"}


def _print_recipe_line(summary) -> None:
    """One recipe (a ``catalog.runs.RunSummary``) of a nightly run: a line of counts, then one
    line per target that changed or failed."""
    from catalog.runs import style_text, warnings_text

    counts = (
        f"recipe {summary.recipe}: {summary.computed} computed, {summary.cached} from cache, "
        f"{summary.skipped} already derived, {summary.failed} failed, {warnings_text([summary])}"
        f"{style_text([summary])}"
        + (f", {summary.with_counterpart} with a captured counterpart" if summary.with_counterpart else "")
    )
    print(counts + (f" · report {summary.report}" if summary.report else ""))
    for r in summary.rows:
        if r.status in _QUIET_STATUSES:
            continue
        line = f"  {r.status} {_named(r.target, r.name)}"
        if r.b_prime:
            line += f" -> {r.b_prime}"
        if r.reason:
            line += f": {r.reason}"
        print(line)


def _nightly(args: argparse.Namespace) -> int:
    from catalog import Catalog
    from catalog.lifeline import supervise

    Catalog(args.catalog).check_writable()
    _runner(args, check_only=True)
    prefect_environment(args.catalog, args.verbose)
    supervise()
    start_local_api(args.address)  # it starts while the flow's modules load
    from prefect import tags

    from flows.enrich import add_progress_listener, nightly, summary_of

    _silence_shutdown_noise()
    runner = _runner(args)
    with (
        progress_display(args.format == "table", add_progress_listener),  # its label: before the API starts
        tags(f"catalog:{args.catalog.resolve().name}", "nightly"),
    ):
        use_local_api(runner)
        # Its state is Failed when a recipe failed: the summary is its data all the same.
        params = {"workers": args.workers, "retry_failed": args.retry_failed, "return_state": True}
        state = nightly.with_options(task_runner=runner)(str(args.catalog), str(args.recipes), **params)
        result = summary_of(state)
    if args.format == "json":
        out = {k: v for k, v in result.items() if k != "pid"}
        jsonout.emit(out | {"recipes": [s.to_dict() for s in result["recipes"]]}, default=str)
    else:
        from catalog.runs import style_text, warnings_text

        for s in result["recipes"]:
            _print_recipe_line(s)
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


def _free_port(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) != 0


def start_server(port: int, home: Path) -> subprocess.Popen:
    """`prefect server start` on 127.0.0.1:port, waiting until its API answers. The server
    (and what it starts) ends with this process, however this process ends."""
    import urllib.request

    from catalog.lifeline import supervise

    supervise()
    env = {**os.environ, "PREFECT_HOME": str(home), "PREFECT_SERVER_ANALYTICS_ENABLED": "false"}
    prefect = shutil.which("prefect", path=str(Path(sys.executable).parent)) or "prefect"
    proc = subprocess.Popen(
        [prefect, "server", "start", "--host", "127.0.0.1", "--port", str(port)],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    url = f"http://127.0.0.1:{port}/api/health"
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"prefect server exited with status {proc.returncode}")
        try:
            with urllib.request.urlopen(url, timeout=2) as r:
                if r.status == 200:
                    return proc
        except OSError:
            time.sleep(0.5)
    proc.kill()
    raise RuntimeError(f"prefect server did not answer on port {port} within 90 s")


def _serve(args: argparse.Namespace) -> int:
    from catalog import Catalog
    from catalog.lifeline import supervise
    from catalog.recipes import load_recipe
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
        _check_answers(url, profile)
    else:
        if not _free_port(args.port):
            raise UsageError(f"port {args.port} is busy; set PREFECT_API_URL to that server or pick --port")
        home = RunFolders(Catalog(args.catalog).root).prefect_server_home
        print(f"starting prefect server on 127.0.0.1:{args.port} (state in {home})", flush=True)
        server = start_server(args.port, home)
        url = os.environ["PREFECT_API_URL"] = f"http://127.0.0.1:{args.port}/api"
        from prefect.context import refresh_global_settings_context

        refresh_global_settings_context()
    from prefect.schedules import Cron, Interval

    from flows.enrich import name_scheduled_runs, nightly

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


# The demo marks the catalog it makes, and replaces only a folder with this mark (or an empty
# one): never what mana did not create (README, after "What `mana sql` and `--where` may do").
DEMO_MARK = ".mana-demo"
_DEMO_MARK_TEXT = "made by `mana demo`: the next `mana demo --catalog` here replaces this folder\n"


def replace_demo_catalog(path: Path) -> None:
    """Make ``path`` an empty folder for a new demo catalog: create it, or empty it if it is
    empty already or a catalog an earlier demo made; refuse anything else (a UsageError,
    nothing deleted). The mark goes last, so a demo killed while deleting is still replaced."""
    mark = path / DEMO_MARK
    if path.is_symlink() or (path.exists() and not path.is_dir()):
        raise UsageError(f"{path}: not a folder; give --catalog a new or empty folder")
    if path.is_dir() and any(path.iterdir()):
        try:
            marked = mark.is_file() and not mark.is_symlink() and mark.read_text() == _DEMO_MARK_TEXT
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


def _demo(args: argparse.Namespace) -> int:
    from catalog import Catalog
    from catalog.files import check_output

    check_output(args.export, folder=True)  # before anything is replaced
    replace_demo_catalog(args.catalog)
    # The catalog first: Prefect makes its home (CAT/.prefect) when it is set up, and a folder
    # holding that is no longer empty to `Catalog.create`.
    cat = Catalog.create(args.catalog)
    check_output(args.export, folder=True)  # again: the new catalog may hold it
    (args.catalog / DEMO_MARK).write_text(_DEMO_MARK_TEXT)
    prefect_environment(args.catalog)
    from catalog.enrich import prepare
    from catalog.export import export
    from catalog.ingest import ingest
    from catalog.query import query
    from catalog.recipes import load_recipe

    report = ingest(cat, [args.samples])
    print(f"ingested {len(report.added)} clips from {args.samples} into {args.catalog}")
    recipe = load_recipe(args.recipe)
    _silence_shutdown_noise()
    workers = os.cpu_count() or 2
    the_plan = prepare(cat, recipe)
    runner = task_runner("local", None, workers, len(the_plan.todo))
    from flows.enrich import add_progress_listener, run_enrich

    with progress_display(True, add_progress_listener):
        summary = run_enrich(args.catalog, str(args.recipe), runner, the_plan, workers=workers)
    _print_summary(summary, "table")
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
